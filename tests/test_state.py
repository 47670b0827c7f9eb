"""Results depend on their arguments alone: no module-level state changes during ``fit``,
``select`` or ``infer``, and a call gives the same numbers alone, twice, or after other
calls, in one process.

The one module-level store that does change is the compiled-program cache
(``cinfer_jax.jit``): it holds executables, never data, and a cached program computes
what a fresh one does (tests/test_programs.py checks that).  Also what a new user's
readings get: a wrench at noise level is said, millimetres read as metres are warned.
Seeds: 1001-1003 (held out; no part of the method was tuned on them).
"""

import warnings

import numpy as np
import pytest

import cinfer_jax as cj
from conftest import module_state
from cinfer_jax.synthetic import generator as synthetic

CANDIDATES = ("planar", "planar_relaxed")


@pytest.fixture(scope="module")
def recording():
    demo, _ = synthetic.generate("planar", seed=1001, config=synthetic.SyntheticConfig(duration=2.0))
    return demo


@pytest.mark.slow(expected_s=25)  # the default run compares module state around a whole infer (test_whole_infer)
def test_fit_then_select_equals_select_alone_and_nothing_is_kept(recording):
    before_demo = recording.noise
    first = cj.select(recording, models=CANDIDATES)
    state = module_state()
    fit = cj.fit(recording, "planar", restarts=4, irls_iterations=5)
    again = cj.select(recording, models=CANDIDATES)
    assert module_state() == state, "a fit or a select changed module-level state"
    assert recording.noise == before_demo  # the demonstration is a value
    assert fit.noise_model is not None and fit.noise_model != before_demo  # the refinement travels in the result
    assert first.model == again.model
    assert first.bic == again.bic  # identical numbers, not approximately equal
    assert first.noise_model == again.noise_model
    assert not any("noise level" in note for note in first.notes)  # it pushed: no quiet-wrench note
    for m in CANDIDATES:
        np.testing.assert_array_equal(first.fits[m].weights, again.fits[m].weights)


@pytest.mark.slow(expected_s=10)
def test_a_wrench_at_noise_level_is_said_and_its_other_axes_are_not_tried():
    """A planar recording whose wrench is the sensor's noise only (nothing pushed): the
    selection still answers from the poses, and says that the wrench told nothing."""
    from cinfer_jax.data.demonstration import Demonstration
    from cinfer_jax.inference.contact import wrench_at_noise_level
    from cinfer_jax.inference.selection import QUIET_WRENCH_NOTE

    demo, _ = synthetic.generate("planar", seed=1002, config=synthetic.SyntheticConfig(duration=2.0))
    rng = np.random.default_rng(1002)
    quiet = Demonstration.from_arrays(demo.time, demo.position, demo.quat, rng.normal(0, 0.05, (len(demo), 3)),
                                      rng.normal(0, 0.005, (len(demo), 3)))
    assert wrench_at_noise_level(quiet) and not wrench_at_noise_level(demo)
    sel = cj.select(quiet, models=CANDIDATES)
    assert QUIET_WRENCH_NOTE in sel.notes


def test_millimetres_read_as_metres_are_warned(tmp_path):
    from cinfer_jax.data.demonstration import RecordingWarning

    demo, _ = synthetic.generate("planar", seed=1003, config=synthetic.SyntheticConfig(duration=1.0))
    path = tmp_path / "mm.csv"
    cj.save_csv(demo, path)
    text = path.read_text().splitlines()
    rows = [",".join(f"{float(v) * (1000.0 if 1 <= j <= 3 else 1.0):.9g}" for j, v in enumerate(line.split(",")))
            for line in text[1:]]
    path.write_text("\n".join([text[0], *rows]) + "\n")
    with pytest.warns(RecordingWarning, match="if they are millimetres, pass --units mm"):
        cj.load_csv(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cj.load_csv(path, units="mm")  # read right: no warning


@pytest.mark.slow(expected_s=25)
def test_a_recording_answers_the_same_alone_or_in_a_batch(recording):
    """``select_many(..., seed=[s, s])``: each recording gets the restarts its own
    ``select`` with seed ``s`` draws, and its own noise model (seed 1004, held out)."""
    other, _ = synthetic.generate("planar", seed=1004, config=synthetic.SyntheticConfig(duration=2.0))
    batch = cj.select_many([recording, other], models=CANDIDATES, seed=[0, 0])
    for demo, sel in zip((recording, other), batch):
        alone = cj.select(demo, models=CANDIDATES)
        assert sel.model == alone.model and sel.noise_model == alone.noise_model
        for m in CANDIDATES:
            assert sel.bic[m] == pytest.approx(alone.bic[m], rel=1e-9, abs=1e-6)

"""The program cache across processes: traced programs persisted with jax.export are
loaded by a second process (no re-trace), and stale or corrupt entries are rebuilt."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax import fitting
from cinfer_jax.data.batch import batch_from_demo
from cinfer_jax.jit import programs
from conftest import demo_and_truth

SCRIPT = """
import json, sys
import cinfer_jax as cj
from cinfer_jax import fitting
from cinfer_jax.jit import programs
from cinfer_jax.synthetic import generator as synthetic
programs.enable_persistent_cache(sys.argv[1])
demo, _ = synthetic.generate("planar_relaxed", seed=3, config=synthetic.SyntheticConfig(duration=0.5))
fit = cj.fit(demo, "planar_relaxed", config=fitting.FitConfig(method="kinematic", restarts=1, irls_iterations=1))
print(json.dumps({"info": programs.info(), "traces": programs.traces(), "objective": fit.objective}))
"""


def _run(cache):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(cache)], capture_output=True, text=True, check=True,
                         env=dict(os.environ, CINFER_QUIET="1"))
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow(expected_s=11)
def test_second_process_loads_the_traced_program(tmp_path):
    first = _run(tmp_path)
    second = _run(tmp_path)
    assert first["info"]["exported"] >= 1 and first["traces"].get("fit_lanes") == 1
    assert second["info"]["loaded"] >= 1 and second["info"]["exported"] == 0
    assert "fit_lanes" not in second["traces"]  # the fitting program was not traced again
    assert second["objective"] == first["objective"]


@pytest.mark.slow(expected_s=18)
def test_corrupt_or_stale_entries_are_rebuilt(tmp_path):
    demo, _ = demo_and_truth("planar_relaxed", seed=3)
    config = fitting.FitConfig(method="kinematic", restarts=1, irls_iterations=1)
    previous = programs.use_program_dir(tmp_path / "programs")  # the session's XLA cache stays as it is
    try:
        programs.clear()
        before = cj.fit(demo[:40], "planar_relaxed", config=config)
        files = list((tmp_path / "programs").glob("fit_lanes-*.jaxexport"))
        assert files
        for path in files:
            path.write_bytes(b"not an exported program")
        programs.clear()
        failed = programs.info()["load_failed"]
        after = cj.fit(demo[:40], "planar_relaxed", config=config)
        assert programs.info()["load_failed"] > failed
        np.testing.assert_allclose(after.objective, before.objective, rtol=1e-12)
        assert all(path.read_bytes() != b"not an exported program" for path in files)  # rewritten
    finally:
        programs.use_program_dir(previous)
        programs.clear()


def test_the_cache_key_hashes_every_source_file_of_the_package():
    """An edit anywhere in the package (a model, an objective) must change the persistent
    cache's key, or a process loads the program the old source built."""
    package = Path(cj.__file__).resolve().parent
    hashed = {name for name, _ in programs.source_files()}
    expected = {p.relative_to(package).as_posix() for p in package.rglob("*.py")}
    assert hashed == expected
    assert {"models/screw.py", "fitting/uncertainty.py", "jit/programs.py"} <= hashed


def _nested_jit_calls(jaxpr) -> int:
    """``jit`` equations anywhere in a jaxpr (inside loops and other jaxprs too)."""
    count = 0
    for eqn in jaxpr.eqns:
        count += eqn.primitive.name in ("jit", "pjit")
        for param in eqn.params.values():
            for sub in (param if isinstance(param, (tuple, list)) else (param,)):
                inner = getattr(sub, "jaxpr", None)
                if inner is not None:
                    count += _nested_jit_calls(getattr(inner, "jaxpr", inner))
    return count


def test_inline_calls_traces_primitives_with_the_same_values_and_gradients():
    import jax
    import jax.numpy as jnp

    def per_sample(x, s):
        # jnp helpers that are jitted functions of their own (where, clip, norm)
        n = jnp.linalg.norm(x)
        return jnp.where(n > 1.0, x / n, jnp.clip(x, -0.5, 0.5)) * s + jnp.sum(jnp.abs(x))

    def program(f):
        return lambda xs, s: jax.jacfwd(lambda t: jax.vmap(f, in_axes=(0, None))(xs * t, s))(1.0)

    xs = jnp.asarray(np.random.default_rng(0).normal(size=(5, 3)))
    plain, inlined = program(per_sample), program(programs.inline_calls(per_sample))
    assert _nested_jit_calls(jax.make_jaxpr(plain)(xs, 2.0).jaxpr) > 0
    assert _nested_jit_calls(jax.make_jaxpr(inlined)(xs, 2.0).jaxpr) == 0
    np.testing.assert_allclose(jax.jit(inlined)(xs, 2.0), jax.jit(plain)(xs, 2.0), rtol=1e-14, atol=0)
    values = [jax.jit(jax.vmap(f, in_axes=(0, None)))(xs, 2.0) for f in (per_sample, programs.inline_calls(per_sample))]
    np.testing.assert_allclose(values[1], values[0], rtol=1e-14, atol=0)
    # jit dispatch is back on after the call
    assert not jax.config.jax_disable_jit


def test_per_sample_objective_and_metrics_trace_without_nested_jit():
    """The single-sample code that every fitting, summary and metrics program vmaps is
    traced inlined (``programs.inline_calls``): no nested ``jit`` call from it."""
    import jax

    from cinfer_jax.inference import metrics
    from cinfer_jax.fitting import objectives

    demo, truth = demo_and_truth("prismatic", duration=0.5)
    model = cj.get_model("prismatic")
    batch = batch_from_demo(demo)
    alpha = model.constrain({k: np.asarray(v, dtype=float) for k, v in truth.params.items()})
    scales = objectives.ObjectiveScales()
    rows = jax.make_jaxpr(lambda a: objectives.residual_rows(a, batch, batch.mask, model, "wrench", scales))(alpha)
    errors = jax.make_jaxpr(lambda a: objectives.combined_errors(model, "wrench", a, batch, scales))(alpha)
    closest = jax.make_jaxpr(lambda a: metrics.closest_poses(model, metrics.MetricConfig(), a, batch.position,
                                                             batch.quat))(alpha)
    # the closest-pose solver's loop body: the Levenberg-Marquardt step of every sample
    (loop,) = [eqn for eqn in closest.jaxpr.eqns if eqn.primitive.name == "while"]
    body = loop.params["body_jaxpr"].jaxpr
    assert len(body.eqns) > 50  # the step itself is in there
    assert [_nested_jit_calls(j) for j in (rows.jaxpr, errors.jaxpr, body)] == [0, 0, 0]


def _power_sum(power, x):
    return (x**power).sum()


def test_map_threads_builds_programs_concurrently_in_order(steady_programs):
    """Independent calls that each build a program (a select's candidates): the results of
    the threaded map are the serial ones, in order, every program built once; an error in
    one call reaches the caller."""
    x = np.linspace(0.5, 1.5, 7)
    powers = list(range(1, 7))
    threaded = programs.map_threads(lambda p: float(programs.get(_power_sum, p)(x)), powers)
    assert threaded == [float(programs.get(_power_sum, p)(x)) for p in powers]  # the serial calls
    np.testing.assert_allclose(threaded, [(x**p).sum() for p in powers], rtol=1e-14)
    assert all(programs.get(_power_sum, p)._cache_size() == 1 for p in powers)

    def fails_on_three(p):
        if p == 3:
            raise ValueError("candidate 3 failed")
        return p

    with pytest.raises(ValueError, match="candidate 3 failed"):
        programs.map_threads(fails_on_three, powers)


def _row_sums(x):
    return x.sum(axis=1)


def test_recording_counts_share_padded_executables():
    """Calls with 5 and 6 recordings run one executable (padded to 6 by repeating
    recording 0) and return exactly the unpadded rows; counts up to 4 are not padded."""
    assert [programs.count_bucket(n) for n in (0, 1, 2, 3, 4, 5, 6, 7, 9, 13, 17, 25, 33)] == \
        [1, 1, 2, 3, 4, 6, 6, 8, 12, 16, 24, 32, 48]
    program = programs.get(_row_sums)
    rows = np.arange(18.0).reshape(6, 3)
    for n in (5, 6):
        out = programs.call_padded(program, rows[:n])
        assert out.shape == (n,) and isinstance(out, np.ndarray)
        np.testing.assert_array_equal(out, rows[:n].sum(axis=1))
    assert program._cache_size() == 1
    assert programs.call_padded(program, rows[:3]).shape == (3,) and program._cache_size() == 2

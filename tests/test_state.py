"""Results depend on their arguments alone: no module-level state changes during ``fit``,
``select`` or ``infer``, and a call gives the same numbers alone, twice, or after other
calls, in one process.

The one module-level store that does change is the compiled-program cache
(``cinfer_jax.jit``): it holds executables, never data, and a cached program computes
what a fresh one does (tests/test_programs.py checks that).  Seeds: 1001 (held out; no
part of the method was tuned on it).
"""

import sys
import types
import weakref

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.synthetic import generator as synthetic

CANDIDATES = ("planar", "planar_relaxed", "point_on_plane")


def _snapshot() -> dict:
    """``{module.attr: a fingerprint}`` of every mutable module-level container of the
    library (dicts, lists, sets, weak dictionaries), the program cache aside."""
    out = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("cinfer_jax") or name.startswith("cinfer_jax.jit") or module is None:
            continue
        for attr, value in vars(module).items():
            if isinstance(value, (types.ModuleType, type, types.FunctionType)):
                continue
            if isinstance(value, (weakref.WeakKeyDictionary, weakref.WeakValueDictionary)):
                out[f"{name}.{attr}"] = ("weak", len(value))
            elif isinstance(value, (dict, list, set)):
                out[f"{name}.{attr}"] = (type(value).__name__, len(value), repr(sorted(map(repr, value)))[:2000])
    return out


@pytest.fixture(scope="module")
def recording():
    demo, _ = synthetic.generate("planar", seed=1001, config=synthetic.SyntheticConfig(duration=4.0))
    return demo


def test_fit_then_select_equals_select_alone_and_nothing_is_kept(recording):
    before_demo = recording.noise
    first = cj.select(recording, models=CANDIDATES)
    state = _snapshot()
    fit = cj.fit(recording, "planar", restarts=4, irls_iterations=5)
    again = cj.select(recording, models=CANDIDATES)
    assert _snapshot() == state, "a fit or a select changed module-level state"
    assert recording.noise == before_demo  # the demonstration is a value
    assert fit.noise_model is not None and fit.noise_model != before_demo  # the refinement travels in the result
    assert first.model == again.model
    assert first.bic == again.bic  # identical numbers, not approximately equal
    assert first.noise_model == again.noise_model
    for m in CANDIDATES:
        np.testing.assert_array_equal(first.fits[m].weights, again.fits[m].weights)

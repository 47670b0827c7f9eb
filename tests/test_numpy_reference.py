"""The plain-NumPy objective in benchmarks/numpy_objective.py (the scipy baseline) equals
cinfer_jax.fitting.objectives.objective for the models it covers."""

import ast
import functools
import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import cinfer_jax as cj
from cinfer_jax.fitting.starts import initial_guesses
from cinfer_jax.data.batch import batch_from_demo, data_stats
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.fitting.objectives import ObjectiveScales, objective
from conftest import slow_beyond

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "numpy_objective.py"


@functools.lru_cache(maxsize=None)
def _reference():
    spec = importlib.util.spec_from_file_location("numpy_objective", _PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@functools.lru_cache(maxsize=None)
def _demo(name):
    demo, truth = synthetic.generate(name, seed=3)
    return batch_from_demo(demo), truth


def _raw_vectors(name, batch, truth):
    """Flat raw parameter vectors: data-driven guess, random restarts, the truth, and
    perturbed (off the unit sphere / not orthogonal) versions of them."""
    model = cj.get_model(name)
    guesses = initial_guesses(model, jax.random.PRNGKey(7), data_stats(batch, use_wrench=True), 3)
    template = model.zeros()
    flat = [ravel_pytree(jax.tree_util.tree_map(lambda g: g[i], guesses))[0] for i in range(3)]
    flat.append(ravel_pytree({k: jnp.asarray(truth.params[k]) for k in template})[0])
    rng = np.random.default_rng(11)
    flat += [x * (1.0 + 0.3 * rng.standard_normal(x.shape)) + 0.05 * rng.standard_normal(x.shape) for x in flat[:2]]
    return [np.asarray(x) for x in flat], ravel_pytree(template)[1]


@pytest.mark.parametrize("name, method", slow_beyond(
    [(name, method) for name in ("point_on_plane", "planar_relaxed", "prismatic") for method in ("kinematic", "wrench")],
    # Two representatives by default (a point contact's wrench objective, a rigid joint's
    # angular rows kinematically); the other cases check the same formulas again, in CI.
    keep=[("point_on_plane", "wrench"), ("prismatic", "kinematic")], expected_s=9))
def test_numpy_objective_matches_jax(name, method):
    ref = _reference()
    batch, truth = _demo(name)
    model = cj.get_model(name)
    vectors, unravel = _raw_vectors(name, batch, truth)

    # The layout the NumPy module expects is the one ravel_pytree uses.
    assert [(k, tuple(np.shape(v))) for k, v in unravel(vectors[0]).items()] == ref.flat_layout(name)

    # Scales are traced arguments, so one compiled program serves both settings: the
    # defaults, and the paper's literal K + W (1 m, 1 N), where the wrench term dominates
    # and so is checked on its own.
    jax_fun = jax.jit(lambda x, b, w, length, force: objective(
        unravel(x), b, w, model, method, ObjectiveScales(length, force)))
    rng = np.random.default_rng(5)
    # Both treat A(q) as the unnormalised quadratic form; a batch with quaternions off the
    # unit sphere checks that the NumPy Phi_pi matches jacfwd's, not just the unit-q formula.
    off_unit = batch._replace(quat=batch.quat * jnp.asarray(rng.uniform(0.9, 1.1, (batch.quat.shape[0], 1))))
    defaults = ObjectiveScales()
    cases = [(batch, (defaults.length, defaults.force)), (batch, (1.0, 1.0)), (off_unit, (1.0, 1.0))]
    for data, scales in cases:
        np_batch = {k: np.asarray(v) for k, v in data._asdict().items()}
        for x in vectors:
            weights = rng.uniform(0.1, 2.0, size=data.mask.shape)
            expected = float(jax_fun(jnp.asarray(x), data, jnp.asarray(weights), *scales))
            got = ref.objective(name, x, np_batch, weights, method, length=scales[0], force=scales[1])
            assert np.isfinite(expected) and expected > 0.0
            np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_closed_form_phi_pi_row_equals_literal_product():
    """``|q|^2 (A c) x u`` is ``(u^T d(A c)/dq) (1/2) G^T A^T`` for any (non-unit) q."""
    ref = _reference()
    rng = np.random.default_rng(2)
    q, u, c = rng.normal(size=(50, 4)), rng.normal(size=(50, 3)), rng.normal(size=3)
    np.testing.assert_allclose(ref.phi_pi_row(q, ref.rotate(q, c), u), ref.phi_pi_row_literal(q, u, c),
                               rtol=1e-12, atol=1e-12)


def test_numpy_module_does_not_import_jax():
    tree = ast.parse(_PATH.read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert not imported & {"jax", "jaxlib", "cinfer_jax"}, imported

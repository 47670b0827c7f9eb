"""The objective's gradient is the objective's: for every registered model, the gradient the
Levenberg-Marquardt solver uses (``2 J^T r`` of :func:`cinfer_jax.fitting.objectives.residuals`,
the objective's gradient by variable projection) matches central finite differences of
:func:`cinfer_jax.fitting.objectives.objective` on a noisy 0.5 s recording with friction,
away from the optimum (seed 41: not used to tune the method)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import cinfer_jax as cj
from conftest import slow_beyond
from cinfer_jax.fitting.api import prepare_many
from cinfer_jax.fitting.objectives import objective, residuals
from cinfer_jax.synthetic import generator as synthetic


@jax.jit
def _gauss_newton_gradient_and_differences(flat, steps, batch, weights, static):
    """``(2 J^T r, central differences of the objective)`` at ``flat`` (one program)."""
    model, unravel, scales = static

    def res(x):
        return residuals(unravel(x), batch, weights, model, "wrench", scales)

    def f(x):
        return objective(unravel(x), batch, weights, model, "wrench", scales)

    gauss_newton = 2.0 * jax.jacfwd(res)(flat).T @ res(flat)
    differences = (jax.vmap(lambda e: f(flat + e))(steps) - jax.vmap(lambda e: f(flat - e))(steps))
    return gauss_newton, differences / (2.0 * jnp.max(steps, axis=1))


class _Static:
    """Hashable by identity, so the model, unravel and scales are static in the jit."""

    def __init__(self, *values):
        self.values = values

    def __iter__(self):
        return iter(self.values)


jax.tree_util.register_static(_Static)


# Every case slow: tests/test_model_invariants.py checks the same gradient (2 J^T r
# against central differences, with friction, both methods) for every model in the
# default run on a few samples; this one keeps the 0.5 s recordings for CI.
@pytest.mark.parametrize("name", slow_beyond(cj.list_models(), keep=[], expected_s=8))
def test_gradient_matches_finite_differences_with_friction(name):
    """The friction rule reads the twist projected onto the admissible motions, which
    depends on the parameters through ``Phi_r``, ``Phi_pi``: held fixed for
    differentiation it left a first-order term out (the friction-removed residual turns
    with the sliding direction), and fits stopped where the partial gradient vanished,
    5-16 standard errors off on point-on-line recordings."""
    model = cj.get_model(name)
    demo, truth = synthetic.generate(name, seed=41, config=synthetic.SyntheticConfig(duration=0.5))
    _, config, batch, _ = prepare_many([demo], model)
    batch = jax.tree_util.tree_map(lambda x: x[0], batch)
    rng = np.random.default_rng(41)
    # A gauge parameter is held for differentiation by design (the screw's reference
    # vector, ``stop_gradient``): left at the truth and out of the comparison.
    held = {k for k, p in model.params.items() if p.gauge}
    raw = {k: jnp.asarray(np.asarray(v, float) + (0.0 if k in held else 0.02) * rng.normal(size=np.shape(v)))
           for k, v in truth.params.items()}
    flat, unravel = ravel_pytree(raw)
    free = np.asarray(ravel_pytree({k: jnp.full(np.shape(v), k not in held) for k, v in raw.items()})[0])
    weights = batch.mask / jnp.sum(batch.mask)
    steps = 1e-6 * jnp.eye(flat.shape[0])[free]
    gn, fd = _gauss_newton_gradient_and_differences(flat, steps, batch, weights, _Static(model, unravel, config.scales))
    gn, fd = np.asarray(gn)[free], np.asarray(fd)
    assert np.all(np.isfinite(gn))
    np.testing.assert_allclose(gn, fd, atol=1e-4 * np.max(np.abs(fd)), rtol=1e-4)

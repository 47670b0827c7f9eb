"""The synthetic generator is physically consistent with the paper's model of contact."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cinfer_jax import Demonstration
from cinfer_jax.data.batch import batch_from_demo
from cinfer_jax.fitting import objectives
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.models import PAPER_MODELS, get_model
from cinfer_jax.core.jacobians import constraint_jacobians, multiplier_lsq
from conftest import clean_demo_and_truth


def _wrench_error_at_truth(name, demo, truth):
    """Errors at the true parameters, with the true (noise-free) velocities."""
    demo = Demonstration.from_arrays(demo.time, demo.position, demo.quat, demo.force, demo.moment,
                                     velocity=truth.velocity, angular_velocity=truth.angular_velocity)
    m = get_model(name)
    batch = batch_from_demo(demo)
    alpha = m.constrain(jax.tree_util.tree_map(jnp.asarray, truth.params))
    kin, wre = objectives.sample_errors(m, "wrench", alpha, batch, objectives.ObjectiveScales())
    return np.asarray(kin)[: len(demo)], np.asarray(wre)[: len(demo)]


@pytest.mark.parametrize("name", PAPER_MODELS)
def test_reaction_wrench_lies_in_the_virtual_work_span(name):
    demo, truth = clean_demo_and_truth(name)  # no noise, no friction: measured = reaction
    m = get_model(name)
    alpha = m.constrain(jax.tree_util.tree_map(jnp.asarray, truth.params))

    def residual(r, q, f, n):
        phi_r, phi_pi = constraint_jacobians(m.phi, r, q, alpha)
        return multiplier_lsq(phi_r, phi_pi, f, n).squared_error

    wre = np.asarray(jax.vmap(residual)(*(jnp.asarray(a) for a in (demo.position, demo.quat, demo.force, demo.moment))))
    # residual force/moment below 1e-4 N for every sample (a few N of contact force)
    assert np.sqrt(wre.max()) < 1e-4, np.sqrt(wre.max())
    assert np.median(np.linalg.norm(demo.force, axis=1)) > 1.0


# That the friction each model synthesises is what its rule removes is checked for every
# registered model by cinfer_jax.testing.check_model (tests/test_check_model.py).


def test_generator_is_reproducible_and_returns_geometry():
    a, ta = synthetic.generate("axial", seed=7)
    b, tb = synthetic.generate("axial", seed=7)
    np.testing.assert_array_equal(a.force, b.force)
    assert set(ta.geometry) == {"center", "axis", "body_offset"}
    assert abs(np.linalg.norm(ta.geometry["axis"]) - 1) < 1e-12

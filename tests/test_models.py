"""The paper's eight models: the Appendix table, registry, parameter constraints, and a few
physics facts (the per-model checks for every model are tests/test_check_model.py)."""

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree
import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.core import geometry as g
from cinfer_jax.models import PAPER_MODELS, get_model
from cinfer_jax.core.jacobians import constraint_jacobians
from conftest import clean_demo_and_truth

# The paper's Appendix table (DOF, number of model parameters).
PAPER_TABLE = {"point_on_plane": (5, 6), "point_on_line": (4, 7), "planar": (3, 6), "planar_relaxed": (5, 3),
               "prismatic": (1, 10), "prismatic_relaxed": (4, 4), "axial": (1, 11), "axial_relaxed": (4, 8)}
EQUATIONS = {"point_on_plane": 1, "point_on_line": 2, "planar": 3, "planar_relaxed": 1, "prismatic": 5,
             "prismatic_relaxed": 2, "axial": 5, "axial_relaxed": 2}


def test_all_eight_models_registered_with_paper_table():
    assert set(PAPER_MODELS) == set(PAPER_TABLE)
    for name, (dof, count) in PAPER_TABLE.items():
        m = get_model(name)
        assert (m.dof, m.paper_param_count) == (dof, count)
        assert m.num_equations == EQUATIONS[name]
        # 6 = DOF + independent equations for the rigid-orientation models; relaxed ones
        # leave orientation free (3) and constrain position with k equations.
        assert m.dof + m.num_equations == 6


def test_unknown_model_is_a_clear_error():
    with pytest.raises(cj.UnknownModelError, match="unknown model 'hinge'.*known models: point_on_plane"):
        get_model("hinge")


def _random_sample(name, seed=0):
    demo, truth = clean_demo_and_truth(name)
    m = get_model(name)
    rng = np.random.default_rng(seed)
    raw = {k: jnp.asarray(v + 0.05 * rng.normal(size=np.shape(v))) for k, v in truth.params.items()}
    i = int(rng.integers(len(demo)))
    return m, m.constrain(raw), jnp.asarray(demo.position[i]), jnp.asarray(demo.quat[i])


# Phi on the sampler's trajectories, Phi_pi three ways and finite degenerate inputs are
# checked for every registered model by cinfer_jax.testing.check_model
# (tests/test_check_model.py).


def test_constrain_keeps_unit_and_orthogonality_constraints():
    m = get_model("prismatic")
    raw = {"body_axis": jnp.array([2.0, 0.0, 0.0]), "body_perp": jnp.array([1.0, 3.0, 0.0]),
           "line_rotvec": jnp.zeros(2), "line_offset": jnp.zeros(2)}
    a = m.constrain(raw)
    assert abs(float(jnp.linalg.norm(a["body_axis"])) - 1) < 1e-14
    assert abs(float(jnp.linalg.norm(a["body_perp"])) - 1) < 1e-14
    assert abs(float(a["body_axis"] @ a["body_perp"])) < 1e-14
    assert m.num_params == 10 and m.num_effective_params == 7


@pytest.mark.parametrize("name", cj.list_models())
def test_tangent_dim_is_the_rank_of_the_parameter_constraints(name):
    """The covariance's tangent basis has ``tangent_dim`` directions: the rank of
    ``d constrain / dx`` at a generic point, gauges included (a basis cut to
    ``num_effective_params`` dropped an arbitrary valid direction of the screw's)."""
    m = get_model(name)
    rng = np.random.default_rng(5)
    raw = {k: jnp.asarray(rng.normal(size=p.shape)) for k, p in m.params.items()}
    flat, unravel = ravel_pytree(raw)
    jac = jax.jacfwd(lambda x: ravel_pytree(m.constrain(unravel(x)))[0])(flat)
    assert np.linalg.matrix_rank(np.asarray(jac), tol=1e-8) == m.tangent_dim
    assert m.num_effective_params == m.tangent_dim - sum(p.gauge for p in m.params.values())


def test_axial_relaxed_uses_physical_sphere_reading():
    """Phi_2 = |r - d| - l (the paper prints |r - d| - l^2): zero on the circle of radius l
    for any l, and the reaction force it admits is radial."""
    m = get_model("axial_relaxed")
    for radius in (0.05, 0.3, 2.0):
        alpha = {"center": jnp.array([0.1, 0.2, 0.3]), "axis_rotvec": jnp.zeros(2), "radius": jnp.asarray(radius)}
        r = alpha["center"] + radius * jnp.array([np.cos(0.4), np.sin(0.4), 0.0])
        np.testing.assert_allclose(m.phi(r, jnp.array([1.0, 0, 0, 0]), alpha), 0.0, atol=1e-14)
        phi_r, _ = constraint_jacobians(m.phi, r, jnp.array([1.0, 0, 0, 0]), alpha)
        np.testing.assert_allclose(phi_r[1], [np.cos(0.4), np.sin(0.4), 0.0], atol=1e-12)
    # NaN-safe at the centre itself
    grad = jax.grad(lambda r: jnp.sum(m.phi(r, jnp.array([1.0, 0, 0, 0]), alpha)))(alpha["center"])
    assert np.all(np.isfinite(grad))


def test_point_contact_moments_follow_virtual_work():
    """Point-on-plane: admissible reaction moment is s x F_r (Phi_pi^T lam = s x Phi_r^T lam)."""
    m, alpha, r, q = _random_sample("point_on_plane")
    phi_r, phi_pi = constraint_jacobians(m.phi, r, q, alpha)
    s = g.rotation_matrix(q) @ alpha["contact_body"]
    np.testing.assert_allclose(phi_pi[0], jnp.cross(s, phi_r[0]), atol=1e-12)


def test_register_duplicate_name_refused():
    with pytest.raises(ValueError, match="already registered"):
        cj.register_model("planar", params={}, dof=6, friction=cj.friction.frictionless, geometry=dict)(lambda r, q, a: r[:1])

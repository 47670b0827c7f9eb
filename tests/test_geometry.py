"""Rotations and quaternions: against scipy, identities, and finite gradients at singular points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from cinfer_jax.core import geometry as g
from cinfer_jax.core.linalg import spd_solve

quats = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 1e-3).map(lambda v: np.asarray(v) / np.linalg.norm(v))


@settings(max_examples=40, deadline=None)
@given(quats)
def test_rotation_matrix_matches_scipy(q):
    # scipy is scalar-last; both are active, world-from-body rotations.
    expected = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    np.testing.assert_allclose(g.rotation_matrix(jnp.asarray(q)), expected, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(quats, quats)
def test_quat_multiply_composes_rotations(a, b):
    ab = g.quat_multiply(jnp.asarray(a), jnp.asarray(b))
    np.testing.assert_allclose(g.rotation_matrix(ab), g.rotation_matrix(jnp.asarray(a)) @ g.rotation_matrix(jnp.asarray(b)), atol=1e-12)
    np.testing.assert_allclose(g.quat_multiply(jnp.asarray(a), g.quat_conjugate(jnp.asarray(a))), [1, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("rotvec", [[0.0, 0, 0], [1e-9, 0, 0], [1e-5, -2e-5, 3e-6], [0.3, -0.2, 0.1], [0, 0, np.pi - 1e-6], [2.0, 1.0, -0.5]])
def test_exp_maps_match_scipy_and_each_other(rotvec):
    rotvec = jnp.asarray(rotvec)
    np.testing.assert_allclose(g.so3_exp(rotvec), Rotation.from_rotvec(np.array(rotvec)).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(g.rotation_matrix(g.quat_exp(rotvec)), g.so3_exp(rotvec), atol=1e-12)
    if np.linalg.norm(rotvec) < np.pi - 1e-3:
        np.testing.assert_allclose(g.quat_log(g.quat_exp(rotvec)), rotvec, atol=1e-10)
    np.testing.assert_allclose(g.quat_angle(g.quat_exp(rotvec)), np.linalg.norm(rotvec), atol=1e-8)


def test_skew_is_cross_product():
    a, b = jnp.array([0.3, -1.0, 2.0]), jnp.array([1.5, 0.2, -0.7])
    np.testing.assert_allclose(g.skew(a) @ b, jnp.cross(a, b), atol=1e-15)


def test_quat_angle_is_sign_agnostic_and_accurate_when_small():
    q = g.quat_exp(jnp.array([1e-7, 0.0, 0.0]))
    assert abs(float(g.quat_angle(q)) - 1e-7) < 1e-15
    assert abs(float(g.quat_angle(-q)) - 1e-7) < 1e-15


SINGULAR_INPUTS = {
    "quat_angle@identity": (g.quat_angle, jnp.array([1.0, 0, 0, 0])),
    "quat_angle@w=0": (g.quat_angle, jnp.array([0.0, 1.0, 0, 0])),
    "quat_log@identity": (lambda q: jnp.sum(g.quat_log(q)), jnp.array([1.0, 0, 0, 0])),
    "quat_log@w=0": (lambda q: jnp.sum(g.quat_log(q)), jnp.array([0.0, 0.6, 0.8, 0])),
    "quat_exp@0": (lambda v: jnp.sum(g.quat_exp(v)), jnp.zeros(3)),
    "so3_exp@0": (lambda v: jnp.sum(g.so3_exp(v) @ jnp.array([0.2, 0.3, 0.4])), jnp.zeros(3)),
    "plane_frame@0": (lambda w: jnp.sum(g.plane_frame(w)), jnp.zeros(2)),
    "rotvec_xy@z": (lambda n: jnp.sum(g.rotvec_xy_from_direction(n)), jnp.array([0.0, 0, 1.0])),
    "rotvec_xy@-z": (lambda n: jnp.sum(g.rotvec_xy_from_direction(n)), jnp.array([0.0, 0, -1.0])),
    "safe_norm@0": (g.safe_norm, jnp.zeros(3)),
    "safe_normalize@0": (lambda v: jnp.sum(g.safe_normalize(v)), jnp.zeros(3)),
    "soft_unit@0": (lambda v: jnp.sum(g.soft_unit(v, 1e-3)), jnp.zeros(3)),
}


@pytest.mark.parametrize("name", list(SINGULAR_INPUTS))
def test_finite_values_and_gradients_at_singular_points(name):
    fn, x = SINGULAR_INPUTS[name]
    value, grad = jax.value_and_grad(fn)(x)
    assert np.isfinite(value) and np.all(np.isfinite(grad)), name


@pytest.mark.parametrize("name", ["quat_exp", "so3_exp", "quat_log", "rotvec_xy", "plane_frame"])
@pytest.mark.parametrize("scale", [1e-6, 1e-3, 0.7])
def test_gradients_match_finite_differences_near_singularities(name, scale):
    rng = np.random.default_rng(0)
    fns = {
        "quat_exp": (lambda v: g.quat_exp(v) @ jnp.array([0.1, 0.2, -0.3, 0.4]), 3),
        "so3_exp": (lambda v: jnp.sum(g.so3_exp(v) * jnp.arange(9.0).reshape(3, 3)), 3),
        "quat_log": (lambda v: g.quat_log(g.quat_exp(v)) @ jnp.array([1.0, -2.0, 0.5]), 3),
        "rotvec_xy": (lambda v: g.rotvec_xy_from_direction(jnp.array([0.0, 0.0, 1.0]) + v) @ jnp.array([1.0, 2.0]), 3),
        "plane_frame": (lambda v: jnp.sum(g.plane_frame(v[:2]) * jnp.arange(9.0).reshape(3, 3)), 3),
    }
    fn, dim = fns[name]
    x = jnp.asarray(rng.normal(size=dim) * scale)
    grad = np.asarray(jax.grad(fn)(x))
    h = 1e-7 * max(scale, 1e-3)
    fd = np.array([(fn(x + h * e) - fn(x - h * e)) / (2 * h) for e in np.eye(dim)])
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6)


def test_rotvec_xy_from_direction_reproduces_direction():
    for n in [np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0.3, -0.4, -0.8]), np.array([1e-9, 0, 1.0])]:
        frame = g.plane_frame(g.rotvec_xy_from_direction(jnp.asarray(n)))
        np.testing.assert_allclose(abs(float(frame[:, 2] @ (n / np.linalg.norm(n)))), 1.0, atol=1e-12)
        np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)


def test_g_matrix_maps_quaternion_rates_to_body_angular_velocity():
    # omega_body = 2 G q_dot  (Appendix B); check against the finite-difference rotation.
    q = g.quat_exp(jnp.array([0.3, -0.5, 0.2]))
    omega_world = jnp.array([0.4, 0.1, -0.7])
    dt = 1e-6
    q2 = g.quat_multiply(g.quat_exp(omega_world * dt), q)
    qdot = (q2 - q) / dt
    omega_body = 2 * g.g_matrix(q) @ qdot
    np.testing.assert_allclose(g.rotation_matrix(q) @ omega_body, omega_world, atol=1e-5)


@pytest.mark.parametrize("k", [1, 3, 5])
def test_spd_solve_and_its_implicit_derivatives_match_lapack(k):
    """``spd_solve`` (unrolled Cholesky, differentiated implicitly) against
    ``jnp.linalg.solve``: values, forward- and reverse-mode derivatives in ``a`` and ``b``."""
    rng = np.random.default_rng(k)
    m = rng.normal(size=(k, k))
    a, b = jnp.asarray(m @ m.T + k * np.eye(k)), jnp.asarray(rng.normal(size=k))
    np.testing.assert_allclose(spd_solve(a, b), jnp.linalg.solve(a, b), rtol=1e-12, atol=1e-12)
    for arg in (0, 1):
        ours = jax.jacfwd(spd_solve, argnums=arg)(a, b)
        ref = jax.jacfwd(jnp.linalg.solve, argnums=arg)(a, b)
        np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-12)
        back = jax.grad(lambda a, b: jnp.sum(jnp.sin(spd_solve(a, b))), argnums=arg)(a, b)
        back_ref = jax.grad(lambda a, b: jnp.sum(jnp.sin(jnp.linalg.solve(a, b))), argnums=arg)(a, b)
        np.testing.assert_allclose(back, back_ref, rtol=1e-10, atol=1e-12)

"""Friction rules (Appendix A): what is removed, and nothing at rest."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import rotation_matrix

Q = jnp.array([0.9, 0.1, -0.3, 0.2]) / jnp.linalg.norm(jnp.array([0.9, 0.1, -0.3, 0.2]))
R = jnp.array([0.1, 0.2, 0.3])
F = jnp.array([1.0, -2.0, 3.0])
N = jnp.array([0.2, 0.1, -0.4])
ALPHA = {"contact_body": jnp.array([0.0, 0.0, -0.15])}
RULES = {"point_contact": friction.point_contact("contact_body"), "sliding_and_spinning": friction.sliding_and_spinning,
         "sliding": friction.sliding, "spinning": friction.spinning, "axial_work": friction.axial_work,
         "frictionless": friction.frictionless}


@pytest.mark.parametrize("name", list(RULES))
def test_nothing_removed_at_rest_and_gradients_finite(name):
    rule = RULES[name]
    zero = jnp.zeros(3)
    f_r, n_r = rule(R, Q, zero, zero, F, N, ALPHA)
    np.testing.assert_allclose(f_r, F, atol=1e-15)
    np.testing.assert_allclose(n_r, N, atol=1e-15)
    grads = jax.jacfwd(lambda v, w: jnp.concatenate(rule(R, Q, v, w, F, N, ALPHA)), argnums=(0, 1))(zero, zero)
    assert all(np.all(np.isfinite(x)) for x in grads)


def test_point_contact_removes_force_along_contact_velocity():
    v, w = jnp.array([0.2, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0])
    s = rotation_matrix(Q) @ ALPHA["contact_body"]
    v_s = v + jnp.cross(w, s)
    f_r, n_r = friction.point_contact("contact_body")(R, Q, v, w, F, N, ALPHA)
    v_hat = v_s / jnp.linalg.norm(v_s)
    assert abs(float(f_r @ v_hat)) < 1e-3 * float(jnp.linalg.norm(F))  # speed floor leaves ~(v0/|v_s|)^2
    np.testing.assert_allclose(n_r, N - jnp.cross(s, F - f_r), atol=1e-12)


def test_planar_rule_removes_along_v_and_omega():
    v, w = jnp.array([0.0, 0.3, 0.0]), jnp.array([0.0, 0.0, 2.0])
    f_r, n_r = friction.sliding_and_spinning(R, Q, v, w, F, N, ALPHA)
    np.testing.assert_allclose(f_r, [1.0, -2.0 / (1 + (0.3 / friction.LINEAR_SPEED_FLOOR) ** 2), 3.0], atol=1e-12)
    assert abs(float(n_r[2])) < 1e-3
    f_p, n_p = friction.sliding(R, Q, v, w, F, N, ALPHA)
    np.testing.assert_allclose(n_p, N)  # prismatic: no friction moment


def test_axial_rule_leaves_a_wrench_that_does_no_work():
    v, w = jnp.array([0.05, -0.02, 0.01]), jnp.array([0.0, 0.5, 0.5])
    f_r, n_r = friction.axial_work(R, Q, v, w, F, N, ALPHA)
    np.testing.assert_allclose(f_r, F)
    work = float(v @ f_r + w @ n_r)
    assert abs(work) < 1e-2 * abs(float(v @ F + w @ N))  # all but the speed-floor share removed
    # and the removed moment is about omega
    removed = N - n_r
    np.testing.assert_allclose(np.cross(removed, w), 0.0, atol=1e-12)

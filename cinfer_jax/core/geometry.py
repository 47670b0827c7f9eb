"""Rotations, quaternions and the exponential map, NaN-safe at their singular points.

Conventions used everywhere in cinfer_jax:

* Quaternions are **scalar-first** ``(w, x, y, z)`` Hamilton quaternions and mean
  **world-from-body**: ``rotation_matrix(q) @ v_body == v_world``.  This is the paper's
  ``A(q)`` (Appendix B).
* Angular velocities and virtual rotations ``delta_pi`` are world-frame vectors; a world
  frame perturbation acts on the left: ``q' = quat_exp(delta_pi) (x) q``.

Every function takes one sample (no batch axis); use ``jax.vmap`` outside.  Functions
whose textbook form divides by a norm (``sin(t)/t``, ``v/|v|``) switch to a Taylor series
near zero with the double-``where`` trick, so values *and gradients* stay finite at
zero-angle rotations, at ``w = 0`` and at zero vectors.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# Below this squared angle the Taylor branches are used (their error is < 1e-16 there).
_SMALL_ANGLE_SQ = 1e-8


def safe_norm(x: jnp.ndarray, axis: int = -1, keepdims: bool = False) -> jnp.ndarray:
    """Euclidean norm with a finite (zero) gradient at ``x = 0``."""
    sq = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    is_zero = sq == 0.0
    return jnp.where(is_zero, 0.0, jnp.sqrt(jnp.where(is_zero, 1.0, sq)))


def safe_normalize(x: jnp.ndarray, eps: float = 1e-12) -> jnp.ndarray:
    """``x / |x|`` along the last axis; the zero vector maps to zero, finitely."""
    return x / jnp.maximum(safe_norm(x, keepdims=True), eps)


def soft_unit(x: jnp.ndarray, scale: float) -> jnp.ndarray:
    """``x / sqrt(|x|^2 + scale^2)``: the unit vector of ``x`` far above ``scale``, fading
    smoothly to zero below it.  Used for velocity directions in friction removal so that a
    body at rest has no friction removed and nothing is NaN."""
    return x / jnp.sqrt(jnp.sum(x * x, axis=-1, keepdims=True) + scale * scale)


def _cross_tensor() -> np.ndarray:
    """``E`` with ``E @ v == skew(v)``: minus the Levi-Civita symbol, (3, 3, 3)."""
    out = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        out[i, j, k], out[i, k, j] = -1.0, 1.0
    return out


_SKEW = _cross_tensor()


def skew(v: jnp.ndarray) -> jnp.ndarray:
    """The cross-product matrix ``skew(a) @ b == cross(a, b)`` (the paper's tilde), (3,) -> (3, 3).

    One contraction with a constant tensor: assembling the matrix entry by entry was 25
    traced operations, and every rotation in every constraint (and each of its nested
    derivatives) builds one."""
    return jnp.tensordot(_SKEW.astype(v.dtype), v, axes=1)


def rotation_matrix(q: jnp.ndarray) -> jnp.ndarray:
    """``A(q)``, world-from-body, from a scalar-first quaternion (4,) -> (3, 3).

    Paper, Appendix B: ``A = (e0^2 - e.e) I + 2 e e^T + 2 e0 skew(e)``.  The formula is
    quadratic in ``q`` and used as is (not normalised) so that ``jax.jacfwd`` gives the
    paper's ``Phi_q``; callers pass unit quaternions.
    """
    e0, e = q[0], q[1:]
    return (e0 * e0 - e @ e) * jnp.eye(3, dtype=q.dtype) + 2.0 * jnp.outer(e, e) + 2.0 * e0 * skew(e)


def g_matrix(q: jnp.ndarray) -> jnp.ndarray:
    """The paper's ``G = [-e, -skew(e) + e0 I]`` (3, 4): body angular velocity ``= 2 G q_dot``."""
    e0, e = q[0], q[1:]
    return jnp.concatenate([-e[:, None], -skew(e) + e0 * jnp.eye(3, dtype=q.dtype)], axis=1)


def quat_multiply(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Hamilton product ``a (x) b`` of scalar-first quaternions."""
    a0, av = a[0], a[1:]
    b0, bv = b[0], b[1:]
    return jnp.concatenate([jnp.array([a0 * b0 - av @ bv]), a0 * bv + b0 * av + jnp.cross(av, bv)])


def quat_conjugate(q: jnp.ndarray) -> jnp.ndarray:
    """``(w, -x, -y, -z)``: the inverse of a unit quaternion."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_angle(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation angle of a (unit) quaternion in ``[0, pi]``; ``q`` and ``-q`` give the same angle.

    ``2 atan2(|v|, |w|)`` is accurate at small angles (unlike ``2 acos(w)``), and with
    :func:`safe_norm` its gradient at the identity is finite (zero).
    """
    return 2.0 * jnp.arctan2(safe_norm(q[1:]), jnp.abs(q[0]))


def quat_exp(rotvec: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion of the rotation vector ``theta * axis`` (3,) -> (4,)."""
    theta_sq = rotvec @ rotvec
    small = theta_sq < _SMALL_ANGLE_SQ
    safe_sq = jnp.where(small, 1.0, theta_sq)
    theta = jnp.sqrt(safe_sq)
    half_sinc = jnp.where(small, 0.5 - theta_sq / 48.0, jnp.sin(0.5 * theta) / theta)
    cos_half = jnp.where(small, 1.0 - theta_sq / 8.0, jnp.cos(0.5 * theta))
    return jnp.concatenate([jnp.array([cos_half]), half_sinc * rotvec])


def quat_log(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation vector of a unit quaternion (shortest rotation, angle in ``[0, pi]``) (4,) -> (3,)."""
    q = jnp.where(q[0] < 0.0, -q, q)
    w, v = q[0], q[1:]
    v_sq = v @ v
    small = v_sq < _SMALL_ANGLE_SQ
    v_norm = jnp.sqrt(jnp.where(small, 1.0, v_sq))
    # 2 atan2(|v|, w) / |v|  ->  (2 / w) (1 - |v|^2 / (3 w^2)) as |v| -> 0 (w -> 1 there).
    w_safe = jnp.where(small, w, 1.0)
    scale = jnp.where(small, 2.0 / w_safe * (1.0 - v_sq / (3.0 * w_safe * w_safe)), 2.0 * jnp.arctan2(v_norm, w) / v_norm)
    return scale * v


def so3_exp(rotvec: jnp.ndarray) -> jnp.ndarray:
    """Rodrigues' formula ``exp(skew(w)) = I + sinc(t) W + (1 - cos t)/t^2 W^2`` (3,) -> (3, 3)."""
    theta_sq = rotvec @ rotvec
    small = theta_sq < _SMALL_ANGLE_SQ
    safe_sq = jnp.where(small, 1.0, theta_sq)
    theta = jnp.sqrt(safe_sq)
    sinc = jnp.where(small, 1.0 - theta_sq / 6.0, jnp.sin(theta) / theta)
    cosc = jnp.where(small, 0.5 - theta_sq / 24.0, (1.0 - jnp.cos(theta)) / safe_sq)
    w = skew(rotvec)
    return jnp.eye(3, dtype=rotvec.dtype) + sinc * w + cosc * (w @ w)


def plane_frame(rotvec_xy: jnp.ndarray) -> jnp.ndarray:
    """The paper's ``e^{skew([wx, wy, 0])}`` (3, 3) from two exponential coordinates (2,).

    Its columns are the rotated world axes: column 2 is the plane normal / line direction,
    columns 0 and 1 span the plane / the directions perpendicular to the line.
    """
    return so3_exp(jnp.concatenate([rotvec_xy, jnp.zeros((1,), rotvec_xy.dtype)]))


def rotvec_xy_from_direction(direction: jnp.ndarray) -> jnp.ndarray:
    """Exponential coordinates ``(wx, wy)`` with ``plane_frame(w)[:, 2] == +-direction``.

    ``direction`` need not be unit.  The sign is chosen so the rotation angle is at most
    pi/2 (the frame's z column is ``direction`` flipped to ``z >= 0``); both signs describe
    the same plane or line, and this keeps the parameters away from the ``|w| = pi``
    singularity.  Finite value and gradient for a direction along z.
    """
    n = safe_normalize(direction)
    n = jnp.where(n[2] < 0.0, -n, n)
    rho_sq = n[0] * n[0] + n[1] * n[1]
    small = rho_sq < _SMALL_ANGLE_SQ
    rho = jnp.sqrt(jnp.where(small, 1.0, rho_sq))
    # theta / rho with theta = atan2(rho, nz); -> 1 + rho^2 / 3 as rho -> 0 (nz -> 1).
    ratio = jnp.where(small, 1.0 + rho_sq / 3.0, jnp.arctan2(rho, n[2]) / rho)
    return ratio * jnp.array([-n[1], n[0]])

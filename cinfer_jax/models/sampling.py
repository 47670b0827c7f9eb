"""Building blocks of synthetic trajectory samplers (NumPy): smooth hand-like signals,
random frames, and the motions the models share (sliding on a plane or along a line,
turning about an axis).

A model's sampler is ``sampler(rng, t, cfg) -> (position (N, 3), quat (N, 4), params)``:
a smooth motion *on* the constraint with the true parameters (``cfg``: a
:class:`cinfer_jax.synthetic.generator.SyntheticConfig`, ``motion_scale`` metres and
``rotation_scale`` radians of typical excursion).  The generator adds the reaction,
the model's own friction and noise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.geometry import (
    plane_frame, quat_conjugate, quat_exp, quat_multiply, rotation_matrix, rotvec_xy_from_direction)

_qmul = jax.jit(jax.vmap(quat_multiply))
_qexp = jax.jit(jax.vmap(quat_exp))
_rot = jax.jit(jax.vmap(rotation_matrix))


def smooth_signal(rng: np.random.Generator, t: np.ndarray, dim: int, amplitude: float,
                  freqs=(0.1, 0.4), components: int = 3) -> np.ndarray:
    """Sum of random sinusoids (N, dim) with RMS about ``amplitude``: hand-like motion."""
    out = np.zeros((len(t), dim))
    for d in range(dim):
        f = rng.uniform(*freqs, components)
        phase = rng.uniform(0, 2 * np.pi, components)
        amp = rng.uniform(0.5, 1.0, components)
        out[:, d] = (amp[None] * np.sin(2 * np.pi * f[None] * t[:, None] + phase[None])).sum(1)
    return amplitude * out / np.sqrt(np.mean(out**2, axis=0, keepdims=True) + 1e-12)


def random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def random_centre(rng: np.random.Generator) -> np.ndarray:
    """A point in a 0.6 m box around (0, 0, 0.5): where a workspace's constraints sit."""
    return rng.uniform(-0.3, 0.3, 3) + np.array([0.0, 0.0, 0.5])


def orthonormal_pair(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``n`` to a right-handed orthonormal basis."""
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    a = np.cross(n, helper)
    a /= np.linalg.norm(a)
    return a, np.cross(n, a)


def rotations(quat: np.ndarray) -> np.ndarray:
    """``A(q)`` (N, 3, 3) of quaternions (N, 4)."""
    return np.asarray(_rot(jnp.asarray(quat)))


def rotation(quat: np.ndarray) -> np.ndarray:
    """``A(q)`` (3, 3) of one quaternion."""
    return np.asarray(rotation_matrix(jnp.asarray(quat)))


def rotate_about(axis: np.ndarray, angle: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) of ``Rot(axis, angle_i) (x) base``."""
    return np.asarray(_qmul(_qexp(angle[:, None] * axis[None]), np.broadcast_to(base, (len(angle), 4))))


def free_orientation(rng, t, base, scale) -> np.ndarray:
    """Smooth free rotation ``exp(rotvec(t)) (x) base``."""
    return np.asarray(_qmul(_qexp(smooth_signal(rng, t, 3, scale)), np.broadcast_to(base, (len(t), 4))))


def tilted_normal(rng, max_tilt_deg=60.0) -> np.ndarray:
    """A random direction within ``max_tilt_deg`` of +z (tables, walls, ramps)."""
    tilt = np.deg2rad(rng.uniform(0, max_tilt_deg))
    az = rng.uniform(0, 2 * np.pi)
    return np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])


def body_origin(contact_world: np.ndarray, quat: np.ndarray, contact_body: np.ndarray) -> np.ndarray:
    """Body origins (N, 3) that put the body point ``contact_body`` at ``contact_world``."""
    return contact_world - np.einsum("nij,j->ni", rotations(quat), contact_body)


def plane_motion(rng, t, cfg, normal, point) -> np.ndarray:
    """Smooth 2-D motion (N, 3) in the plane through ``point`` with ``normal``."""
    e1, e2 = orthonormal_pair(normal)
    uv = smooth_signal(rng, t, 2, cfg.motion_scale)
    return point + uv[:, :1] * e1 + uv[:, 1:] * e2


def line_motion(rng, t, cfg, direction, point) -> np.ndarray:
    """Smooth motion (N, 3) along the line through ``point`` with ``direction``."""
    s = smooth_signal(rng, t, 1, 1.2 * cfg.motion_scale)
    return point + s * direction


def axis_direction(rng) -> tuple[np.ndarray, np.ndarray]:
    """A random axis as the models parameterise it: ``(w, plane_frame(w))``, column 2 the
    unit axis."""
    w = np.asarray(rotvec_xy_from_direction(jnp.asarray(random_unit(rng))))
    return w, np.asarray(plane_frame(jnp.asarray(w)))


def turn_angle(rng, t, amplitude: float = 0.6) -> np.ndarray:
    """A smooth rotation angle (N,) of RMS ``amplitude`` rad (a hand turning a knob)."""
    return smooth_signal(rng, t, 1, amplitude, freqs=(0.08, 0.3))[:, 0]


def hinge(rng, t, cfg, radius_range=(0.08, 0.2)):
    """``(axis, center, w, angle, radius)`` of a random hinge turning smoothly."""
    axis, center = random_unit(rng), random_centre(rng)
    w = np.asarray(rotvec_xy_from_direction(jnp.asarray(axis)))
    axis = np.asarray(plane_frame(jnp.asarray(w)))[:, 2]
    angle = turn_angle(rng, t)
    radius = rng.uniform(*radius_range)
    return axis, center, w, angle, radius


def rebase(quat: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """``quat`` (N, 4) turned so that its first sample is ``q0`` (continuous orientation)."""
    rel = np.asarray(quat_multiply(jnp.asarray(q0), quat_conjugate(jnp.asarray(quat[0]))))
    return np.asarray(jax.vmap(lambda q: quat_multiply(jnp.asarray(rel), q))(jnp.asarray(quat)))

"""Physically consistent synthetic demonstrations, with ground truth.

For a model, :func:`generate` draws random true geometry and a smooth motion *on* the
constraint (each model's sampler parameterises its configuration space directly), then
builds the wrench the paper's physics allows:

* reaction: ``F_r = -Phi_r^T lam``, ``N_r = -Phi_pi^T lam`` with smooth random multipliers
  ``lam(t)`` (a steady press plus variation), so it lies exactly in the span virtual
  work admits;
* friction: by the model's friction law, opposing the motion with magnitude
  ``mu |F_r|`` (sliding point or face contact), a moment about the spin axis, or a
  moment about the hinge axis (axial);
* noise: Gaussian on position, orientation (a random rotation vector), force and moment.

Velocities for friction come from the noise-free trajectory; the returned
:class:`~cinfer_jax.data.Demonstration` re-estimates them from the noisy poses, as with
real data.
Everything here is NumPy plus the library's own Jacobians; seeds make it reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.data import Demonstration, rotate_wrench
from cinfer_jax.geometry import plane_frame, quat_exp, quat_multiply, rotation_matrix, rotvec_xy_from_direction
from cinfer_jax.models._common import line_params, plane_params
from cinfer_jax.models.base import get_model
from cinfer_jax.velocity import angular_velocity_from_rates
from cinfer_jax.wrench import constraint_jacobians


@dataclass(frozen=True)
class NoiseConfig:
    """Standard deviations of the measurement noise."""

    position: float = 3e-4  # m
    orientation_deg: float = 0.3  # degrees
    force: float = 0.05  # N
    moment: float = 0.005  # N m


@dataclass(frozen=True)
class SyntheticConfig:
    """How a synthetic demonstration is made.

    duration, rate: seconds and Hz.  press_force: mean magnitude of the multipliers of
    length-valued constraint equations (N); press_moment: the same for orientation
    equations (N m).  friction: sliding friction coefficient; spin_friction: friction
    moment per newton of reaction (m).  motion_scale: typical excursion along free
    directions (m); rotation_scale: typical rotation of free orientations (rad).
    """

    duration: float = 10.0
    rate: float = 120.0
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    press_force: float = 4.0
    press_moment: float = 0.3
    friction: float = 0.3
    spin_friction: float = 0.01
    motion_scale: float = 0.12
    rotation_scale: float = 0.35


@dataclass(frozen=True)
class SyntheticTruth:
    """Ground truth of a synthetic demonstration: the model, its parameters and geometry."""

    model: str
    params: dict
    geometry: dict
    multipliers: np.ndarray  # (N, k)
    velocity: np.ndarray  # (N, 3) noise-free linear velocity of the body origin
    angular_velocity: np.ndarray  # (N, 3) noise-free angular velocity


# -- smooth random signals -----------------------------------------------------------------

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


def orthonormal_pair(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``n`` to a right-handed orthonormal basis."""
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    a = np.cross(n, helper)
    a /= np.linalg.norm(a)
    return a, np.cross(n, a)


_qmul = jax.jit(jax.vmap(quat_multiply))
_qexp = jax.jit(jax.vmap(quat_exp))
_rot = jax.jit(jax.vmap(rotation_matrix))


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


def _plane_params(normal, point):
    """(w, unit normal as parameterised, d) of the plane through ``point``."""
    p = plane_params(jnp.asarray(normal), jnp.asarray(point))
    w = np.asarray(p["normal_rotvec"])
    return w, np.asarray(plane_frame(p["normal_rotvec"]))[:, 2], float(p["offset"])


def _line_params(direction, point):
    """(w, line frame, (dx, dy)) of the line through ``point``."""
    p = line_params(jnp.asarray(direction), jnp.asarray(point))
    return np.asarray(p["line_rotvec"]), np.asarray(plane_frame(p["line_rotvec"])), np.asarray(p["line_offset"])


# -- per-model samplers: (rng, t, cfg) -> (position (N,3), quat (N,4), params) ---------------

SAMPLERS: dict[str, Callable] = {}


def register_sampler(name: str):
    """Decorator: register a trajectory sampler for a model (for user models too)."""
    def deco(fn):
        SAMPLERS[name] = fn
        return fn
    return deco


def _centre(rng):
    return rng.uniform(-0.3, 0.3, 3) + np.array([0.0, 0.0, 0.5])


def _plane_motion(rng, t, cfg, normal, point):
    e1, e2 = orthonormal_pair(normal)
    uv = smooth_signal(rng, t, 2, cfg.motion_scale)
    return point + uv[:, :1] * e1 + uv[:, 1:] * e2


@register_sampler("point_on_plane")
def _sample_point_on_plane(rng, t, cfg):
    normal, point = tilted_normal(rng), _centre(rng)
    w, n, d = _plane_params(normal, point)
    contact_body = random_unit(rng) * rng.uniform(0.08, 0.18)
    quat = free_orientation(rng, t, random_quat(rng), cfg.rotation_scale)
    contact_world = _plane_motion(rng, t, cfg, n, point)
    position = contact_world - np.einsum("nij,j->ni", np.asarray(_rot(quat)), contact_body)
    return position, quat, {"contact_body": contact_body, "normal_rotvec": w, "offset": d}


@register_sampler("planar_relaxed")
def _sample_planar_relaxed(rng, t, cfg):
    normal, point = tilted_normal(rng), _centre(rng)
    w, n, d = _plane_params(normal, point)
    quat = free_orientation(rng, t, random_quat(rng), cfg.rotation_scale)
    return _plane_motion(rng, t, cfg, n, point), quat, {"normal_rotvec": w, "offset": d}


@register_sampler("planar")
def _sample_planar(rng, t, cfg):
    normal, point = tilted_normal(rng), _centre(rng)
    w, n, d = _plane_params(normal, point)
    base = random_quat(rng)
    spin = smooth_signal(rng, t, 1, 2.5 * cfg.rotation_scale)[:, 0]
    quat = rotate_about(n, spin, base)
    body_normal = np.asarray(rotation_matrix(jnp.asarray(base))).T @ n
    return _plane_motion(rng, t, cfg, n, point), quat, {"body_normal": body_normal, "normal_rotvec": w, "offset": d}


def _line_motion(rng, t, cfg, direction, point):
    s = smooth_signal(rng, t, 1, 1.2 * cfg.motion_scale)
    return point + s * direction


@register_sampler("point_on_line")
def _sample_point_on_line(rng, t, cfg):
    direction, point = random_unit(rng), _centre(rng)
    w, frame, offset = _line_params(direction, point)
    contact_body = random_unit(rng) * rng.uniform(0.08, 0.18)
    quat = free_orientation(rng, t, random_quat(rng), cfg.rotation_scale)
    contact_world = _line_motion(rng, t, cfg, frame[:, 2], point)
    position = contact_world - np.einsum("nij,j->ni", np.asarray(_rot(quat)), contact_body)
    return position, quat, {"contact_body": contact_body, "line_rotvec": w, "line_offset": offset}


@register_sampler("prismatic_relaxed")
def _sample_prismatic_relaxed(rng, t, cfg):
    direction, point = random_unit(rng), _centre(rng)
    w, frame, offset = _line_params(direction, point)
    quat = free_orientation(rng, t, random_quat(rng), cfg.rotation_scale)
    return _line_motion(rng, t, cfg, frame[:, 2], point), quat, {"line_rotvec": w, "line_offset": offset}


@register_sampler("prismatic")
def _sample_prismatic(rng, t, cfg):
    direction, point = random_unit(rng), _centre(rng)
    w, frame, offset = _line_params(direction, point)
    base = random_quat(rng)
    rot0 = np.asarray(rotation_matrix(jnp.asarray(base)))
    quat = np.broadcast_to(base, (len(t), 4)).copy()
    params = {"body_axis": rot0.T @ frame[:, 2], "body_perp": rot0.T @ frame[:, 1], "line_rotvec": w,
              "line_offset": offset}
    return _line_motion(rng, t, cfg, frame[:, 2], point), quat, params


def _hinge(rng, t, cfg, radius_range=(0.08, 0.2)):
    axis, center = random_unit(rng), _centre(rng)
    w = np.asarray(rotvec_xy_from_direction(jnp.asarray(axis)))
    axis = np.asarray(plane_frame(jnp.asarray(w)))[:, 2]
    angle = smooth_signal(rng, t, 1, 0.6, freqs=(0.08, 0.3))[:, 0]
    radius = rng.uniform(*radius_range)
    return axis, center, w, angle, radius


@register_sampler("axial")
def _sample_axial(rng, t, cfg):
    axis, center, w, angle, radius = _hinge(rng, t, cfg)
    base = random_quat(rng)
    rot0 = np.asarray(rotation_matrix(jnp.asarray(base)))
    u, _ = orthonormal_pair(axis)
    offset_world = -radius * u  # from the body origin (at center + radius u) to the axis
    body_offset = rot0.T @ offset_world
    body_perp = rot0.T @ np.cross(axis, u)
    quat = rotate_about(axis, angle, base)
    position = center - np.einsum("nij,j->ni", np.asarray(_rot(quat)), body_offset)
    return position, quat, {"body_offset": body_offset, "body_perp": body_perp, "center": center, "axis_rotvec": w}


@register_sampler("axial_relaxed")
def _sample_axial_relaxed(rng, t, cfg):
    axis, center, w, angle, radius = _hinge(rng, t, cfg)
    u, v = orthonormal_pair(axis)
    position = center + radius * (np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * v)
    quat = free_orientation(rng, t, random_quat(rng), cfg.rotation_scale)
    return position, quat, {"center": center, "axis_rotvec": w, "radius": radius}


# -- wrench --------------------------------------------------------------------------------

def _unit_rows(x, floor=1e-9):
    return x / np.sqrt(np.sum(x * x, axis=-1, keepdims=True) + floor**2)


def friction_wrench(model_name, force_r, position, quat, velocity, omega, params, cfg):
    """Friction (F_mu, N_mu) following each built-in model's friction law (N, 3) each."""
    mag = cfg.friction * np.linalg.norm(force_r, axis=1, keepdims=True)
    spin = cfg.spin_friction * np.linalg.norm(force_r, axis=1, keepdims=True)
    zeros = np.zeros_like(force_r)
    if model_name in ("point_on_plane", "point_on_line"):
        s = np.einsum("nij,j->ni", np.asarray(_rot(quat)), params["contact_body"])
        f_mu = -mag * _unit_rows(velocity + np.cross(omega, s))
        return f_mu, np.cross(s, f_mu)
    if model_name == "prismatic":
        return -mag * _unit_rows(velocity), zeros
    if model_name == "axial":
        return zeros, -spin * _unit_rows(omega)
    # planar, planar_relaxed, prismatic_relaxed, axial_relaxed (and unknown models):
    # sliding friction along the motion, spin friction about the rotation.
    return -mag * _unit_rows(velocity), -spin * _unit_rows(omega)


def _multipliers(rng, t, phi_r, phi_pi, cfg):
    """Smooth random multipliers (N, k) sized so each equation presses with press_force
    (length-valued rows) or press_moment (orientation rows)."""
    n, k = phi_r.shape[:2]
    lam = np.zeros((n, k))
    for j in range(k):
        trans = np.linalg.norm(phi_r[:, j], axis=1)
        rot = np.linalg.norm(phi_pi[:, j], axis=1)
        level = np.where(trans > 1e-6, cfg.press_force / np.maximum(trans, 1e-6), cfg.press_moment / np.maximum(rot, 1e-6))
        sign = rng.choice([-1.0, 1.0])
        steady = 1.0 if j == 0 else rng.uniform(-0.8, 0.8)
        shape = steady + 0.35 * smooth_signal(rng, t, 1, 1.0, freqs=(0.1, 0.6))[:, 0]
        lam[:, j] = sign * level * shape
    return lam


def generate(model: str, seed: int = 0, config: SyntheticConfig | None = None, *,
             wrench_frame: str = "world") -> tuple[Demonstration, SyntheticTruth]:
    """A synthetic demonstration of ``model`` and its ground truth."""
    cfg = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(cfg.duration * cfg.rate))) / cfg.rate
    position, quat, force, moment, truth = constrained_piece(model, rng, t, cfg)
    return noisy_demonstration(rng, t, position, quat, force, moment, cfg.noise, wrench_frame), truth


def constrained_piece(model: str, rng: np.random.Generator, t: np.ndarray, cfg: SyntheticConfig):
    """Noise-free ``(position, quat, force, moment, truth)`` of one constrained motion."""
    m = get_model(model)
    if m.name not in SAMPLERS:
        raise ValueError(f"no synthetic sampler registered for model {m.name!r}")
    position, quat, params = SAMPLERS[m.name](rng, t, cfg)
    params = {k: np.asarray(v, dtype=float) for k, v in params.items()}
    alpha = jax.tree_util.tree_map(jnp.asarray, params)
    velocity = np.gradient(position, t, axis=0)
    omega = angular_velocity_from_rates(quat, np.gradient(quat, t, axis=0))
    jac = jax.jit(jax.vmap(lambda r, q: constraint_jacobians(m.phi, r, q, alpha)))
    phi_r, phi_pi = (np.asarray(x) for x in jac(jnp.asarray(position), jnp.asarray(quat)))
    lam = _multipliers(rng, t, phi_r, phi_pi, cfg)
    force_r = -np.einsum("nkj,nk->nj", phi_r, lam)
    moment_r = -np.einsum("nkj,nk->nj", phi_pi, lam)
    f_mu, n_mu = friction_wrench(m.name, force_r, position, quat, velocity, omega, params, cfg)
    truth = SyntheticTruth(m.name, params, {k: np.asarray(v) for k, v in m.geometry(alpha).items()}, lam, velocity, omega)
    return position, quat, force_r + f_mu, moment_r + n_mu, truth


def noisy_demonstration(rng, t, position, quat, force, moment, noise: NoiseConfig,
                        wrench_frame: str = "world") -> Demonstration:
    """Add measurement noise and build a Demonstration (velocities re-estimated)."""
    n = len(t)
    pos = position + rng.normal(scale=noise.position, size=(n, 3))
    dq = _qexp(jnp.asarray(rng.normal(scale=np.deg2rad(noise.orientation_deg), size=(n, 3))))
    q_noisy = np.asarray(_qmul(dq, jnp.asarray(quat)))
    f = force + rng.normal(scale=noise.force, size=(n, 3))
    mo = moment + rng.normal(scale=noise.moment, size=(n, 3))
    if wrench_frame == "body":  # a sensor reports in its own axes (with the true orientation)
        f, mo = rotate_wrench(quat, f, mo, to="body")
    return Demonstration.from_arrays(t, pos, q_noisy, f, mo, wrench_frame=wrench_frame)

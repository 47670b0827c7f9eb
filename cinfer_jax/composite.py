"""Composite synthetic recordings: several constraints separated by free motion, with a
loaded carry, and their ground-truth spans (e.g. the paper's espresso task).

Pieces are generated noise-free and joined by free-space transitions (smoothstep in
position, slerp in orientation, no contact force), then noise is added once to the
whole recording and velocities are estimated from it, as for real data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.data import Demonstration
from cinfer_jax.geometry import quat_conjugate, quat_exp, quat_log, quat_multiply, rotation_matrix
from cinfer_jax.models.base import get_model  # noqa: F401
from cinfer_jax.synthetic import SyntheticConfig, constrained_piece, free_orientation, noisy_demonstration

GRAVITY = 9.81


@dataclass(frozen=True)
class Span:
    """Ground truth of one part of a composite: samples ``[start_index, end_index)``.

    kind: ``"constraint"`` (``model`` and ``geometry`` set), ``"carry"`` (free motion with
    a load: force but no constraint) or ``"free"``.
    """

    start_index: int
    end_index: int
    kind: str
    model: str | None = None
    geometry: dict = field(default_factory=dict)


def _smoothstep(x):
    return x * x * (3.0 - 2.0 * x)


def free_transition(t, p0, q0, p1, q1):
    """Free-space motion from pose 0 to pose 1 over times ``t`` (no contact)."""
    s = _smoothstep((t - t[0]) / max(t[-1] - t[0], 1e-9))[:, None]
    position = p0 + s * (p1 - p0)
    q1 = q1 if q0 @ q1 >= 0 else -q1
    rel = np.asarray(quat_log(quat_multiply(quat_conjugate(jnp.asarray(q0)), jnp.asarray(q1))))
    quat = np.asarray(jax.vmap(lambda a: quat_multiply(jnp.asarray(q0), quat_exp(a * jnp.asarray(rel))))(jnp.asarray(s[:, 0])))
    return position, quat, np.zeros_like(position), np.zeros_like(position)


def loaded_carry(rng, t, p0, q0, mass=0.2, load_offset=(0.0, 0.0, -0.06), travel=0.35, lift=0.12):
    """Carrying an object (e.g. a coffee pod) along a non-planar 3D path while accelerating.

    The measured force is the load's weight and inertia, ``m (a + g e_z)``, and the moment
    that of the load hanging at ``load_offset`` (body frame) from the sensor: forces with
    no constraint behind them, which the null hypothesis must reject.
    """
    tau = (t - t[0]) / max(t[-1] - t[0], 1e-9)
    direction = rng.normal(size=3)
    direction[2] = 0.0
    direction /= np.linalg.norm(direction)
    side = np.cross([0.0, 0.0, 1.0], direction)
    position = (p0 + travel * _smoothstep(tau)[:, None] * direction + lift * np.sin(np.pi * tau)[:, None] * np.array([0, 0, 1.0])
                + 0.08 * np.sin(2 * np.pi * tau)[:, None] * side)
    quat = free_orientation(rng, t, q0, 0.3)
    accel = np.gradient(np.gradient(position, t, axis=0), t, axis=0)
    force = mass * (accel + np.array([0.0, 0.0, GRAVITY]))
    rot = np.asarray(jax.vmap(rotation_matrix)(jnp.asarray(quat)))
    moment = np.cross(rot @ np.asarray(load_offset), force)
    return position, quat, force, moment


class _Recording:
    """Pieces of a composite recording appended in order, with their spans; noise is
    added once, to the whole, by :meth:`finish`."""

    def __init__(self, cfg: SyntheticConfig):
        self.cfg, self.dt, self.parts, self.spans, self.count = cfg, 1.0 / cfg.rate, [], [], 0

    def times(self, duration):
        return np.arange(max(int(round(duration * self.cfg.rate)), 2)) * self.dt

    def add(self, arrays, kind, model=None, geometry=None):
        n = len(arrays[0])
        self.spans.append(Span(self.count, self.count + n, kind, model, geometry or {}))
        self.parts.append(arrays)
        self.count += n

    def hold(self, position, quat, duration):
        """Still at ``position``/``quat`` (3,)/(4,) for ``duration`` s, unloaded."""
        n = len(self.times(duration))
        self.add((np.repeat(position[None], n, 0), np.repeat(quat[None], n, 0), np.zeros((n, 3)), np.zeros((n, 3))),
                 "free")

    def finish(self, rng) -> tuple[Demonstration, list[Span]]:
        position, quat, force, moment = (np.concatenate([p[j] for p in self.parts]) for j in range(4))
        t = np.arange(len(position)) * self.dt
        return noisy_demonstration(rng, t, position, quat, force, moment, self.cfg.noise), self.spans


def composite(pieces, seed: int = 0, config: SyntheticConfig | None = None, free_duration: float = 1.0,
              lead_duration: float = 0.5) -> tuple[Demonstration, list[Span]]:
    """A recording of ``pieces``, each ``(kind_or_model, duration_s)``: a model name, or
    ``"carry"``; joined by ``free_duration`` seconds of free motion."""
    cfg = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    rec = _Recording(cfg)
    for i, (kind, duration) in enumerate(pieces):
        t = rec.times(duration)
        if kind == "carry":
            p0, q0 = ((rec.parts[-1][0][-1], rec.parts[-1][1][-1]) if rec.parts
                      else (np.array([0.0, 0.0, 0.5]), np.array([1.0, 0, 0, 0])))
            arrays = loaded_carry(rng, t, p0, q0)
            truth = None
        else:
            position, quat, force, moment, truth = constrained_piece(kind, rng, t, cfg)
            arrays = (position, quat, force, moment)
        if rec.parts:  # free transition from the previous piece's end to this one's start
            prev = rec.parts[-1]
            rec.add(free_transition(rec.times(free_duration), prev[0][-1], prev[1][-1], arrays[0][0], arrays[1][0]),
                    "free")
        else:
            rec.hold(arrays[0][0], arrays[1][0], lead_duration)
        if kind == "carry":
            rec.add(arrays, "carry")
        else:
            rec.add(arrays, "constraint", kind, truth.geometry)
    rec.hold(rec.parts[-1][0][-1], rec.parts[-1][1][-1], lead_duration)
    return rec.finish(rng)


ESPRESSO_MODELS = ("planar_relaxed", "prismatic_relaxed", "axial_relaxed")
ESPRESSO_METHODS = {"prismatic_relaxed": "kinematic", "axial_relaxed": "kinematic"}


def espresso_task(seed: int = 0, lift_cup_probability: float = 0.0, config: SyntheticConfig | None = None,
                  duration: float = 3.0) -> tuple[Demonstration, list[Span]]:
    """The paper's situated task: slide a cup (planar-relaxed), pull a drawer
    (prismatic-relaxed), carry a pod while accelerating (loaded free motion), close a
    lever (axial-relaxed).  With ``lift_cup_probability`` the cup is lifted (carried)
    instead of slid, so there is no planar constraint."""
    rng = np.random.default_rng(seed + 10_000)
    cup = "carry" if rng.uniform() < lift_cup_probability else "planar_relaxed"
    pieces = [(cup, duration), ("prismatic_relaxed", duration), ("carry", 2.0), ("axial_relaxed", duration)]
    return composite(pieces, seed=seed, config=config)


# -- contiguous composites: one constraint straight after another, no free space ---------

def _continuation(kind: str, previous: tuple | None, rng, t, cfg: SyntheticConfig):
    """``(position, quat, params)`` of constraint ``kind`` starting at the pose where
    ``previous`` ``(model, position, quat, params)`` ended, continuing its geometry where
    a task would: a pen leaves the paper's plane along a ruler edge lying *in* that
    plane (same pen tip), a drawer or slide starts from where the hand is, a lid turns
    about an axis through where the slide stopped.  None: the model's own sampler."""
    from cinfer_jax.models import sampling as S  # noqa: PLC0415
    from cinfer_jax.models._common import true_line  # noqa: PLC0415

    if previous is None:
        return None
    prev_model, p_end, q_end, prev_params = previous
    rot_end = S.rotation(q_end)
    if kind == "point_on_line":
        if "contact_body" not in prev_params or "normal_rotvec" not in prev_params:
            raise ValueError(f"point_on_line continues a point_on_plane piece, not {prev_model!r}")
        contact_body = np.asarray(prev_params["contact_body"])
        normal = np.asarray(get_plane_normal(prev_params))
        contact = p_end + rot_end @ contact_body
        e1, e2 = S.orthonormal_pair(normal)
        angle = rng.uniform(0, 2 * np.pi)
        direction = np.cos(angle) * e1 + np.sin(angle) * e2  # a ruler edge lying in the paper's plane
        line, frame = true_line(direction, contact)
        s = S.smooth_signal(rng, t, 1, 1.2 * cfg.motion_scale)
        quat = _rebase(S.free_orientation(rng, t, q_end, cfg.rotation_scale), q_end)
        position = S.body_origin(contact + (s - s[:1]) * frame[:, 2], quat, contact_body)
        return position, quat, {"contact_body": contact_body, **line}
    if kind in ("prismatic", "prismatic_relaxed"):
        direction = S.random_unit(rng)
        line, frame = true_line(direction, p_end)
        s = S.smooth_signal(rng, t, 1, 1.2 * cfg.motion_scale)
        position = p_end + (s - s[:1]) * frame[:, 2]
        if kind == "prismatic":
            quat = np.broadcast_to(q_end, (len(t), 4)).copy()
            return position, quat, {"body_axis": rot_end.T @ frame[:, 2], "body_perp": rot_end.T @ frame[:, 1], **line}
        quat = _rebase(S.free_orientation(rng, t, q_end, cfg.rotation_scale), q_end)
        return position, quat, line
    if kind in ("planar", "planar_relaxed"):
        raise ValueError(f"no contiguous continuation for {kind!r}: put it first")
    if kind == "axial":
        axis = S.random_unit(rng)
        from cinfer_jax.geometry import plane_frame, rotvec_xy_from_direction  # noqa: PLC0415

        w = np.asarray(rotvec_xy_from_direction(jnp.asarray(axis)))
        axis = np.asarray(plane_frame(jnp.asarray(w)))[:, 2]
        u, _ = S.orthonormal_pair(axis)
        radius = rng.uniform(0.08, 0.2)
        center = p_end - radius * u  # the body origin sits at center + radius u when the turn starts
        angle = S.turn_angle(rng, t)
        quat = S.rotate_about(axis, angle - angle[0], q_end)
        body_offset = rot_end.T @ (-radius * u)
        body_perp = rot_end.T @ np.cross(axis, u)
        position = S.body_origin(center, quat, body_offset)
        return position, quat, {"body_offset": body_offset, "body_perp": body_perp, "center": center, "axis_rotvec": w}
    raise ValueError(f"no contiguous continuation for {kind!r} (supported: point_on_line, prismatic, "
                     "prismatic_relaxed, axial, carry)")


def get_plane_normal(params) -> np.ndarray:
    from cinfer_jax.geometry import plane_frame  # noqa: PLC0415

    return np.asarray(plane_frame(jnp.asarray(params["normal_rotvec"])))[:, 2]


def _rebase(quat, q0):
    """``quat`` (N, 4) turned so that its first sample is ``q0`` (continuous orientation)."""
    rel = np.asarray(quat_multiply(jnp.asarray(q0), quat_conjugate(jnp.asarray(quat[0]))))
    return np.asarray(jax.vmap(lambda q: quat_multiply(jnp.asarray(rel), q))(jnp.asarray(quat)))


def contiguous_composite(pieces, seed: int = 0, config: SyntheticConfig | None = None,
                         lead_duration: float = 0.5) -> tuple[Demonstration, list[Span]]:
    """A recording of ``pieces`` ``(kind_or_model, duration_s)`` that follow each other
    **without free space**: each starts at the pose where the previous ended (pose
    continuous, velocity and force not), its geometry continuing the previous one (see
    :func:`_continuation`); a ``"carry"`` lifts off straight from the previous contact
    while loaded, so the force never drops.  Still, unloaded ``lead_duration`` before and
    after; noise is added once to the whole recording."""
    cfg = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    rec = _Recording(cfg)
    previous = None
    body = []
    for kind, duration in pieces:
        t = rec.times(duration)
        if kind == "carry":
            p0, q0 = (previous[1], previous[2]) if previous else (np.array([0.0, 0.0, 0.5]), np.array([1.0, 0, 0, 0]))
            arrays = loaded_carry(rng, t, p0, q0)
            body.append((arrays, "carry", None, None))
            previous = ("carry", arrays[0][-1], arrays[1][-1], {})
            continue
        motion = _continuation(kind, previous, rng, t, cfg)
        position, quat, force, moment, truth = constrained_piece(kind, rng, t, cfg, motion=motion)
        body.append(((position, quat, force, moment), "constraint", kind, truth.geometry))
        previous = (kind, position[-1], quat[-1], truth.params)
    first, last = body[0][0], body[-1][0]
    rec.hold(first[0][0], first[1][0], lead_duration)
    for arrays, kind, model, geometry in body:
        rec.add(arrays, kind, model, geometry)
    rec.hold(last[0][-1], last[1][-1], lead_duration)
    return rec.finish(rng)


CONTIGUOUS_TASKS = {
    "pen_ruler": (("point_on_plane", 3.0), ("point_on_line", 3.0)),
    "slide_carry_drawer": (("planar_relaxed", 3.0), ("carry", 2.0), ("prismatic_relaxed", 3.0)),
    "drawer_turn": (("prismatic", 3.0), ("axial", 3.0)),
}

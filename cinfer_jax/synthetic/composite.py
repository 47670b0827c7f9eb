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

from cinfer_jax.core.geometry import quat_conjugate, quat_exp, quat_log, quat_multiply, rotation_matrix
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.models.base import get_model, list_models
from cinfer_jax.synthetic.generator import SyntheticConfig, constrained_piece, free_orientation, noisy_demonstration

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
    ``previous`` ``(model, position, quat, params)`` ended, by the model's own
    ``continuation`` (its file says how: a pen leaves the paper along a ruler edge in its
    plane, a drawer starts from where the hand is).  None: the model's own sampler."""
    if previous is None:
        return None
    model = get_model(kind)
    if model.continuation is None:
        able = ", ".join(n for n in list_models() if get_model(n).continuation is not None)
        raise ValueError(f"no contiguous continuation for {kind!r}: put it first (models with one: {able}; "
                         "or a carry)")
    return model.continuation(previous, rng, t, cfg)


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


def recurring_composite(models=ESPRESSO_MODELS, repeats: int = 5, seed: int = 0, config: SyntheticConfig | None = None,
                        durations=(2.5, 4.0), free_duration: float = 1.0,
                        lead_duration: float = 0.5) -> tuple[Demonstration, list[Span]]:
    """A recording where each of ``models`` recurs ``repeats`` times with the **same
    geometry and other motions** (the same drawer opened again), interleaved
    (``A B C A B C ...``), joined by free motion; each occurrence lasts a duration drawn
    from ``durations`` (s).

    How: each model's sampler is run with the same seed every time (so it draws the same
    geometry) over times of another length (so the motion along the constraint and the
    contact force differ).  A sampler whose geometry depends on the duration cannot make
    repeats this way: a ``ValueError`` names it."""
    cfg = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    geometry_seeds = {m: int(rng.integers(2**31)) for m in models}
    rec = _Recording(cfg)
    first: dict = {}
    for k in range(repeats):
        for kind in models:
            t = rec.times(float(rng.uniform(*durations)))
            position, quat, force, moment, truth = constrained_piece(kind, np.random.default_rng(geometry_seeds[kind]),
                                                                     t, cfg)
            if kind in first and any(not np.allclose(first[kind][key], value) for key, value in truth.geometry.items()):
                raise ValueError(f"model {kind!r}: its sampler's geometry depends on the duration; it cannot recur")
            first.setdefault(kind, truth.geometry)
            if rec.parts:
                prev = rec.parts[-1]
                rec.add(free_transition(rec.times(free_duration), prev[0][-1], prev[1][-1], position[0], quat[0]),
                        "free")
            else:
                rec.hold(position[0], quat[0], lead_duration)
            rec.add((position, quat, force, moment), "constraint", kind, truth.geometry)
    rec.hold(rec.parts[-1][0][-1], rec.parts[-1][1][-1], lead_duration)
    return rec.finish(rng)

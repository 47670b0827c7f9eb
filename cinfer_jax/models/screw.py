r"""Screw (helical joint): turning about an axis moves the body along it by ``pitch``
metres per radian (a lead screw, a bayonet or twist lock).  1 DOF.

With the axis frame ``e^w = [e1 e2 a]`` (``a`` the axis) through ``p = e^w [dx dy 0]``,
the body point ``c = r + A(q) t_bar`` and the turn angle
``theta = atan2((A u_bar) . e2, (A u_bar) . e1)`` of a body reference ``u_bar``::

    Phi_1,2 = (c - p)^T [e1 e2] = 0            (metres: c on the axis)
    Phi_3   = c^T a - h theta - d = 0          (metres: the helix, pitch h, signed)
    Phi_4,5 = (A(q) s_bar)^T [e1 e2] = 0       (angles: s_bar stays along the axis)

``s_bar`` (unit) is the body vector along the axis, ``u_bar`` (unit, perpendicular to it)
where the angle is measured from; ``t_bar`` the body vector from the origin to the axis,
kept perpendicular to ``s_bar`` (as the cylindrical joint's), so ``c`` is the axis point
nearest the body origin; ``d`` (the helix' phase) is where ``c`` is along the axis,
``c^T a``, when ``theta = 0``.  The phase is a parameter of its own rather than
``t_bar``'s along-axis part: ``c`` moves with orientation noise by ``|t_bar|`` times it,
and an along-axis part would be an arbitrary lever (the distance to the point nearest
the world origin, 0.1-0.7 m in the synthetic recordings) the fit could shorten by
tilting the axis (errors in the variables): with the phase in ``t_bar`` the fitted axis
was off by several standard errors and its 95 % region rarely covered the truth; with it
separate the axis and pitch errors are smaller and the regions cover the truth, by
either method (figures: benchmarks/README.md, cinfer_jax.models.screw;
``experiments/calibration.py``).
``atan2`` gives ``theta`` only in ``(-pi, pi]``, so ``u_bar`` is held where the initial
guess puts it (``stop_gradient``: at ``e1`` for the first sample, ``theta ~ 0`` there) and
the whole angle is ``theta + 2 pi m`` with the turn count
``m = round((a . turned - theta) / 2 pi)`` from the rotation the recording has turned
since its first sample (``turned``, :attr:`cinfer_jax.data.batch.SampleBatch.turned`): a lead
screw turned three times advances ``6 pi h``, not a sawtooth of ``2 pi h``.  ``m`` is
piecewise constant (no gradient), right while the first sample's angle and the turned
angle's error stay within half a turn.  Without ``turned`` (a single pose) the angle is
taken within half a turn.  Friction: the thread's, removed by its work
(:class:`cinfer_jax.core.friction.Thread`).  Geometry: ``axis``, ``point`` (closest to the world
origin), ``pitch`` (independent of the axis' sign; right-handed positive).
"""

import jax
import jax.numpy as jnp

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotation_matrix
from cinfer_jax.models import (
    LINE_OFFSET, LINE_ROTVEC, Direction, Param, Pitch, Point, across_to_axis, body_vector, line_params, random_direction,
    register_model, true_line)
from cinfer_jax.models import sampling as S


def _axis(alpha):
    return plane_frame(alpha["axis_rotvec"])[:, 2]


def _point(alpha):
    return plane_frame(alpha["axis_rotvec"])[:, :2] @ alpha["axis_offset"]


def _atan2(y, x):
    """``atan2`` with finite gradients at ``(0, 0)``."""
    ok = x * x + y * y > 1e-30
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), 0.0)


def _start(stats, direction, point=None):
    line = line_params(direction, stats.circle_center if point is None else point)
    frame = plane_frame(line["line_rotvec"])
    axis = frame[:, 2]
    to_axis = across_to_axis(stats, frame[:, :2] @ line["line_offset"], axis)
    return {"axis_rotvec": line["line_rotvec"], "axis_offset": line["line_offset"], "pitch": 0.0 * stats.scale,
            "phase": (stats.position_ref + to_axis) @ axis,
            "body_axis": body_vector(stats, axis), "body_ref": body_vector(stats, frame[:, 0]),
            "body_offset": body_vector(stats, to_axis)}


def _sample(rng, t, cfg):
    """Turn about a random axis, advancing 3-8 mm per radian (either hand)."""
    direction, center = S.random_unit(rng), S.random_centre(rng)
    line, frame = true_line(direction, center)
    axis, base = frame[:, 2], S.random_quat(rng)
    rot0, u = S.rotation(base), S.orthonormal_pair(axis)[0]
    pitch = rng.choice([-1.0, 1.0]) * rng.uniform(0.003, 0.008)
    offset = rot0.T @ (-rng.uniform(0.03, 0.12) * u)  # origin to the axis, across it
    angle = S.turn_angle(rng, t)  # RMS 0.6 rad: within 2.94 rad of any sample, no wrap of theta
    quat = S.rotate_about(axis, angle, base)
    position = S.body_origin(center + pitch * angle[:, None] * axis, quat, offset)
    params = {"axis_rotvec": line["line_rotvec"], "axis_offset": line["line_offset"], "pitch": pitch,
              "phase": center @ axis,
              "body_axis": rot0.T @ axis, "body_ref": rot0.T @ frame[:, 0], "body_offset": offset}
    return position, quat, params


@register_model(
    "screw",
    params={"axis_rotvec": LINE_ROTVEC, "axis_offset": LINE_OFFSET,
            "pitch": Param((), length=True, doc="h: advance along the axis per radian (m/rad, signed)"),
            "phase": Param((), length=True, doc="d: where the body point is along the axis (c . a, m) at theta = 0"),
            "body_axis": Param((3,), unit=True, init="direction", doc="s_bar: body vector along the axis"),
            # Turning u_bar about the axis by d shifts theta by d, which the phase absorbs
            # (phase + pitch d): a gauge, not a parameter the data determine.
            "body_ref": Param((3,), unit=True, orthogonal_to="body_axis", init="direction", gauge=1,
                              doc="u_bar: body vector the turn angle is measured from"),
            "body_offset": Param((3,), orthogonal_to="body_axis", init="body_vector",
                                 doc="t_bar: body vector from the origin to the axis")},
    friction=friction.Thread(_axis, _point, lambda alpha: alpha["pitch"]),
    geometry={"axis": Direction(_axis), "point": Point(_point, along="axis"), "pitch": Pitch()},
    sampler=_sample,
    init=lambda key, stats: _start(stats, random_direction(key)),
    # Across the positions' arc, then about the axis the orientations turn about (exact
    # for a screw whichever way the positions spread; see cylindrical._guesses).
    guess=lambda stats: (_start(stats, stats.axes[:, 0]), _start(stats, stats.turn_axis, stats.turn_center)),
)
def screw(r, q, alpha, turned=None):
    """Screw: a body point on the axis, advancing pitch x angle along it (``turned``: the
    rotation since the first sample, for the turn count)."""
    frame, rot = plane_frame(alpha["axis_rotvec"]), rotation_matrix(q)
    c = r + rot @ alpha["body_offset"]
    held, s = jax.lax.stop_gradient(alpha["body_ref"]), alpha["body_axis"]
    ref = rot @ (held - (held @ s) * s)  # the same vector, its dependence on s_bar kept
    theta = _atan2(ref @ frame[:, 1], ref @ frame[:, 0])
    if turned is not None:
        turns = jnp.round(jax.lax.stop_gradient((frame[:, 2] @ turned - theta) / (2.0 * jnp.pi)))
        theta = theta + 2.0 * jnp.pi * turns
    return jnp.concatenate([(c - frame[:, :2] @ alpha["axis_offset"]) @ frame[:, :2],
                            jnp.stack([c @ frame[:, 2] - alpha["pitch"] * theta - alpha["phase"]]),
                            (rot @ alpha["body_axis"]) @ frame[:, :2]])

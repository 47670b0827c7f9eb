r"""Cylindrical joint: the body slides along an axis and turns about it (a sleeve on a
rod, a drill press quill).  2 DOF.

With the axis frame ``e^w = [e1 e2 a]`` (``a`` the axis) through ``p = e^w [dx dy 0]``::

    Phi_1,2 = (r + A(q) t_bar - p)^T [e1 e2] = 0     (metres: the body point on the axis)
    Phi_3,4 = (A(q) s_bar)^T [e1 e2] = 0             (angles: s_bar stays along the axis)

``s_bar``: unit body vector along the axis; ``t_bar``: body vector from the origin to the
axis, kept perpendicular to ``s_bar``.  Friction (:class:`cinfer_jax.core.friction.SlideAndTurn`):
a force along the axis, through it, while sliding, and a couple about the axis while
turning; the reaction has no force along ``a`` and no moment about the axis.
Geometry: ``axis``, ``point`` (the axis' point closest to the world origin).
"""

import jax.numpy as jnp

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotation_matrix
from cinfer_jax.models import (
    LINE_OFFSET, LINE_ROTVEC, Direction, Param, Point, across_to_axis, body_vector, line_params, random_direction,
    register_model, true_line)
from cinfer_jax.models import sampling as S


def _axis(alpha):
    return plane_frame(alpha["axis_rotvec"])[:, 2]


def _point(alpha):
    return plane_frame(alpha["axis_rotvec"])[:, :2] @ alpha["axis_offset"]


def _start(stats, direction, point=None):
    """The start along ``direction``: through the positions' centroid with the origin on
    the axis, or through ``point`` with the origin across from it."""
    line = line_params(direction, stats.centroid if point is None else point)
    frame = plane_frame(line["line_rotvec"])
    axis = frame[:, 2]
    to_axis = 0.0 * axis if point is None else across_to_axis(stats, frame[:, :2] @ line["line_offset"], axis)
    return {"axis_rotvec": line["line_rotvec"], "axis_offset": line["line_offset"],
            "body_axis": body_vector(stats, axis), "body_offset": body_vector(stats, to_axis)}


def _guesses(stats):
    """Along the positions' main direction (a slide), then about the axis the
    orientations turn about, through the centre of the positions' arc across it (a
    turn).  Why both: the positions' spread follows the axis only where the slide
    dominates; an outside recording's piece turned 120 deg while sliding 13 cm, its axis
    the positions' *middle* principal direction, and none of 4 restarts found it."""
    return _start(stats, stats.axes[:, 2]), _start(stats, stats.turn_axis, stats.turn_center)


def _sample(rng, t, cfg):
    """Slide along and turn about a random axis, the origin 3-12 cm off it."""
    direction, center = S.random_unit(rng), S.random_centre(rng)
    line, frame = true_line(direction, center)
    axis, base = frame[:, 2], S.random_quat(rng)
    u, _ = S.orthonormal_pair(axis)
    offset = S.rotation(base).T @ (-rng.uniform(0.03, 0.12) * u)
    quat = S.rotate_about(axis, S.turn_angle(rng, t), base)
    position = S.body_origin(S.line_motion(rng, t, cfg, axis, center), quat, offset)
    params = {"axis_rotvec": line["line_rotvec"], "axis_offset": line["line_offset"],
              "body_axis": S.rotation(base).T @ axis, "body_offset": offset}
    return position, quat, params


@register_model(
    "cylindrical",
    params={"axis_rotvec": LINE_ROTVEC, "axis_offset": LINE_OFFSET,
            "body_axis": Param((3,), unit=True, init="direction", doc="s_bar: body vector along the axis"),
            "body_offset": Param((3,), orthogonal_to="body_axis", init="body_vector",
                                 doc="t_bar: body vector from the origin to the axis")},
    friction=friction.SlideAndTurn(_axis, _point, name="cylindrical"),
    geometry={"axis": Direction(_axis), "point": Point(_point, along="axis")},
    sampler=_sample,
    init=lambda key, stats: _start(stats, random_direction(key)),
    guess=_guesses,
)
def cylindrical(r, q, alpha):
    """Cylindrical: a body point on the axis, s_bar along it."""
    frame, rot = plane_frame(alpha["axis_rotvec"]), rotation_matrix(q)
    on_axis = (r + rot @ alpha["body_offset"] - frame[:, :2] @ alpha["axis_offset"]) @ frame[:, :2]
    return jnp.concatenate([on_axis, (rot @ alpha["body_axis"]) @ frame[:, :2]])

"""Helpers shared by the built-in models: plane and line parameterisations (their
parameters, typed geometry, and the same from true geometry for samplers), initial guesses.

Planes and lines follow the paper: a rotation ``e^{skew([wx, wy, 0])}`` of the world x-y
plane / z axis (:func:`~cinfer_jax.core.geometry.plane_frame`), plus an offset along the normal
(plane, ``d``) or within the rotated x-y plane (line, ``(dx, dy)``).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.geometry import plane_frame, rotation_matrix, rotvec_xy_from_direction
from cinfer_jax.models import sampling as S
from cinfer_jax.models.base import DataStats, Param, random_direction  # noqa: F401  (re-exported)
from cinfer_jax.models.geometry_types import Direction, PlaneOffset, Point

NORMAL_ROTVEC = Param((2,), init="rotvec_xy", doc="exponential coordinates (wx, wy) of the plane normal")
PLANE_OFFSET = Param((), init="scalar", length=True, doc="d: the plane is normal . x = d")
LINE_ROTVEC = Param((2,), init="rotvec_xy", doc="exponential coordinates (wx, wy) of the line direction")
LINE_OFFSET = Param((2,), init="scalar", length=True, doc="(dx, dy): the line passes through e^w [dx, dy, 0]")
CONTACT_BODY = Param((3,), init="body_vector", doc="s_bar: contact point in the body frame (m)")


def plane_params(normal: jnp.ndarray, point: jnp.ndarray) -> dict:
    """``{normal_rotvec, offset}`` of the plane through ``point`` with normal ``+-normal``."""
    w = rotvec_xy_from_direction(normal)
    return {"normal_rotvec": w, "offset": plane_frame(w)[:, 2] @ point}


def line_params(direction: jnp.ndarray, point: jnp.ndarray) -> dict:
    """``{line_rotvec, line_offset}`` of the line through ``point`` along ``+-direction``."""
    w = rotvec_xy_from_direction(direction)
    frame = plane_frame(w)
    return {"line_rotvec": w, "line_offset": frame[:, :2].T @ point}


def plane_normal(alpha: dict) -> jnp.ndarray:
    return plane_frame(alpha["normal_rotvec"])[:, 2]


def line_direction(alpha: dict) -> jnp.ndarray:
    return plane_frame(alpha["line_rotvec"])[:, 2]


def line_point(alpha: dict) -> jnp.ndarray:
    """The line's point closest to the world origin."""
    return plane_frame(alpha["line_rotvec"])[:, :2] @ alpha["line_offset"]


PLANE_GEOMETRY = {"normal": Direction(plane_normal), "offset": PlaneOffset("offset", normal="normal")}
LINE_GEOMETRY = {"point": Point(line_point, along="direction"), "direction": Direction(line_direction)}
CONTACT_GEOMETRY = {"contact_point_body": Point("contact_body", frame="body")}


def true_plane(normal, point) -> tuple[dict, np.ndarray]:
    """For samplers: ``({normal_rotvec, offset}, unit normal as parameterised)`` (NumPy)."""
    p = plane_params(jnp.asarray(normal), jnp.asarray(point))
    return ({"normal_rotvec": np.asarray(p["normal_rotvec"]), "offset": float(p["offset"])},
            np.asarray(plane_frame(p["normal_rotvec"]))[:, 2])


def true_line(direction, point) -> tuple[dict, np.ndarray]:
    """For samplers: ``({line_rotvec, line_offset}, line frame (3, 3))`` (NumPy); column 2
    of the frame is the direction as parameterised."""
    p = line_params(jnp.asarray(direction), jnp.asarray(point))
    return ({"line_rotvec": np.asarray(p["line_rotvec"]), "line_offset": np.asarray(p["line_offset"])},
            np.asarray(plane_frame(p["line_rotvec"])))


def guess_normal(stats: DataStats) -> jnp.ndarray:
    """Plane normal guess: the force direction when wrench data may be used, else the
    direction of least positional variance."""
    has_force = stats.force_axis @ stats.force_axis > 0.5
    return jnp.where(has_force, stats.force_axis, stats.axes[:, 0])


def body_vector(stats: DataStats, world_vector: jnp.ndarray) -> jnp.ndarray:
    """A world vector expressed in the body frame of the reference sample."""
    return rotation_matrix(stats.quat_ref).T @ world_vector


def across_to_axis(stats: DataStats, point: jnp.ndarray, axis: jnp.ndarray) -> jnp.ndarray:
    """(3,) world vector from the reference sample's origin across to the axis through
    ``point`` along the unit ``axis`` (perpendicular to it): a joint's start puts the
    body's offset to its axis there."""
    to_axis = point - stats.position_ref
    return to_axis - (to_axis @ axis) * axis


def slide_from(rng, t, cfg, start) -> tuple[dict, np.ndarray, np.ndarray]:
    """``(line params, frame, position (N, 3))``: a slide along a random line through
    ``start``, beginning there (a contiguous composite's drawer or slide)."""
    line, frame = true_line(S.random_unit(rng), start)
    s = S.smooth_signal(rng, t, 1, 1.2 * cfg.motion_scale)
    return line, frame, start + (s - s[:1]) * frame[:, 2]

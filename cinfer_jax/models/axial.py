r"""Axial rotation (revolute joint): the body turns about a fixed axis (a door hinge).
1 DOF.

Paper Appendix A, Eqs. (ax1)-(ax3) with (c5), (c6)::

    Phi_1 = r + A(q) s_bar - [dx dy dz]^T = 0          (3 equations)
    Phi_2 = (A(q) t_bar)^T e^w [0 0 1]^T = 0
    Phi_3 = (A(q) s_bar)^T e^w [0 0 1]^T = 0
    t_bar^T t_bar = 1,  s_bar^T t_bar = 0              (kept by retraction)

``s_bar`` is the body-frame vector from the body origin to the point ``s*`` on the axis
(perpendicular to the axis, *not* unit); ``t_bar`` is a unit body vector perpendicular to
both ``s_bar`` and the axis.  ``Phi_2, Phi_3`` keep both perpendicular to the axis, so the
body can only turn about it.  Note the paper's form needs the measurement origin off the
axis (``s_bar != 0``); on the axis ``Phi_3`` vanishes and a second rotation goes free.

Parameters ``alpha = (t_bar, s_bar, dx, dy, dz, wx, wy)`` (paper count 11).  Friction:
no friction force, friction moment about the axis from the friction work
(:func:`cinfer_jax.core.friction.axial_work`).
Geometry: ``center`` (the axis point ``s*`` maps to), ``axis``, ``body_offset`` (``s_bar``).
"""

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotation_matrix, rotvec_xy_from_direction, safe_normalize
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import across_to_axis, body_vector, random_direction
from cinfer_jax.models.base import Param, register_model
from cinfer_jax.models.geometry_types import Direction, Point


def _axis(alpha):
    return plane_frame(alpha["axis_rotvec"])[:, 2]


def _from(stats, axis, center):
    w = rotvec_xy_from_direction(axis)
    axis = plane_frame(w)[:, 2]
    offset_world = across_to_axis(stats, center, axis)
    perp_world = safe_normalize(jnp.cross(axis, offset_world))
    return {"body_offset": body_vector(stats, offset_world), "body_perp": body_vector(stats, perp_world),
            "center": center, "axis_rotvec": w}


def _guess(stats):
    return _from(stats, stats.axes[:, 0], stats.circle_center)


def _init(key, stats):
    k1, k2 = jax.random.split(key)
    center = stats.circle_center + 0.5 * stats.scale * jax.random.normal(k2, (3,))
    return _from(stats, random_direction(k1), center)


def _sample(rng, t, cfg):
    """A door: turns about the hinge axis, the measurement origin off the axis."""
    axis, center, w, angle, radius = S.hinge(rng, t, cfg)
    base = S.random_quat(rng)
    rot0 = S.rotation(base)
    u, _ = S.orthonormal_pair(axis)
    body_offset = rot0.T @ (-radius * u)  # from the body origin (at center + radius u) to the axis
    body_perp = rot0.T @ np.cross(axis, u)
    quat = S.rotate_about(axis, angle, base)
    position = S.body_origin(center, quat, body_offset)
    return position, quat, {"body_offset": body_offset, "body_perp": body_perp, "center": center, "axis_rotvec": w}


def _continue(previous, rng, t, cfg):
    """A lid turns about an axis through where the previous piece stopped."""
    _, p_end, q_end, _ = previous
    w = np.asarray(rotvec_xy_from_direction(jnp.asarray(S.random_unit(rng))))
    axis = np.asarray(plane_frame(jnp.asarray(w)))[:, 2]
    u, _ = S.orthonormal_pair(axis)
    radius = rng.uniform(0.08, 0.2)
    center = p_end - radius * u  # the body origin sits at center + radius u when the turn starts
    angle = S.turn_angle(rng, t)
    quat = S.rotate_about(axis, angle - angle[0], q_end)
    rot_end = S.rotation(q_end)
    body_offset, body_perp = rot_end.T @ (-radius * u), rot_end.T @ np.cross(axis, u)
    position = S.body_origin(center, quat, body_offset)
    return position, quat, {"body_offset": body_offset, "body_perp": body_perp, "center": center, "axis_rotvec": w}


@register_model(
    "axial",
    params={
        "body_offset": Param((3,), init="body_vector", doc="s_bar: body vector from the origin to the axis point"),
        "body_perp": Param((3,), unit=True, orthogonal_to="body_offset", init="direction",
                           doc="t_bar: unit body vector perpendicular to s_bar and to the axis"),
        "center": Param((3,), init="position", doc="(dx, dy, dz): the axis point s* is pinned to"),
        "axis_rotvec": Param((2,), init="rotvec_xy", doc="exponential coordinates of the axis direction"),
    },
    angular_rows=(3,),  # unit-vector components: scaled as angles in the objective
    paper_param_count=11,
    paper_row=7,
    friction=friction.axial_work,
    geometry={"center": Point(), "axis": Direction(_axis, through="center"),
              "body_offset": Point(frame="body")},
    init=_init,
    guess=_guess,
    sampler=_sample,
    continuation=_continue,
    default_candidate=True,
)
def axial(r, q, alpha):
    """Axial rotation: s* pinned to the centre, s_bar and t_bar perpendicular to the axis."""
    axis = _axis(alpha)
    rot = rotation_matrix(q)
    pinned = r + rot @ alpha["body_offset"] - alpha["center"]
    return jnp.concatenate([pinned, jnp.stack([(rot @ alpha["body_perp"]) @ axis, (rot @ alpha["body_offset"]) @ axis])])

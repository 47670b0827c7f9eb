r"""Prismatic: pure translation along a line (a drawer).  1 DOF.

Paper Appendix A, Eqs. (l1)-(l5)::

    Phi_1 = (e^w [dx dy 0]^T - r)^T e^w [1 0 0]^T = 0
    Phi_2 = (e^w [dx dy 0]^T - r)^T e^w [0 1 0]^T = 0
    Phi_3 = (A(q) s_bar)^T e^w [1 0 0]^T = 0
    Phi_4 = (A(q) s_bar)^T e^w [0 1 0]^T = 0
    Phi_5 = (A(q) t_bar)^T e^w [1 0 0]^T = 0
    Phi_p1 = s_bar^T s_bar - 1 = 0,  Phi_p2 = s_bar^T t_bar = 0,  t_bar^T t_bar = 1

``s_bar`` is the body vector kept along the line, ``t_bar`` (perpendicular to it) stops
the roll about the line.  The parameter constraints are kept by retraction (``s_bar``
normalised, ``t_bar`` Gram-Schmidted against ``s_bar`` and normalised).  Parameters
``alpha = (t_bar, s_bar, dx, dy, wx, wy)`` (paper count 10).  Friction: force along
``v^``, no friction moment (:func:`cinfer_jax.core.friction.sliding`).
Geometry: ``point`` (closest to the world origin), ``direction``.
"""

import jax.numpy as jnp
import numpy as np

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotation_matrix
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import (
    LINE_GEOMETRY, LINE_OFFSET, LINE_ROTVEC, body_vector, line_params, slide_from, true_line)
from cinfer_jax.models.base import Param, direction_starts, register_model


def _start(stats, direction):
    line = line_params(direction, stats.centroid)
    frame = plane_frame(line["line_rotvec"])
    return {"body_axis": body_vector(stats, frame[:, 2]), "body_perp": body_vector(stats, frame[:, 1]), **line}


def _sample(rng, t, cfg):
    """A drawer: pure translation along the line."""
    direction, point = S.random_unit(rng), S.random_centre(rng)
    line, frame = true_line(direction, point)
    base = S.random_quat(rng)
    rot0 = S.rotation(base)
    quat = np.broadcast_to(base, (len(t), 4)).copy()
    params = {"body_axis": rot0.T @ frame[:, 2], "body_perp": rot0.T @ frame[:, 1], **line}
    return S.line_motion(rng, t, cfg, frame[:, 2], point), quat, params


def _continue(previous, rng, t, cfg):
    """A drawer or slide starts where the hand is, the tool's orientation held."""
    _, p_end, q_end, _ = previous
    line, frame, position = slide_from(rng, t, cfg, p_end)
    rot_end = S.rotation(q_end)
    quat = np.broadcast_to(q_end, (len(t), 4)).copy()
    return position, quat, {"body_axis": rot_end.T @ frame[:, 2], "body_perp": rot_end.T @ frame[:, 1], **line}


@register_model(
    "prismatic",
    params={
        "body_axis": Param((3,), unit=True, init="direction", doc="s_bar: body vector kept along the line"),
        "body_perp": Param((3,), unit=True, orthogonal_to="body_axis", init="direction",
                           doc="t_bar: body vector perpendicular to s_bar that stops the roll"),
        "line_rotvec": LINE_ROTVEC,
        "line_offset": LINE_OFFSET,
    },
    angular_rows=(2, 3, 4),  # unit-vector components: scaled as angles in the objective
    paper_param_count=10,
    paper_row=5,
    friction=friction.sliding,
    geometry=LINE_GEOMETRY,
    sampler=_sample,
    continuation=_continue,
    default_candidate=True,
    **direction_starts(_start, lambda stats: stats.axes[:, 2]),
)
def prismatic(r, q, alpha):
    """Prismatic: origin on the line, body axes locked to the line's frame."""
    frame = plane_frame(alpha["line_rotvec"])
    rot = rotation_matrix(q)
    on_line = (frame[:, :2] @ alpha["line_offset"] - r) @ frame[:, :2]
    axis_locked = (rot @ alpha["body_axis"]) @ frame[:, :2]
    roll_locked = (rot @ alpha["body_perp"]) @ frame[:, 0:1]
    return jnp.concatenate([on_line, axis_locked, roll_locked])

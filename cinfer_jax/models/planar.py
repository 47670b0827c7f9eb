r"""Planar: the body origin slides on a plane and the body only turns about the normal
(an eraser on a whiteboard).  3 DOF.

Paper Appendix A::

    Phi_1 = (e^w [0 0 d]^T - r)^T e^w [0 0 1]^T = d - n . r
    Phi_2 = (A(q) t_bar)^T e^w [1 0 0]^T
    Phi_3 = (A(q) t_bar)^T e^w [0 1 0]^T
    Phi_p1 = t_bar^T t_bar - 1 = 0            (kept by normalisation)

``t_bar`` is the body-frame vector that stays along the plane normal.  Parameters
``alpha = (t_bar, d, wx, wy)`` (paper count 6).  Friction: force along ``v^``, moment
along ``omega^`` (:func:`cinfer_jax.core.friction.sliding_and_spinning`).
Geometry: ``normal``, ``offset``, ``body_normal`` (``t_bar``).
"""

import jax

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotation_matrix
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import (
    NORMAL_ROTVEC, PLANE_GEOMETRY, PLANE_OFFSET, body_vector, guess_normal, plane_params, true_plane)
from cinfer_jax.models.base import Param, direction_starts, register_model
from cinfer_jax.models.geometry_types import Direction


def _start(stats, normal):
    return {"body_normal": body_vector(stats, normal), **plane_params(normal, stats.centroid)}


def _sample(rng, t, cfg):
    """An eraser on a tilted board: slides, and turns only about the normal."""
    normal, point = S.tilted_normal(rng), S.random_centre(rng)
    plane, n = true_plane(normal, point)
    base = S.random_quat(rng)
    spin = S.smooth_signal(rng, t, 1, 2.5 * cfg.rotation_scale)[:, 0]
    quat = S.rotate_about(n, spin, base)
    return S.plane_motion(rng, t, cfg, n, point), quat, {"body_normal": S.rotation(base).T @ n, **plane}


@register_model(
    "planar",
    params={
        "body_normal": Param((3,), unit=True, init="direction", doc="t_bar: body vector kept along the normal"),
        "normal_rotvec": NORMAL_ROTVEC,
        "offset": PLANE_OFFSET,
    },
    angular_rows=(1, 2),  # unit-vector components: scaled as angles in the objective
    paper_param_count=6,
    paper_row=3,
    friction=friction.sliding_and_spinning,
    geometry={**PLANE_GEOMETRY, "body_normal": Direction("body_normal", frame="body")},
    sampler=_sample,
    default_candidate=True,
    **direction_starts(_start, guess_normal),
)
def planar(r, q, alpha):
    """Planar: origin on the plane, A(q) t_bar along its normal."""
    frame = plane_frame(alpha["normal_rotvec"])
    t_world = rotation_matrix(q) @ alpha["body_normal"]
    on_plane = (alpha["offset"] * frame[:, 2] - r) @ frame[:, 2:3]
    return jax.numpy.concatenate([on_plane, t_world @ frame[:, :2]])

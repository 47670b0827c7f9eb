r"""Planar-relaxed: the body origin slides on a plane, orientation free.  5 DOF.

Paper Appendix A, Eq. (planarrelaxed)::

    Phi_1 = (e^w [0 0 d]^T - r)^T e^w [0 0 1]^T = d - n . r = 0

Parameters ``alpha = (d, wx, wy)`` (paper count 3).  Friction: force along ``v^`` and
moment along ``omega^`` (:func:`cinfer_jax.core.friction.sliding_and_spinning`).  As ``Phi``
does not involve ``q``, ``Phi_pi = 0`` and no reaction moment is admissible.
Geometry: ``normal``, ``offset``.
"""


from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import (
    NORMAL_ROTVEC, PLANE_GEOMETRY, PLANE_OFFSET, guess_normal, plane_params, true_plane)
from cinfer_jax.models.base import direction_starts, register_model


def _sample(rng, t, cfg):
    """A cup slid on a tilted table, turned and tilted freely."""
    normal, point = S.tilted_normal(rng), S.random_centre(rng)
    plane, n = true_plane(normal, point)
    quat = S.free_orientation(rng, t, S.random_quat(rng), cfg.rotation_scale)
    return S.plane_motion(rng, t, cfg, n, point), quat, plane


@register_model(
    "planar_relaxed",
    params={"normal_rotvec": NORMAL_ROTVEC, "offset": PLANE_OFFSET},
    paper_param_count=3,
    paper_row=4,
    friction=friction.sliding_and_spinning,
    geometry=PLANE_GEOMETRY,
    sampler=_sample,
    default_candidate=True,
    **direction_starts(lambda stats, normal: plane_params(normal, stats.centroid), guess_normal),
)
def planar_relaxed(r, q, alpha):
    """Planar-relaxed: d - n . r."""
    frame = plane_frame(alpha["normal_rotvec"])
    return (alpha["offset"] * frame[:, 2] - r) @ frame[:, 2:3]

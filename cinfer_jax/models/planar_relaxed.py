r"""Planar-relaxed: the body origin slides on a plane, orientation free.  5 DOF.

Paper Appendix A, Eq. (planarrelaxed)::

    Phi_1 = (e^w [0 0 d]^T - r)^T e^w [0 0 1]^T = d - n . r = 0

Parameters ``alpha = (d, wx, wy)`` (paper count 3).  Friction: force along ``v^`` and
moment along ``omega^`` (:func:`cinfer_jax.friction.sliding_and_spinning`).  As ``Phi``
does not involve ``q``, ``Phi_pi = 0`` and no reaction moment is admissible.
Geometry: ``normal``, ``offset``.
"""

import jax

from cinfer_jax import friction
from cinfer_jax.geometry import plane_frame
from cinfer_jax.models._common import (
    NORMAL_ROTVEC, PLANE_OFFSET, guess_normal, plane_geometry, plane_params, random_direction)
from cinfer_jax.models.base import register_model


def _guess(stats):
    return plane_params(guess_normal(stats), stats.centroid)


def _init(key, stats):
    return plane_params(random_direction(key), stats.centroid)


@register_model(
    "planar_relaxed",
    params={"normal_rotvec": NORMAL_ROTVEC, "offset": PLANE_OFFSET},
    dof=5,
    paper_param_count=3,
    friction=friction.sliding_and_spinning,
    geometry=plane_geometry,
    init=_init,
    guess=_guess,
)
def planar_relaxed(r, q, alpha):
    """Planar-relaxed: d - n . r."""
    frame = plane_frame(alpha["normal_rotvec"])
    return (alpha["offset"] * frame[:, 2] - r) @ frame[:, 2:3]

r"""Prismatic-relaxed: the body origin slides along a line, orientation free.  4 DOF.

Paper Appendix A, Eqs. (l1), (l2) alone::

    Phi_1 = (e^w [dx dy 0]^T - r)^T e^w [1 0 0]^T = 0
    Phi_2 = (e^w [dx dy 0]^T - r)^T e^w [0 1 0]^T = 0

Parameters ``alpha = (dx, dy, wx, wy)`` (paper count 4).  Friction: force along ``v^``,
moment along ``omega^`` (paper: Eqs. frictionforceprismatic and frictionmomenteplanar).
Geometry: ``point`` (closest to the world origin), ``direction``.
"""

from cinfer_jax import friction
from cinfer_jax.geometry import plane_frame
from cinfer_jax.models._common import LINE_OFFSET, LINE_ROTVEC, line_geometry, line_params, random_direction
from cinfer_jax.models.base import register_model


def _guess(stats):
    return line_params(stats.axes[:, 2], stats.centroid)


def _init(key, stats):
    return line_params(random_direction(key), stats.centroid)


@register_model(
    "prismatic_relaxed",
    params={"line_rotvec": LINE_ROTVEC, "line_offset": LINE_OFFSET},
    dof=4,
    paper_param_count=4,
    friction=friction.sliding_and_spinning,
    geometry=line_geometry,
    init=_init,
    guess=_guess,
)
def prismatic_relaxed(r, q, alpha):
    """Prismatic-relaxed: offsets of r from the line."""
    frame = plane_frame(alpha["line_rotvec"])
    return (frame[:, :2] @ alpha["line_offset"] - r) @ frame[:, :2]

r"""Prismatic-relaxed: the body origin slides along a line, orientation free.  4 DOF.

Paper Appendix A, Eqs. (l1), (l2) alone::

    Phi_1 = (e^w [dx dy 0]^T - r)^T e^w [1 0 0]^T = 0
    Phi_2 = (e^w [dx dy 0]^T - r)^T e^w [0 1 0]^T = 0

Parameters ``alpha = (dx, dy, wx, wy)`` (paper count 4).  Friction: force along ``v^``,
moment along ``omega^`` (paper: Eqs. frictionforceprismatic and frictionmomenteplanar).
Geometry: ``point`` (closest to the world origin), ``direction``.
"""

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import LINE_GEOMETRY, LINE_OFFSET, LINE_ROTVEC, line_params, slide_from, true_line
from cinfer_jax.models.base import direction_starts, register_model


def _sample(rng, t, cfg):
    """A drawer handle held loosely: the origin slides along the line, orientation free."""
    direction, point = S.random_unit(rng), S.random_centre(rng)
    line, frame = true_line(direction, point)
    quat = S.free_orientation(rng, t, S.random_quat(rng), cfg.rotation_scale)
    return S.line_motion(rng, t, cfg, frame[:, 2], point), quat, line


def _continue(previous, rng, t, cfg):
    """A slide starts where the hand is; the tool turns freely."""
    _, p_end, q_end, _ = previous
    line, _, position = slide_from(rng, t, cfg, p_end)
    return position, S.rebase(S.free_orientation(rng, t, q_end, cfg.rotation_scale), q_end), line


@register_model(
    "prismatic_relaxed",
    params={"line_rotvec": LINE_ROTVEC, "line_offset": LINE_OFFSET},
    paper_param_count=4,
    paper_row=6,
    friction=friction.sliding_and_spinning,
    geometry=LINE_GEOMETRY,
    sampler=_sample,
    continuation=_continue,
    default_candidate=True,
    **direction_starts(lambda stats, direction: line_params(direction, stats.centroid), lambda stats: stats.axes[:, 2]),
)
def prismatic_relaxed(r, q, alpha):
    """Prismatic-relaxed: offsets of r from the line."""
    frame = plane_frame(alpha["line_rotvec"])
    return (frame[:, :2] @ alpha["line_offset"] - r) @ frame[:, :2]

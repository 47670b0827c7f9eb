r"""Point-on-line: a point on the body slides along a line (a pen along a straight edge).
4 DOF.

Paper Appendix A, Eqs. (lp1), (lp2)::

    Phi_1 = (e^w [dx dy 0]^T - r - A(q) s_bar)^T e^w [1 0 0]^T = 0
    Phi_2 = (e^w [dx dy 0]^T - r - A(q) s_bar)^T e^w [0 1 0]^T = 0

The line runs along ``e^w [0 0 1]`` through ``e^w [dx dy 0]``; the two equations are the
contact point's offsets from it along the two perpendicular directions (metres).
Parameters ``alpha = (s_bar, dx, dy, wx, wy)`` (paper count 7).  Friction: point contact.
Geometry: ``point`` (the line's point closest to the world origin), ``direction``,
``contact_point_body``.
"""

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotation_matrix
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import (
    CONTACT_BODY, CONTACT_GEOMETRY, LINE_GEOMETRY, LINE_OFFSET, LINE_ROTVEC, line_params, random_direction, true_line)
from cinfer_jax.models.base import register_model


def _guess(stats):
    """The contact point the wrench's line of action passes through, and the line its
    world trajectory spans (without wrench data: the origin and its trajectory's)."""
    return {"contact_body": stats.contact_body, **line_params(stats.contact_axes[:, 2], stats.contact_centroid)}


def _init(key, stats):
    k1, k2 = jax.random.split(key)
    contact = 0.5 * stats.scale * jax.random.normal(k1, (3,))
    contact_world = stats.centroid + rotation_matrix(stats.quat_ref) @ contact
    return {"contact_body": contact, **line_params(random_direction(k2), contact_world)}


def _sample(rng, t, cfg):
    """A pen along a ruler: the contact point slides along the line, the pen tilts freely."""
    direction, point = S.random_unit(rng), S.random_centre(rng)
    line, frame = true_line(direction, point)
    contact_body = S.random_unit(rng) * rng.uniform(0.08, 0.18)
    quat = S.free_orientation(rng, t, S.random_quat(rng), cfg.rotation_scale)
    position = S.body_origin(S.line_motion(rng, t, cfg, frame[:, 2], point), quat, contact_body)
    return position, quat, {"contact_body": contact_body, **line}


def _continue(previous, rng, t, cfg):
    """A pen leaves the paper along a ruler edge lying *in* the paper's plane (same tip)."""
    prev_model, p_end, q_end, prev = previous
    if "contact_body" not in prev or "normal_rotvec" not in prev:
        raise ValueError(f"point_on_line continues a point_on_plane piece, not {prev_model!r}")
    contact_body = np.asarray(prev["contact_body"])
    normal = np.asarray(plane_frame(jnp.asarray(prev["normal_rotvec"])))[:, 2]
    contact = p_end + S.rotation(q_end) @ contact_body
    e1, e2 = S.orthonormal_pair(normal)
    angle = rng.uniform(0, 2 * np.pi)
    line, frame = true_line(np.cos(angle) * e1 + np.sin(angle) * e2, contact)
    s = S.smooth_signal(rng, t, 1, 1.2 * cfg.motion_scale)
    quat = S.rebase(S.free_orientation(rng, t, q_end, cfg.rotation_scale), q_end)
    position = S.body_origin(contact + (s - s[:1]) * frame[:, 2], quat, contact_body)
    return position, quat, {"contact_body": contact_body, **line}


@register_model(
    "point_on_line",
    params={"contact_body": CONTACT_BODY, "line_rotvec": LINE_ROTVEC, "line_offset": LINE_OFFSET},
    paper_param_count=7,
    paper_row=2,
    friction=friction.point_contact("contact_body"),
    geometry={**LINE_GEOMETRY, **CONTACT_GEOMETRY},
    init=_init,
    guess=_guess,
    sampler=_sample,
    continuation=_continue,
    default_candidate=True,
    independent_reference=True,
)
def point_on_line(r, q, alpha):
    """Point-on-line: offsets of r + A(q) s_bar from the line, perpendicular to it."""
    frame = plane_frame(alpha["line_rotvec"])
    gap = frame[:, :2] @ alpha["line_offset"] - r - rotation_matrix(q) @ alpha["contact_body"]
    return gap @ frame[:, :2]

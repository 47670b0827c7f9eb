r"""Point-on-plane: a point on the body slides on a plane (a pen on paper).  5 DOF.

Paper Section III-A-1, Eq. (pplanephi)::

    Phi_1 = (e^w [0 0 d]^T - r - A(q) s_bar)^T e^w [0 0 1]^T = 0

with ``w = (wx, wy, 0)``.  ``e^w [0 0 1]`` is the unit normal ``n`` and
``e^w [0 0 d] = d n``, so ``Phi_1 = d - n . (r + A s_bar)``: the signed distance of the
contact point ``s* = r + A(q) s_bar`` from the plane ``n . x = d`` (metres).

Parameters ``alpha = (s_bar, d, wx, wy)`` (paper count 6).  Friction: point contact at
``s*`` (:func:`cinfer_jax.core.friction.point_contact`).
Geometry: ``normal``, ``offset`` (``normal . x = offset`` on the plane),
``contact_point_body`` (``s_bar``).
"""

import jax

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotation_matrix
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import (
    CONTACT_BODY, CONTACT_GEOMETRY, NORMAL_ROTVEC, PLANE_GEOMETRY, PLANE_OFFSET, guess_normal, plane_params,
    random_direction, true_plane)
from cinfer_jax.models.base import register_model


def _guess(stats):
    """The contact point the wrench's line of action passes through, the plane through
    its world trajectory's centroid (without wrench data: the origin's)."""
    return {"contact_body": stats.contact_body, **plane_params(guess_normal(stats), stats.contact_centroid)}


def _init(key, stats):
    k1, k2 = jax.random.split(key)
    contact = 0.5 * stats.scale * jax.random.normal(k1, (3,))
    contact_world = stats.centroid + rotation_matrix(stats.quat_ref) @ contact
    return {"contact_body": contact, **plane_params(random_direction(k2), contact_world)}


def _sample(rng, t, cfg):
    """A pen on a tilted plane: the contact point slides, the pen tilts freely."""
    normal, point = S.tilted_normal(rng), S.random_centre(rng)
    plane, n = true_plane(normal, point)
    contact_body = S.random_unit(rng) * rng.uniform(0.08, 0.18)
    quat = S.free_orientation(rng, t, S.random_quat(rng), cfg.rotation_scale)
    position = S.body_origin(S.plane_motion(rng, t, cfg, n, point), quat, contact_body)
    return position, quat, {"contact_body": contact_body, **plane}


@register_model(
    "point_on_plane",
    params={"contact_body": CONTACT_BODY, "normal_rotvec": NORMAL_ROTVEC, "offset": PLANE_OFFSET},
    paper_param_count=6,
    paper_row=1,
    friction=friction.point_contact("contact_body"),
    geometry={**PLANE_GEOMETRY, **CONTACT_GEOMETRY},
    init=_init,
    guess=_guess,
    sampler=_sample,
    default_candidate=True,
    independent_reference=True,
)
def point_on_plane(r, q, alpha):
    """Point-on-plane: d - n . (r + A(q) s_bar)."""
    frame = plane_frame(alpha["normal_rotvec"])
    contact = r + rotation_matrix(q) @ alpha["contact_body"]
    return (alpha["offset"] * frame[:, 2] - contact) @ frame[:, 2:3]

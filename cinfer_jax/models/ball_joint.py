r"""Ball joint (spherical joint): a body point stays fixed in the world and the body turns
freely about it (a joystick, a trailer hitch).  3 DOF.

    Phi = r + A(q) s_bar - c = 0          (3 equations, metres)

``s_bar``: the pivot in the body frame; ``c``: the pivot in the world.  The reaction is a
force through the pivot: ``F_r = -lam``, ``N_r = A(q) s_bar x F_r``.  Friction: the socket
resists turning with a couple about ``omega``, removed by its work
(:data:`cinfer_jax.core.friction.rotation_work`).  Geometry: ``center``, ``contact_point_body``.
"""

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import rotation_matrix
from cinfer_jax.models import (
    CONTACT_BODY, CONTACT_GEOMETRY, Param, Point, body_vector, random_direction, register_model)
from cinfer_jax.models import sampling as S


def _start(stats, center):
    return {"contact_body": body_vector(stats, center - stats.position_ref), "center": center}


def _sample(rng, t, cfg):
    """A stick turned about a fixed pivot 8-20 cm from the measurement origin."""
    center, contact = S.random_centre(rng), S.random_unit(rng) * rng.uniform(0.08, 0.2)
    quat = S.free_orientation(rng, t, S.random_quat(rng), 1.5 * cfg.rotation_scale)
    return S.body_origin(center, quat, contact), quat, {"contact_body": contact, "center": center}


@register_model(
    "ball_joint",
    params={"contact_body": CONTACT_BODY, "center": Param((3,), init="position", doc="c: the pivot (m)")},
    friction=friction.rotation_work,
    geometry={"center": Point(), **CONTACT_GEOMETRY},
    sampler=_sample,
    guess=lambda stats: _start(stats, stats.centroid),
    init=lambda key, stats: _start(stats, stats.centroid + 3 * stats.scale * random_direction(key)),
)
def ball_joint(r, q, alpha):
    """Ball joint: the body point s_bar stays at c."""
    return r + rotation_matrix(q) @ alpha["contact_body"] - alpha["center"]

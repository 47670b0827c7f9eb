r"""Axial-relaxed: the body origin moves on a circle, orientation free (a lever pushed
through a loose grip).  4 DOF.

Paper Appendix A, Eqs. (axrelaxed1), (axrelaxed2)::

    Phi_1 = (r - [dx dy dz]^T)^T e^w [0 0 1]^T = 0
    Phi_2 = |r - [dx dy dz]^T| - l = 0

**Typo resolved.**  The paper prints ``Phi_2 = ||r - d|| - l^2``, which mixes a length
with an area and is not zero on the sphere of radius ``l`` the text describes (unless
``l = 1``).  We use ``|r - d| - l``: zero exactly on that sphere, a signed distance in
metres like ``Phi_1`` (so the two residuals are commensurate in ``K_error``), and its
gradient is the unit radial direction, so the admissible reaction force is radial, as
physics demands.  The norm is NaN-safe at ``r = d`` (``tests/test_models.py``).

Parameters ``alpha = (dx, dy, dz, wx, wy, l)``: 6 scalars (the paper's table lists 8).
Friction: force along ``v^``, moment along ``omega^``.
Geometry: ``center``, ``axis``, ``radius``.
"""

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core import friction
from cinfer_jax.core.geometry import plane_frame, rotvec_xy_from_direction, safe_norm
from cinfer_jax.models import sampling as S
from cinfer_jax.models._common import random_direction
from cinfer_jax.models.base import Param, register_model
from cinfer_jax.models.geometry_types import Direction, Point, Radius


def _axis(alpha):
    return plane_frame(alpha["axis_rotvec"])[:, 2]


def _guess(stats):
    return {"center": stats.circle_center, "axis_rotvec": rotvec_xy_from_direction(stats.axes[:, 0]),
            "radius": stats.circle_radius}


def _init(key, stats):
    k1, k2 = jax.random.split(key)
    center = stats.circle_center + 0.5 * stats.scale * jax.random.normal(k2, (3,))
    return {"center": center, "axis_rotvec": rotvec_xy_from_direction(random_direction(k1)),
            "radius": safe_norm(stats.centroid - center) + 0.1 * stats.scale}


def _sample(rng, t, cfg):
    """A lever pushed through a loose grip: the origin on a circle, orientation free."""
    axis, center, w, angle, radius = S.hinge(rng, t, cfg)
    u, v = S.orthonormal_pair(axis)
    position = center + radius * (np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * v)
    quat = S.free_orientation(rng, t, S.random_quat(rng), cfg.rotation_scale)
    return position, quat, {"center": center, "axis_rotvec": w, "radius": radius}


@register_model(
    "axial_relaxed",
    params={
        "center": Param((3,), init="position", doc="(dx, dy, dz): centre of the circle"),
        "axis_rotvec": Param((2,), init="rotvec_xy", doc="exponential coordinates of the axis direction"),
        "radius": Param((), init="length", doc="l: radius of the circle (m)"),
    },
    paper_param_count=8,
    paper_row=8,
    friction=friction.sliding_and_spinning,
    geometry={"center": Point(), "axis": Direction(_axis), "radius": Radius()},
    init=_init,
    guess=_guess,
    sampler=_sample,
    default_candidate=True,
)
def axial_relaxed(r, q, alpha):
    """Axial-relaxed: origin in the plane through the centre and at distance l from it."""
    axis = _axis(alpha)
    rel = r - alpha["center"]
    return jnp.stack([rel @ axis, safe_norm(rel) - alpha["radius"]])

"""Friction rules: resolve the reaction wrench ``(F_r, N_r)`` from the measured one.

Paper Section III-C and Appendix A.  The measured wrench is the sum of reaction and
friction, ``F = F_mu + F_r`` and ``N = N_mu + N_r``; each model says which part of the
measurement may be friction, and the rest must satisfy virtual work.

Every rule has the signature::

    rule(r, q, v, omega, force, moment, alpha) -> (force_reaction, moment_reaction)

for **one sample**, all vectors world frame: body position ``r`` (3,), scalar-first
world-from-body quaternion ``q`` (4,), linear velocity ``v`` of the body origin and
angular velocity ``omega`` (3,), measured force and moment about the body origin (3,),
and the model's (constrained) parameters ``alpha``.

Directions of motion use :func:`~cinfer_jax.geometry.soft_unit`: ``v / sqrt(|v|^2 + v0^2)``
with a speed floor ``v0``.  Well above the floor this is the paper's unit vector; at rest
it fades to zero, so a still body has nothing removed and nothing is NaN.  The floors
are about twice the velocity noise of 120 Hz motion capture after our smoothing
(see :mod:`cinfer_jax.velocity`).
"""

from __future__ import annotations

import jax.numpy as jnp

from cinfer_jax.geometry import rotation_matrix, soft_unit

LINEAR_SPEED_FLOOR = 2e-3  # m/s
ANGULAR_SPEED_FLOOR = 3e-2  # rad/s


def _along(x: jnp.ndarray, direction: jnp.ndarray) -> jnp.ndarray:
    """Component of ``x`` along a (soft-)unit ``direction``: ``(x . d) d``."""
    return (x @ direction) * direction


def point_contact(contact_param: str = "contact_body"):
    """Friction at a point contact ``s* = r + A(q) s_bar`` (point-on-plane, point-on-line).

    ``v_s = v + omega x s``, ``F_mu = (F . v_s^) v_s^`` and ``N_mu = s x F_mu``: the
    contact transmits no moment of its own, so friction acts only through the point.
    ``contact_param`` names the body-frame contact vector in ``alpha``.
    """

    def rule(r, q, v, omega, force, moment, alpha):
        s = rotation_matrix(q) @ alpha[contact_param]
        v_s = soft_unit(v + jnp.cross(omega, s), LINEAR_SPEED_FLOOR)
        f_mu = _along(force, v_s)
        return force - f_mu, moment - jnp.cross(s, f_mu)

    rule.__name__ = f"point_contact[{contact_param}]"
    return rule


def sliding_and_spinning(r, q, v, omega, force, moment, alpha):
    """Planar, planar-relaxed, prismatic-relaxed, axial-relaxed: ``F_mu = (F . v^) v^`` and
    ``N_mu = (N . w^) w^``."""
    v_hat = soft_unit(v, LINEAR_SPEED_FLOOR)
    w_hat = soft_unit(omega, ANGULAR_SPEED_FLOOR)
    return force - _along(force, v_hat), moment - _along(moment, w_hat)


def sliding(r, q, v, omega, force, moment, alpha):
    """Prismatic: ``F_mu = (F . v^) v^`` and, as the body cannot rotate, ``N_mu = 0``."""
    return force - _along(force, soft_unit(v, LINEAR_SPEED_FLOOR)), moment


def spinning(r, q, v, omega, force, moment, alpha):
    """A joint that only resists rotation by friction (e.g. a ball joint):
    ``F_mu = 0``, ``N_mu = (N . w^) w^``."""
    return force, moment - _along(moment, soft_unit(omega, ANGULAR_SPEED_FLOOR))


def axial_work(r, q, v, omega, force, moment, alpha):
    """Axial rotation: all force is reaction (``F_mu = 0``); the friction work
    ``W_mu = v . F + omega . N`` is done by a moment about the axis,
    ``N_mu = (W_mu / |omega|) omega^ = W_mu omega / |omega|^2``.

    With the speed floor, ``N_mu = W_mu omega / (|omega|^2 + w0^2)``.
    """
    work = v @ force + omega @ moment
    n_mu = work * omega / (omega @ omega + ANGULAR_SPEED_FLOOR**2)
    return force, moment - n_mu


def frictionless(r, q, v, omega, force, moment, alpha):
    """No friction: the measured wrench is the reaction wrench."""
    return force, moment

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

Each rule is a :class:`Friction` object that does both directions: called (or
``remove``), it resolves the reaction from a measurement, in JAX, for fitting; its
``synthesize`` makes the friction wrench the synthetic generator adds (NumPy, a whole
trajectory), so generated data follow the same law the fit removes.

Directions of motion use :func:`~cinfer_jax.core.geometry.soft_unit`: ``v / sqrt(|v|^2 + v0^2)``
with a speed floor ``v0``.  Well above the floor this is the paper's unit vector; at rest
it fades to zero, so a still body has nothing removed and nothing is NaN.  The floors
are about twice the velocity noise of 120 Hz motion capture after our smoothing
(see :mod:`cinfer_jax.data.velocity`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.geometry import rotation_matrix, soft_unit

LINEAR_SPEED_FLOOR = 2e-3  # m/s
ANGULAR_SPEED_FLOOR = 3e-2  # rad/s


def rest_gate(x: jnp.ndarray, threshold) -> jnp.ndarray:
    """``x`` scaled by ``g = |x|^8 / (|x|^8 + c^8)``, ``c = threshold``: a velocity that
    is within the recording's velocity noise of zero is treated as zero (``g < 0.004`` at
    ``|x| < c / 2``, ``g > 0.996`` above ``2 c``), so a paused body has nothing removed
    along a direction that is only noise.  Smooth, finite with finite gradients at zero.

    Applied by the objective and the metrics to ``v`` and ``omega`` before *every*
    friction rule (built-in or user), with ``c = max(floor, 6 x`` the estimated velocity
    noise per axis) (:mod:`cinfer_jax.data.noise`); the gated twist is then projected onto the
    model's admissible motions (:func:`cinfer_jax.fitting.objectives.admissible_twist`), so a
    rule sees a sliding velocity tangent to the constraint."""
    s2 = jnp.sum(x * x, axis=-1, keepdims=True) / (threshold * threshold)
    s8 = (s2 * s2) * (s2 * s2)
    return x * (s8 / (s8 + 1.0))


class Motion(NamedTuple):
    """A noise-free constrained trajectory, for :meth:`Friction.synthesize` (all (N, 3)
    world frame unless said).  ``rotation``: (N, 3, 3) ``A(q)``; ``force_r``: the reaction
    force; ``mu``: sliding friction coefficient; ``spin``: friction moment per newton of
    reaction (m); ``params``: the true parameters (NumPy)."""

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    force_r: np.ndarray
    params: dict
    mu: float
    spin: float

    def sliding_magnitude(self) -> np.ndarray:
        return self.mu * np.linalg.norm(self.force_r, axis=1, keepdims=True)

    def spin_magnitude(self) -> np.ndarray:
        return self.spin * np.linalg.norm(self.force_r, axis=1, keepdims=True)


def unit_rows(x: np.ndarray, floor: float = 1e-9) -> np.ndarray:
    """Row-wise unit vectors, zero (not NaN) for zero rows."""
    return x / np.sqrt(np.sum(x * x, axis=-1, keepdims=True) + floor**2)


def _along(x: jnp.ndarray, direction: jnp.ndarray) -> jnp.ndarray:
    """Component of ``x`` along a (soft-)unit ``direction``: ``(x . d) d``."""
    return (x @ direction) * direction


class Friction:
    """A friction law.  Subclasses define ``remove`` (one sample, JAX) and ``synthesize``
    (a trajectory, NumPy).  Instances are callable as ``remove``, the rule signature the
    objective uses."""

    def remove(self, r, q, v, omega, force, moment, alpha):
        raise NotImplementedError

    def synthesize(self, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
        """``(F_mu, N_mu)`` (N, 3) each: the friction wrench about the body origin."""
        raise NotImplementedError(f"{self!r} cannot synthesise friction; give the model a Friction with synthesize")

    def __call__(self, r, q, v, omega, force, moment, alpha):
        return self.remove(r, q, v, omega, force, moment, alpha)

    def __repr__(self):
        return getattr(self, "__name__", type(self).__name__)


class Rule(Friction):
    """A plain rule function as a :class:`Friction`, with an optional ``synthesize``."""

    def __init__(self, remove: Callable, synthesize: Callable | None = None, name: str | None = None):
        self._remove, self._synthesize = remove, synthesize
        self.__name__ = name or getattr(remove, "__name__", "rule")

    def remove(self, r, q, v, omega, force, moment, alpha):
        return self._remove(r, q, v, omega, force, moment, alpha)

    def synthesize(self, motion):
        if self._synthesize is None:
            return super().synthesize(motion)
        return self._synthesize(motion)


def as_friction(rule) -> Friction:
    """A :class:`Friction` from a Friction or a plain rule function (which then cannot
    synthesise friction: the generator makes frictionless data for it)."""
    if isinstance(rule, Friction):
        return rule
    if not callable(rule):
        raise TypeError(f"friction must be a Friction or a rule function, got {rule!r}")
    return Rule(rule, synthesize=lambda m: (np.zeros_like(m.force_r), np.zeros_like(m.force_r)))


class PointContact(Friction):
    """Friction at a point contact ``s* = r + A(q) s_bar`` (point-on-plane, point-on-line).

    ``v_s = v + omega x s``, ``F_mu = (F . v_s^) v_s^`` and ``N_mu = s x F_mu``: the
    contact transmits no moment of its own, so friction acts only through the point.
    ``contact_param`` names the body-frame contact vector in ``alpha``.  Synthesised:
    ``F_mu = -mu |F_r| v_s^``.
    """

    def __init__(self, contact_param: str = "contact_body"):
        self.contact_param = contact_param
        self.__name__ = f"point_contact[{contact_param}]"

    def remove(self, r, q, v, omega, force, moment, alpha):
        s = rotation_matrix(q) @ alpha[self.contact_param]
        v_s = soft_unit(v + jnp.cross(omega, s), LINEAR_SPEED_FLOOR)
        f_mu = _along(force, v_s)
        return force - f_mu, moment - jnp.cross(s, f_mu)

    def synthesize(self, m):
        s = np.einsum("nij,j->ni", m.rotation, m.params[self.contact_param])
        f_mu = -m.sliding_magnitude() * unit_rows(m.velocity + np.cross(m.omega, s))
        return f_mu, np.cross(s, f_mu)


def point_contact(contact_param: str = "contact_body") -> PointContact:
    return PointContact(contact_param)


class SlidingAndSpinning(Friction):
    """Planar, planar-relaxed, prismatic-relaxed, axial-relaxed: ``F_mu = (F . v^) v^`` and
    ``N_mu = (N . w^) w^``.  Synthesised: ``-mu |F_r| v^`` and ``-spin |F_r| w^``."""

    __name__ = "sliding_and_spinning"

    def remove(self, r, q, v, omega, force, moment, alpha):
        v_hat = soft_unit(v, LINEAR_SPEED_FLOOR)
        w_hat = soft_unit(omega, ANGULAR_SPEED_FLOOR)
        return force - _along(force, v_hat), moment - _along(moment, w_hat)

    def synthesize(self, m):
        return -m.sliding_magnitude() * unit_rows(m.velocity), -m.spin_magnitude() * unit_rows(m.omega)


class Sliding(Friction):
    """Prismatic: ``F_mu = (F . v^) v^`` and, as the body cannot rotate, ``N_mu = 0``."""

    __name__ = "sliding"

    def remove(self, r, q, v, omega, force, moment, alpha):
        return force - _along(force, soft_unit(v, LINEAR_SPEED_FLOOR)), moment

    def synthesize(self, m):
        return -m.sliding_magnitude() * unit_rows(m.velocity), np.zeros_like(m.force_r)


class Spinning(Friction):
    """A joint that only resists rotation by friction: ``F_mu = 0``, ``N_mu = (N . w^) w^``
    (right where the reaction moment has no component along ``omega``)."""

    __name__ = "spinning"

    def remove(self, r, q, v, omega, force, moment, alpha):
        return force, moment - _along(moment, soft_unit(omega, ANGULAR_SPEED_FLOOR))

    def synthesize(self, m):
        return np.zeros_like(m.force_r), -m.spin_magnitude() * unit_rows(m.omega)


class RotationWork(Friction):
    """Friction is a couple about ``omega`` (a hinge, a ball joint, a screw thread's
    work): all force is reaction (``F_mu = 0``); the friction work
    ``W_mu = v . F + omega . N`` (the reaction does none) is done by a moment about
    ``omega``, ``N_mu = (W_mu / |omega|) omega^ = W_mu omega / |omega|^2``.

    With the speed floor, ``N_mu = W_mu omega / (|omega|^2 + w0^2)``.  For a 1-DOF joint
    the rest is then exactly in the reaction span whatever the friction's true form.
    Synthesised: ``N_mu = -spin |F_r| w^``.
    """

    __name__ = "axial_work"

    def remove(self, r, q, v, omega, force, moment, alpha):
        work = v @ force + omega @ moment
        n_mu = work * omega / (omega @ omega + ANGULAR_SPEED_FLOOR**2)
        return force, moment - n_mu

    def synthesize(self, m):
        return np.zeros_like(m.force_r), -m.spin_magnitude() * unit_rows(m.omega)


class Frictionless(Friction):
    """No friction: the measured wrench is the reaction wrench."""

    __name__ = "frictionless"

    def remove(self, r, q, v, omega, force, moment, alpha):
        return force, moment

    def synthesize(self, m):
        return np.zeros_like(m.force_r), np.zeros_like(m.force_r)


def _axis_numpy(fn, params):
    return np.asarray(fn({k: jnp.asarray(v) for k, v in params.items()}), dtype=float)


class SlideAndTurn(Friction):
    """A sleeve on a rod (cylindrical joint): a friction force along the axis ``a``
    acting through it, and a friction couple about it.

    The reaction does no work on the joint's two motions, sliding (``v = a``) and turning
    about the axis through ``p`` (``omega = a``, ``v = a x (r - p)``): ``F_r . a = 0``
    and ``N_p . a = 0`` for the moment about ``p``, ``N_p = N + (r - p) x F``.  So
    friction is what the measurement has along those, gated by the motion as in the paper
    (``soft_unit`` of the slide speed ``s = a . (v + omega x (p - r))`` and the turn rate
    ``a . omega``)::

        F_mu = (F . u^) u^,            u = s a
        N_mu = (N_p . o^) o^ + (p - r) x F_mu,   o = (a . omega) a

    ``axis(alpha)``, ``point(alpha)``: the axis direction and a point on it.
    Synthesised: ``F_mu = -mu |F_r| u^`` through the axis, couple ``-spin |F_r| o^``.
    """

    def __init__(self, axis: Callable, point: Callable, name: str = "slide_and_turn"):
        self.axis, self.point, self.__name__ = axis, point, name

    def remove(self, r, q, v, omega, force, moment, alpha):
        a, p = self.axis(alpha), self.point(alpha)
        slide = soft_unit((a @ (v + jnp.cross(omega, p - r))) * a, LINEAR_SPEED_FLOOR)
        turn = soft_unit((a @ omega) * a, ANGULAR_SPEED_FLOOR)
        f_mu = _along(force, slide)
        n_mu = _along(moment + jnp.cross(r - p, force), turn) + jnp.cross(p - r, f_mu)
        return force - f_mu, moment - n_mu

    def synthesize(self, m):
        a, p = _axis_numpy(self.axis, m.params), _axis_numpy(self.point, m.params)
        slide = np.einsum("ni,i->n", m.velocity + np.cross(m.omega, p - m.position), a)[:, None] * a
        f_mu = -m.sliding_magnitude() * unit_rows(slide)
        couple = -m.spin_magnitude() * unit_rows((m.omega @ a)[:, None] * a)
        return f_mu, couple + np.cross(p - m.position, f_mu)


class Thread(Friction):
    """A screw thread (pitch ``h`` metres per radian about axis ``a`` through ``p``).

    Removed by its work along the joint's own motion: the unit-rate twist is
    ``omega = a``, ``v = h a + a x (r - p)``; the reaction does no work on it, so the
    measurement's generalised force ``Q = F . (h a + a x (r - p)) + N . a`` is friction's,
    removed as a couple ``Q a`` while turning (gated by ``soft_unit`` of ``a . omega``).
    The rest is then exactly in the 1-DOF joint's reaction span, and, unlike dividing the
    measured work by ``|omega|``, velocity noise is not amplified near turn reversals.

    Synthesised as Coulomb friction on a thread of radius ``rho``: the slip at the thread
    is along the helix ``h a + rho t``, so with ``m = mu |F_r|`` and
    ``c = sign(omega . a) / sqrt(h^2 + rho^2)`` the friction is a force ``-m h c a`` along
    the axis (through it) and a couple ``-m rho^2 c a`` about it.
    ``axis, point, pitch``: functions of the parameters.
    """

    def __init__(self, axis: Callable, point: Callable, pitch: Callable, thread_radius: float = 0.015,
                 name: str = "thread"):
        self.axis, self.point, self.pitch, self.rho, self.__name__ = axis, point, pitch, thread_radius, name

    def remove(self, r, q, v, omega, force, moment, alpha):
        a, p, h = self.axis(alpha), self.point(alpha), self.pitch(alpha)
        generalised = force @ (h * a + jnp.cross(a, r - p)) + moment @ a
        turn = soft_unit((a @ omega)[None], ANGULAR_SPEED_FLOOR)[0]
        return force, moment - turn * turn * generalised * a

    def synthesize(self, m):
        a, p = _axis_numpy(self.axis, m.params), _axis_numpy(self.point, m.params)
        h = float(_axis_numpy(self.pitch, m.params))
        c = unit_rows((m.omega @ a)[:, None]) / np.hypot(h, self.rho)
        f_mu = -m.sliding_magnitude() * h * c * a
        couple = -m.sliding_magnitude() * self.rho**2 * c * a
        return f_mu, couple + np.cross(p - m.position, f_mu)


sliding_and_spinning = SlidingAndSpinning()
sliding = Sliding()
spinning = Spinning()
axial_work = RotationWork()
rotation_work = axial_work
frictionless = Frictionless()

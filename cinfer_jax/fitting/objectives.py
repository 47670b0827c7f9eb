"""Kinematic and wrench objectives (paper Section IV), written for one sample and vmapped.

**Least-squares reading.**  The paper writes ``K_error = sum_i w_i |Phi_i|`` and
``W_error = sum_i w_i LSQ(A_i, b_i)`` and calls the fit least squares.  We use squares
throughout: ``K_error = sum_i w_i |Phi_i|^2`` (m^2) and ``W_error = sum_i w_i
min_lam |A_i lam + [F_r; N_r]_i|^2`` (N^2), the maximum-likelihood objective under
Gaussian noise and smooth at a perfect fit (``|Phi|`` has a kink at zero).

**Scales.**  Summed in SI units, ``W_error`` (~(0.05 N)^2 per sample) would outweigh
``K_error`` (~(0.3 mm)^2) a thousandfold, and both are too small for a gradient
tolerance to mean anything.  The fitted objective is therefore

    J(alpha) = sum_i w_i E_i,    E_i = |Phi_i|^2 / length^2 + LSQ_i / force^2

(``|Phi_i|^2 / length^2`` becomes ``sum_j Phi_ij^2 / S_ij`` with the noise model, below)

with :class:`ObjectiveScales` ``length = 1 mm`` and ``force = 0.3 N`` by default, i.e.
each term in units of its typical residual.  Equations that are dimensionless (a body
unit vector's component along a world direction, ~ an angle in radians; a model lists
them in ``angular_rows``) are divided by ``angle = 1 deg`` instead of the length: three
times the motion-capture orientation noise, as 1 mm is three times the position noise.
(Dividing them by 1 mm made 0.3 deg of orientation noise count like 5 mm of position
error: every prismatic sample looked like an outlier to IRLS and swamped the wrench
term.)  Scales: motion-capture noise for ``Phi``, and for the
friction-resolved wrench the sensor noise (~0.05 N) *plus* the error of removing
friction along an estimated, noisy direction of motion (a 5 deg direction error on a
4 N contact force leaves 0.35 N).  With ``force = 0.1 N`` the wrench term was
over-trusted and biased point-on-line contact points on clean synthetic demonstrations;
0.3 N removed that bias (figures: benchmarks/README.md, cinfer_jax.fitting.objectives).
Moments have their own
scale (``moment = 0.03 N m``; dividing them by the force scale made moment information
count ~100x less than forces).  ``ObjectiveScales.paper_literal()`` gives the paper's
literal ``K + W`` (all four scales 1 in SI units, no noise model: note that
``ObjectiveScales(1.0, 1.0)`` alone kept the 1 deg angle scale, so angular rows weighed
~3300x more than the paper's).  By default (``adaptive``) the force and moment scales are
``max(constant, multiple x`` the recording's estimated noise ``)``
(:mod:`cinfer_jax.data.noise`), and each kinematic row is divided by the standard deviation
the pose noise induces in it plus the constants (:func:`kinematic_rows`, the
effective-variance form that keeps lever arms unbiased under pose noise), so at the
synthetic noise little changes.  Where a pose is a regressor of the wrench (the
Jacobians, the friction rule) it is the locally smoothed pose, and the friction rule
sees the measured twist projected onto the model's admissible motions
(:func:`admissible_twist`).  The method ``"kinematic"`` drops the wrench term.  ``E_i``
is also the IRLS error (Algorithm 1), so the reweighting is consistent with what is
minimised.

Sample batches are padded to a few fixed sizes and carry a ``mask``; padded samples
have weight zero everywhere.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from cinfer_jax.core.friction import ANGULAR_SPEED_FLOOR, LINEAR_SPEED_FLOOR, rest_gate
from cinfer_jax.core.jacobians import MultiplierFit, constraint_jacobians, multiplier_lsq, phi_and_jacobians
from cinfer_jax.core.linalg import spd_solve
from cinfer_jax.data.batch import SampleBatch
from cinfer_jax.data.noise import MULTIPLES, SCALES, floored
from cinfer_jax.jit import programs
from cinfer_jax.models.base import ConstraintModel


class Method(str, enum.Enum):
    """How a model is fitted: ``WRENCH`` (kinematic + wrench, the paper's method) or
    ``KINEMATIC`` (poses only).  A ``str`` enum: it compares equal to ``"wrench"`` /
    ``"kinematic"`` and serialises to JSON as that string."""

    WRENCH = "wrench"
    KINEMATIC = "kinematic"

    @classmethod
    def parse(cls, method) -> "Method":
        """The one place a method name is checked (a clear one-line error)."""
        try:
            return cls(method)
        except ValueError:
            raise ValueError(f"unknown method {method!r}; expected one of {', '.join(m.value for m in cls)}") from None

    def __str__(self) -> str:
        return self.value

    @property
    def uses_wrench(self) -> bool:
        return self is Method.WRENCH


METHODS = tuple(m.value for m in Method)


@dataclass(frozen=True)
class ObjectiveScales:
    """Noise scales that make the objective terms dimensionless (see module docstring).

    ``moment`` (N m) divides the moment rows, separately from ``force``: moments in their
    own units (0.03 N m = the 0.3 N force scale times a 0.1 m lever, as the synthetic
    sensor noise 0.05 N / 0.005 N m).  ``adaptive``: each scale becomes
    ``max(scale, multiple x`` the recording's estimated noise ``)`` (:mod:`cinfer_jax.data.noise`);
    the estimate is an array in the batch, so other noise does not re-trace.  ``twist``:
    the wrench method's twist rows (:func:`twist_rows`; off for the changepoint search's
    window fits, where a twist smoothed across a boundary charges both sides of it).
    """

    length: float = SCALES["length"]  # m
    force: float = SCALES["force"]  # N
    angle: float = SCALES["angle"]  # rad (1 deg), for a model's angular_rows
    moment: float = SCALES["moment"]  # N m
    adaptive: bool = True
    twist: bool = True  # the wrench method's twist rows (twist_rows)

    @classmethod
    def paper_literal(cls) -> "ObjectiveScales":
        """The paper's literal ``K + W`` in SI units: metres, radians, newtons and
        newton-metres summed unscaled, and no noise model."""
        return cls(length=1.0, force=1.0, angle=1.0, moment=1.0, adaptive=False)

    @classmethod
    def constant(cls) -> "ObjectiveScales":
        """Today's constants (1 mm, 1 deg, 0.3 N, 0.03 N m) without the noise model."""
        return cls(adaptive=False)

    def angular_mask(self, model: ConstraintModel) -> jnp.ndarray:
        k = model.num_equations
        return jnp.zeros(k, dtype=bool).at[jnp.asarray(model.angular_rows, dtype=int)].set(True) \
            if model.angular_rows else jnp.zeros(k, dtype=bool)

    def rows(self, model: ConstraintModel, effective: "Effective | None" = None) -> jnp.ndarray:
        """(k,) divisor of each equation of ``model.phi``: length, or angle for angular rows."""
        length, angle = (self.length, self.angle) if effective is None else (effective.length, effective.angle)
        return jnp.where(self.angular_mask(model), angle, length)


class Effective(NamedTuple):
    """The scales and rest-gate speeds used for one sample (traced scalars)."""

    length: jnp.ndarray
    angle: jnp.ndarray
    force: jnp.ndarray
    moment: jnp.ndarray
    rest_linear: jnp.ndarray
    rest_angular: jnp.ndarray


def effective_scales(scales: ObjectiveScales, noise_row) -> Effective:
    """``max(constant, multiple x estimate)`` for one sample's noise row (6,)
    (:data:`cinfer_jax.data.noise.COLUMNS`); the constants alone when not ``adaptive``."""
    noise = jnp.asarray(noise_row) if scales.adaptive else jnp.zeros(6)
    return Effective(floored(scales.length, "length_scale", noise[0]),
                     floored(scales.angle, "angle_scale", noise[1]),
                     floored(scales.force, "force_scale", noise[2]),
                     floored(scales.moment, "moment_scale", noise[3]),
                     floored(LINEAR_SPEED_FLOOR, "rest_speed", noise[4]),
                     floored(ANGULAR_SPEED_FLOOR, "rest_speed", noise[5]))


def check_method(method) -> Method:
    """``Method.parse`` (kept for callers that validate a name)."""
    return Method.parse(method)


def admissible_twist(phi_r, phi_pi, v, omega, effective: Effective) -> tuple[jnp.ndarray, jnp.ndarray]:
    """The measured twist ``(v, omega)`` of one sample projected onto the model's
    admissible motions ``Phi_r v + Phi_pi omega = 0`` (the time derivative of ``Phi = 0``;
    ``Phi_pi`` is the Jacobian for a world-frame rotation, ``omega`` world frame), in the
    metric of the velocity noise (``diag(c_v^2 I, c_w^2 I)``, the rest-gate speeds, which
    are ``6 x`` the per-axis noise or the floors): the maximum-likelihood twist given the
    constraint, ``t - S C^T (C S C^T)^{-1} C t`` with ``C = [Phi_r  Phi_pi]``.

    Why: friction opposes the *sliding* velocity, which lies in the constraint's tangent
    space, but a measured velocity also has noise across it.  A contact point's measured
    velocity ``v + omega x s`` therefore points partly into the plane, and
    ``(F . v^) v^`` strips that share of the normal force as "friction" -- a bias in the
    contact point and plane offset that grows with the angular-velocity noise, and that
    the projection reduces (figures: benchmarks/README.md, cinfer_jax.fitting.objectives).
    The paper uses the measured
    velocity; on noise-free data the two agree, since the true twist is admissible.
    A body at rest stays at rest (the projection is linear)."""
    c = jnp.concatenate([phi_r, phi_pi], axis=1)  # (k, 6)
    metric = jnp.concatenate([jnp.full(3, effective.rest_linear**2), jnp.full(3, effective.rest_angular**2)])
    twist = jnp.concatenate([v, omega])
    cs = c * metric[None, :]
    gram = cs @ c.T
    k = gram.shape[0]
    # A relative ridge keeps a vanishing constraint row (a degenerate guess) finite.
    gram = gram + 1e-10 * (jnp.trace(gram) / k + jnp.finfo(gram.dtype).tiny ** 0.5) * jnp.eye(k, dtype=gram.dtype)
    twist = twist - cs.T @ spd_solve(gram, c @ twist)
    return twist[:3], twist[3:]


def sample_wrench_fit(model: ConstraintModel, alpha, r, q, v, omega, force, moment,
                      fixed_multipliers: bool = False, effective: Effective | None = None,
                      jacobians: tuple | None = None, turned=None) -> MultiplierFit:
    """Friction removal and multiplier least squares for one sample (``alpha`` constrained).

    With ``effective`` (the sample's :class:`Effective`), velocities within the noise of
    zero are gated to zero (:func:`cinfer_jax.core.friction.rest_gate`), the twist is projected
    onto the admissible motions (:func:`admissible_twist`) before the friction rule, and
    the least squares weighs moments by ``force / moment`` scale.
    ``fixed_multipliers`` holds the optimal ``lam`` constant for differentiation
    (``stop_gradient``), for the Gauss-Newton residual form (see :func:`residuals`).
    ``jacobians``: ``(Phi_r, Phi_pi)`` when the caller has them already; ``turned``: the
    sample's accumulated rotation (:meth:`ConstraintModel.phi_at`) otherwise.
    """
    moment_weight = 1.0
    if effective is not None:
        v, omega = rest_gate(v, effective.rest_linear), rest_gate(omega, effective.rest_angular)
        moment_weight = effective.force / effective.moment
    if jacobians is None:
        jacobians = constraint_jacobians(functools.partial(model.phi_at, turned=turned), r, q, alpha)
    phi_r, phi_pi = jacobians
    fixed = jax.lax.stop_gradient
    if effective is not None:
        # Differentiated, not held fixed: the friction-removed residual turns with the
        # sliding direction, a first-order dependence on the parameters.  Held fixed, the
        # solver stopped where the partial gradient vanished: point-on-line fits 5-16
        # standard errors off (tests/test_objectives.py; figures: benchmarks/README.md,
        # cinfer_jax.fitting.objectives).
        v, omega = admissible_twist(phi_r, phi_pi, v, omega, effective)
    force_r, moment_r = model.friction(r, q, v, omega, force, moment, alpha)
    if not fixed_multipliers:
        return multiplier_lsq(phi_r, phi_pi, force_r, moment_r, moment_weight)
    # lam from held inputs: the same value, and the solve is traced without tangents.
    lam = multiplier_lsq(fixed(phi_r), fixed(phi_pi), fixed(force_r), fixed(moment_r), moment_weight).multipliers
    return MultiplierFit(lam, phi_r.T @ lam + force_r, phi_pi.T @ lam + moment_r)


def _noise_rows(batch: SampleBatch) -> jnp.ndarray:
    return batch.noise


def kinematic_rows(model: ConstraintModel, scales: ObjectiveScales, alpha, r, q, r_smooth, q_smooth, noise,
                   eff: Effective, turned=None):
    """One sample's kinematic rows: ``(Phi_r, Phi_pi, Phi, e)``; ``Phi`` (k,) at the
    measured pose ``(r, q)``, the Jacobians (k, 3) at the smoothed pose
    (:func:`cinfer_jax.data.velocity.smooth_poses`), ``e`` (k,) dimensionless with ``|e|^2``
    the sample's kinematic error.

    Not ``adaptive`` (the paper's constants): ``e_j = Phi_j / length`` (``/ angle`` for
    angular rows).  ``adaptive``: the **effective-variance (Sampson) form**
    ``e_j = Phi_j / sqrt(S_j)`` with ``S_j = D_j + s_p^2 |Phi_r,j|^2 + s_o^2 |Phi_pi,j|^2``:
    the variance of ``Phi_j`` that the recording's pose noise (``s_p`` m and ``s_o`` rad
    per axis, :mod:`cinfer_jax.data.noise`) induces at this pose and these parameters, plus
    ``D_j = length^2`` (``angle^2`` for angular rows), the paper's scales as a floor.
    Per row: the noise correlation between rows is left out (exact for one-row models;
    for the built-in multi-row ones the rows' Jacobians are orthogonal at the true
    parameters, so it vanishes to first order), and the full k x k whitening made a
    prismatic program compile longer (figures: benchmarks/README.md,
    cinfer_jax.fitting.objectives).

    Why: the orientation noise enters ``Phi`` through the lever arm (``A(q) s_bar`` of a
    contact point), so the plain squared residual's expectation grows with the lever
    (``E Phi^2 = Phi_true^2 + s_o^2 |s_bar x n|^2 + ...``): least squares shrinks contact
    points and axis offsets toward the body origin and drags the plane offset with them
    (errors in variables).  On noisy recordings that puts a point-on-plane fit several
    standard errors off (figures: benchmarks/README.md, cinfer_jax.fitting.objectives).
    Dividing by the variance the noise
    itself predicts makes the noise's share of the expected error constant in the
    parameters (Deming regression for a line, Sampson's distance in vision), which
    removes that bias to first order (it needs the derivative of ``S`` with respect to
    the parameters, so ``S`` is not held fixed).  At the synthetic default noise ``S`` is
    close to ``D`` (the noise adds 10-60 % to it), so clean data behave much as with the
    constant scales.  The Jacobians are the wrench term's too (:func:`sample_wrench_fit`),
    where the pose is a regressor and its noise would bias the fit the same way; at the
    smoothed pose they carry ~0.3x of it, and a point-on-plane fit on noisy data comes
    out less biased than with the measured pose there (figures: benchmarks/README.md,
    cinfer_jax.fitting.objectives).
    """
    phi_of = functools.partial(model.phi_at, turned=turned)
    phi = phi_of(r, q, alpha)
    _, phi_r, phi_pi = phi_and_jacobians(phi_of, r_smooth, q_smooth, alpha)
    angular = scales.angular_mask(model)
    if not scales.adaptive:
        return phi_r, phi_pi, phi, phi / jnp.where(angular, eff.angle, eff.length)
    rows = jnp.where(angular, scales.angle, scales.length)
    variance = (rows * rows + (noise[0] * noise[0]) * jnp.sum(phi_r * phi_r, axis=1)
                + (noise[1] * noise[1]) * jnp.sum(phi_pi * phi_pi, axis=1))
    return phi_r, phi_pi, phi, phi / jnp.sqrt(variance)


# The twist rows' floor, in units of the rest-gate floors (which are about twice the
# velocity noise): 3 mm/s and 0.045 rad/s, three times the noise, as the kinematic rows'
# paper scales (1 mm, 1 deg) are about three times the pose noise.  A floor is needed
# because a smoothed twist is not only noisy: on a curved path the local quadratic's slope
# is off by O(h^2) times the path's third derivative (on an outside axial-relaxed
# recording a floor at the noise level biased the radius several times as much as this
# floor does; figures: benchmarks/README.md, cinfer_jax.fitting.objectives).
TWIST_FLOOR = 1.5


def twist_rows(phi_r, phi_pi, v, omega, noise, eff: Effective, scales: ObjectiveScales) -> jnp.ndarray:
    """One sample's twist rows (k,), dimensionless: the measured (rest-gated) twist's
    violation of the constraint's time derivative, ``Phi_r v + Phi_pi omega``, over its
    standard deviation under the velocity noise, ``sqrt(m S_j)`` with
    ``S_j = s_v^2 |Phi_r,j|^2 + s_w^2 |Phi_pi,j|^2`` (``s_v``, ``s_w`` the recording's
    velocity noise, :mod:`cinfer_jax.data.noise`, plus :data:`TWIST_FLOOR` times the rest-gate
    floors in quadrature, as the kinematic rows' paper scales) and ``m`` the samples over which the smoothed
    twist's errors are correlated (:func:`cinfer_jax.data.batch.correlation_samples`: the
    rows of neighbouring samples share their noise, so each counts ``1 / m``).  Zeros
    without the noise model (``adaptive`` off: the paper's objective).

    Why: the wrench method projects the twist onto the admissible motions before the
    friction rule (:func:`admissible_twist`, the maximum-likelihood twist given the
    constraint); that projection's cost is the likelihood of the measured twist, and it
    belongs in the objective with it.  Without it, a friction rule that removes a free
    magnitude along the projected velocity absorbs any tilt of a plane *toward* the
    motion (every normal in the span of the true normal and the velocity leaves the same
    residual), which only the direction of motion tells.  On a few-sample window that
    direction is known from the velocity (smoothed over neighbouring samples), hardly
    from the window's own positions (on outside 12-sample windows the twist rows lower
    planar-relaxed's median normal error and leave point-on-plane's about as it was;
    figures: benchmarks/README.md, cinfer_jax.fitting.objectives).  Used by the wrench
    method only: the kinematic method uses no twist."""
    if not (scales.adaptive and scales.twist):
        return jnp.zeros(phi_r.shape[0], dtype=phi_r.dtype)
    v, omega = rest_gate(v, eff.rest_linear), rest_gate(omega, eff.rest_angular)
    rate = phi_r @ v + phi_pi @ omega
    s_v2 = noise[4] ** 2 + (TWIST_FLOOR * LINEAR_SPEED_FLOOR) ** 2
    s_w2 = noise[5] ** 2 + (TWIST_FLOOR * ANGULAR_SPEED_FLOOR) ** 2
    variance = s_v2 * jnp.sum(phi_r * phi_r, axis=1) + s_w2 * jnp.sum(phi_pi * phi_pi, axis=1)
    variance = jnp.maximum(variance * jnp.maximum(noise[6], 1.0), jnp.finfo(variance.dtype).tiny)
    return rate / jnp.sqrt(variance)


class Terms(NamedTuple):
    """Per-sample terms (N,) each: ``kin_m2`` ``|Phi|^2`` in m^2 (angular rows at
    ``length / angle``), ``kin`` the dimensionless kinematic error
    (:func:`kinematic_rows`), ``force2`` ``|F_res|^2`` (N^2), ``moment2`` ``|N_res|^2``
    ((N m)^2), ``twist`` the squared twist rows (:func:`twist_rows`; zero for the
    kinematic method), and the :class:`Effective` scales."""

    kin_m2: jnp.ndarray
    kin: jnp.ndarray
    force2: jnp.ndarray
    moment2: jnp.ndarray
    twist: jnp.ndarray
    eff: Effective


def sample_terms(model: ConstraintModel, method: str, alpha, batch: SampleBatch, scales: ObjectiveScales) -> Terms:
    """The :class:`Terms` of every sample; ``alpha`` constrained."""
    angular = scales.angular_mask(model)

    @programs.inline_calls
    def one(r, q, rs, qs, v, omega, force, moment, noise, turned):
        eff = effective_scales(scales, noise)
        phi_r, phi_pi, phi, e = kinematic_rows(model, scales, alpha, r, q, rs, qs, noise, eff, turned)
        phi = phi * (eff.length / jnp.where(angular, eff.angle, eff.length))
        kin_m2, kin = phi @ phi, e @ e
        if method == Method.KINEMATIC:
            return Terms(kin_m2, kin, jnp.zeros_like(kin), jnp.zeros_like(kin), jnp.zeros_like(kin), eff)
        fit = sample_wrench_fit(model, alpha, rs, qs, v, omega, force, moment, effective=eff,
                                jacobians=(phi_r, phi_pi))
        u = twist_rows(phi_r, phi_pi, v, omega, noise, eff, scales)
        return Terms(kin_m2, kin, fit.force_residual @ fit.force_residual,
                     fit.moment_residual @ fit.moment_residual, u @ u, eff)

    return jax.vmap(one)(batch.position, batch.quat, batch.smooth_position, batch.smooth_quat, batch.velocity,
                         batch.angular_velocity, batch.force, batch.moment, _noise_rows(batch), batch.turned)


def sample_errors(model: ConstraintModel, method: str, alpha, batch: SampleBatch,
                  scales: ObjectiveScales) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Per-sample ``(|Phi_i|^2, LSQ_i)``, (N,) each; ``alpha`` constrained.

    ``|Phi_i|^2`` is in m^2, angular rows converted to metres at ``length / angle`` (1 mm
    per degree by default); ``LSQ_i = |F_res|^2 + |N_res|^2`` (the paper's unweighted sum,
    N^2 and (N m)^2) at the weighted multipliers.  For the kinematic method the wrench
    part is zeros (and not computed).
    """
    t = sample_terms(model, method, alpha, batch, scales)
    return t.kin_m2, t.force2 + t.moment2


def combined_errors(model, method, alpha, batch, scales) -> jnp.ndarray:
    """``E_i`` (N,): the dimensionless per-sample error that is minimised and reweighted,
    ``|e|^2 + |F_res|^2 / force^2 + |N_res|^2 / moment^2 + |u|^2`` (``e``:
    :func:`kinematic_rows`, ``u``: :func:`twist_rows`)."""
    t = sample_terms(model, method, alpha, batch, scales)
    return t.kin + t.force2 / t.eff.force**2 + t.moment2 / t.eff.moment**2 + t.twist


def objective(alpha_raw, batch: SampleBatch, weights: jnp.ndarray, model: ConstraintModel, method: str,
              scales: ObjectiveScales) -> jnp.ndarray:
    """``J = sum_i w_i E_i`` for raw (unconstrained) parameters."""
    alpha = model.constrain(alpha_raw)
    return jnp.sum(weights * combined_errors(model, method, alpha, batch, scales))


def residuals(alpha_raw, batch: SampleBatch, weights: jnp.ndarray, model: ConstraintModel, method: str,
              scales: ObjectiveScales) -> jnp.ndarray:
    """A vector whose squared norm is :func:`objective`, for Gauss-Newton solvers.

    Rows per sample: ``sqrt(w_i) e_i`` (:func:`kinematic_rows`) and, for the wrench method,
    ``sqrt(w_i) (Phi_r^T lam + F_r) / force`` and ``sqrt(w_i) (Phi_pi^T lam + N_r) / moment``
    with the per-sample optimal ``lam`` held fixed (``stop_gradient``).  By variable
    projection the gradient of the minimum over ``lam`` equals the gradient at fixed
    optimal ``lam``, so this residual's ``J^T r`` is the exact gradient of the objective.
    """
    return residual_rows(model.constrain(alpha_raw), batch, weights, model, method, scales).reshape(-1)


def residual_rows(alpha, batch: SampleBatch, weights: jnp.ndarray, model: ConstraintModel, method: str,
                  scales: ObjectiveScales, fixed_multipliers: bool = True) -> jnp.ndarray:
    """``(N, rows)``: the rows of :func:`residuals` per sample for *constrained*
    ``alpha``; ``fixed_multipliers=False`` differentiates through the multiplier least
    squares (``lam(alpha)``, for the covariance in :mod:`cinfer_jax.fitting.uncertainty`)."""
    root_w = jnp.sqrt(weights)

    @programs.inline_calls
    def one(r, q, rs, qs, v, omega, force, moment, noise, rw, turned):
        eff = effective_scales(scales, noise)
        phi_r, phi_pi, _, e = kinematic_rows(model, scales, alpha, r, q, rs, qs, noise, eff, turned)
        kin = e * rw
        if method == Method.KINEMATIC:
            return kin
        fit = sample_wrench_fit(model, alpha, rs, qs, v, omega, force, moment, fixed_multipliers=fixed_multipliers,
                                effective=eff, jacobians=(phi_r, phi_pi))
        u = twist_rows(phi_r, phi_pi, v, omega, noise, eff, scales) * rw
        return jnp.concatenate([kin, fit.force_residual * (rw / eff.force), fit.moment_residual * (rw / eff.moment), u])

    return jax.vmap(one)(batch.position, batch.quat, batch.smooth_position, batch.smooth_quat, batch.velocity,
                         batch.angular_velocity, batch.force, batch.moment, _noise_rows(batch), root_w, batch.turned)


def pose_sigmas(scales: ObjectiveScales, noise) -> tuple:
    """Per-axis pose noise ``(m, rad)`` the BIC measures pose residuals in: the recording's
    estimate (floored at 1e-7 so noise-free data stay finite), or without the noise model
    (not ``adaptive``) the paper's scales over their noise multiples (0.4 mm, 0.4 deg)."""
    if not scales.adaptive:
        return scales.length / MULTIPLES["length_scale"], scales.angle / MULTIPLES["angle_scale"]
    return jnp.maximum(noise[0], 1e-7), jnp.maximum(noise[1], 1e-7)


RESIDUAL_STATS = ("force2", "moment2", "gain_ff", "gain_fm", "gain_mf", "gain_mm", "pose_z", "gate_linear",
                  "gate_angular", "twist_force2", "twist_moment2")


def residual_stats(model: ConstraintModel, scales: ObjectiveScales, alpha, batch: SampleBatch) -> jnp.ndarray:
    """``(N, 11)`` per sample (:data:`RESIDUAL_STATS`): ``|F_res|^2``, ``|N_res|^2``, the
    gains ``a, b, c, d`` of the linear map from measured wrench to residual, the pose
    residual's squared Mahalanobis distance ``z``, the friction rest gate's factors
    of ``v`` and of ``omega`` (:func:`cinfer_jax.core.friction.rest_gate`; 1 in motion, 0 at
    rest), and the expected ``|F_res|^2``, ``|N_res|^2`` that the estimated twist's noise
    puts there (``t_F``, ``t_M``).

    **Wrench.**  ``E |F_res|^2 = a s_F^2 + b s_M^2``, ``E |N_res|^2 = c s_F^2 + d s_M^2``
    for white sensor noise of per-axis standard deviations ``s_F``, ``s_M`` (``a =
    |dF_res/dF|_F^2``, Frobenius norms of the blocks of the 6 x 6 Jacobian; the friction
    rule and the multiplier least squares are linear in the measured wrench at a given
    twist, so the map is exact).  Why: the wrench noise is what the constraint cannot
    explain.  The residual is the measurement with the reaction ``Phi^T lam`` and friction
    removed, whatever ``lam`` does in time (white, chattering, smooth), so its scale over
    the rank that remains (``6 - k - f`` in all, split between force and moment by these
    gains) is the sensor noise (:func:`cinfer_jax.data.noise.residual_noise`), where the raw
    wrench's fourth differences take a chattering contact force for noise.  The gains also
    give the residual's dimension per sample for the BIC.

    **Twist noise.**  A friction rule removes a free magnitude along the estimated contact
    velocity; an error ``dv`` in that velocity turns the friction force by ``dv / |v_c|``
    and leaves ``mu lam dv / |v_c|`` in the residual.  Where the contact point nearly stops
    (a reversal, a pivot) this is many times the sensor noise (seen on outside
    recordings with chattering contact forces; figures: benchmarks/README.md,
    cinfer_jax.fitting.objectives).  ``t_F = sum_j |dF_res/dxi_j|^2 s_j^2`` over the
    twist's six components ``xi`` with the recording's velocity noise ``s_j``
    (:mod:`cinfer_jax.data.noise`, ``linear_speed``, ``angular_speed``), the first-order
    expectation, so that ``E |F_res|^2 = a s_F^2 + b s_M^2 + t_F``.

    **Pose.**  ``z = Phi^T S^-1 Phi`` with ``S = s_p^2 Phi_r Phi_r^T + s_o^2 Phi_pi Phi_pi^T``
    (k x k, the Jacobians at the smoothed pose, ``s_p``, ``s_o`` the recording's pose noise,
    :mod:`cinfer_jax.data.noise`): the first-order Mahalanobis distance of the measured pose
    from the constraint (Sampson's), with every row's correlation kept, in which a lever
    arm costs what its noise predicts (the BIC's pose term, :mod:`cinfer_jax.inference.selection`)."""

    @programs.inline_calls
    def one(r, q, rs, qs, v, omega, force, moment, noise, turned):
        eff = effective_scales(scales, noise)
        phi_of = functools.partial(model.phi_at, turned=turned)
        phi = phi_of(r, q, alpha)
        _, phi_r, phi_pi = phi_and_jacobians(phi_of, rs, qs, alpha)

        def residual(wrench, twist):
            fit = sample_wrench_fit(model, alpha, rs, qs, twist[:3], twist[3:], wrench[:3], wrench[3:],
                                    effective=eff, jacobians=(phi_r, phi_pi))
            return jnp.concatenate([fit.force_residual, fit.moment_residual])

        wrench, twist = jnp.concatenate([force, moment]), jnp.concatenate([v, omega])
        res = residual(wrench, twist)
        jac, jac_twist = jax.jacfwd(residual, argnums=(0, 1))(wrench, twist)  # (6, 6) each
        sq = jac * jac
        gains = jnp.stack([jnp.sum(sq[:3, :3]), jnp.sum(sq[:3, 3:]), jnp.sum(sq[3:, :3]), jnp.sum(sq[3:, 3:])])
        # The twist's own noise moves the friction direction (a free magnitude along the
        # contact velocity): its expected share of each residual part, to first order.
        twist_var = jnp.concatenate([jnp.full(3, noise[4] ** 2), jnp.full(3, noise[5] ** 2)])
        spread = jnp.nan_to_num((jac_twist * jac_twist) @ twist_var, nan=0.0, posinf=0.0)
        offsets = jnp.stack([jnp.sum(spread[:3]), jnp.sum(spread[3:])])
        s_p, s_o = pose_sigmas(scales, noise)
        cov = s_p**2 * phi_r @ phi_r.T + s_o**2 * phi_pi @ phi_pi.T
        k = cov.shape[0]
        cov = cov + 1e-12 * (jnp.trace(cov) / k + 1e-30) * jnp.eye(k, dtype=cov.dtype)
        z = phi @ spd_solve(cov, phi)
        gate_v = jnp.sum(rest_gate(v, eff.rest_linear) * v) / jnp.maximum(v @ v, 1e-300)
        gate_w = jnp.sum(rest_gate(omega, eff.rest_angular) * omega) / jnp.maximum(omega @ omega, 1e-300)
        return jnp.concatenate([jnp.stack([res[:3] @ res[:3], res[3:] @ res[3:]]), gains, z[None],
                                jnp.stack([gate_v, gate_w]), offsets])

    return jax.vmap(one)(batch.position, batch.quat, batch.smooth_position, batch.smooth_quat, batch.velocity,
                         batch.angular_velocity, batch.force, batch.moment, _noise_rows(batch), batch.turned)

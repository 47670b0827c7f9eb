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
over-trusted and biased point-on-line contact points by up to 3 mm on clean 10 s
synthetic demonstrations; 0.3 N brought them under 0.3 mm.  ``ObjectiveScales(1.0, 1.0)`` gives the paper's literal ``K + W``.  The method
``"kinematic"`` drops the wrench term.  ``E_i`` is also the IRLS error (Algorithm 1), so
the reweighting is consistent with what is minimised.

Sample batches are padded to a few fixed sizes and carry a ``mask``; padded samples
have weight zero everywhere.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from cinfer_jax.batch import SampleBatch
from cinfer_jax.models.base import ConstraintModel
from cinfer_jax.wrench import MultiplierFit, multiplier_lsq, phi_and_jacobians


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
    """Noise scales that make the objective terms dimensionless (see module docstring)."""

    length: float = 1e-3  # m
    force: float = 0.3  # N (moments enter in N m, as in the paper's LSQ rows)
    angle: float = 0.017453292519943295  # rad (1 deg), for a model's angular_rows

    def rows(self, model: ConstraintModel) -> jnp.ndarray:
        """(k,) divisor of each equation of ``model.phi``: length, or angle for angular rows."""
        k = model.num_equations
        angular = jnp.zeros(k, dtype=bool).at[jnp.asarray(model.angular_rows, dtype=int)].set(True) \
            if model.angular_rows else jnp.zeros(k, dtype=bool)
        return jnp.where(angular, self.angle, self.length)


def check_method(method) -> Method:
    """``Method.parse`` (kept for callers that validate a name)."""
    return Method.parse(method)


def sample_wrench_fit(model: ConstraintModel, alpha, r, q, v, omega, force, moment,
                      fixed_multipliers: bool = False) -> MultiplierFit:
    """Friction removal and multiplier least squares for one sample (``alpha`` constrained).

    ``fixed_multipliers`` holds the optimal ``lam`` constant for differentiation
    (``stop_gradient``), for the Gauss-Newton residual form (see :func:`residuals`).
    """
    _, phi_r, phi_pi = phi_and_jacobians(model.phi, r, q, alpha)
    return _wrench_fit(model, alpha, phi_r, phi_pi, r, q, v, omega, force, moment, fixed_multipliers)


def _wrench_fit(model, alpha, phi_r, phi_pi, r, q, v, omega, force, moment, fixed_multipliers):
    force_r, moment_r = model.friction(r, q, v, omega, force, moment, alpha)
    fit = multiplier_lsq(phi_r, phi_pi, force_r, moment_r)
    if not fixed_multipliers:
        return fit
    lam = jax.lax.stop_gradient(fit.multipliers)
    return MultiplierFit(lam, phi_r.T @ lam + force_r, phi_pi.T @ lam + moment_r)


def sample_errors(model: ConstraintModel, method: str, alpha, batch: SampleBatch,
                  scales: ObjectiveScales) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Per-sample ``(|Phi_i|^2, LSQ_i)``, (N,) each; ``alpha`` constrained.

    ``|Phi_i|^2`` is in m^2, angular rows converted to metres at ``length / angle`` (1 mm
    per degree by default); ``LSQ_i`` in N^2.  For the kinematic method the wrench part
    is zeros (and not computed).
    """
    to_length = scales.length / scales.rows(model)

    def one(r, q, v, omega, force, moment):
        if method == Method.KINEMATIC:
            phi = model.phi(r, q, alpha) * to_length
            return phi @ phi, jnp.zeros((), phi.dtype)
        value, phi_r, phi_pi = phi_and_jacobians(model.phi, r, q, alpha)
        phi = value * to_length
        fit = _wrench_fit(model, alpha, phi_r, phi_pi, r, q, v, omega, force, moment, False)
        return phi @ phi, fit.squared_error

    return jax.vmap(one)(batch.position, batch.quat, batch.velocity, batch.angular_velocity, batch.force, batch.moment)


def combined_errors(model, method, alpha, batch, scales) -> jnp.ndarray:
    """``E_i`` (N,): the dimensionless per-sample error that is minimised and reweighted."""
    kin, wre = sample_errors(model, method, alpha, batch, scales)
    return kin / scales.length**2 + wre / scales.force**2


def objective(alpha_raw, batch: SampleBatch, weights: jnp.ndarray, model: ConstraintModel, method: str,
              scales: ObjectiveScales) -> jnp.ndarray:
    """``J = sum_i w_i E_i`` for raw (unconstrained) parameters."""
    alpha = model.constrain(alpha_raw)
    return jnp.sum(weights * combined_errors(model, method, alpha, batch, scales))


def residuals(alpha_raw, batch: SampleBatch, weights: jnp.ndarray, model: ConstraintModel, method: str,
              scales: ObjectiveScales) -> jnp.ndarray:
    """A vector whose squared norm is :func:`objective`, for Gauss-Newton solvers.

    Rows per sample: ``sqrt(w_i) Phi_i / length`` (``/ angle`` for angular rows) and, for the wrench method,
    ``sqrt(w_i) (Phi_r^T lam + F_r; Phi_pi^T lam + N_r) / force`` with the per-sample
    optimal ``lam`` held fixed (``stop_gradient``).  By variable projection the gradient
    of the minimum over ``lam`` equals the gradient at fixed optimal ``lam``, so this
    residual's ``J^T r`` is the exact gradient of the objective.
    """
    alpha = model.constrain(alpha_raw)
    root_w = jnp.sqrt(weights)
    row_scales = scales.rows(model)

    def one(r, q, v, omega, force, moment, rw):
        if method == Method.KINEMATIC:
            return model.phi(r, q, alpha) * (rw / row_scales)
        value, phi_r, phi_pi = phi_and_jacobians(model.phi, r, q, alpha)
        kin = value * (rw / row_scales)
        fit = _wrench_fit(model, alpha, phi_r, phi_pi, r, q, v, omega, force, moment, True)
        wrench = jnp.concatenate([fit.force_residual, fit.moment_residual]) * (rw / scales.force)
        return jnp.concatenate([kin, wrench])

    rows = jax.vmap(one)(batch.position, batch.quat, batch.velocity, batch.angular_velocity, batch.force,
                         batch.moment, root_w)
    return rows.reshape(-1)


def paper_errors(model, method, alpha, batch, weights, scales) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(K_error, W_error)`` in SI units (m^2, N^2) with the given sample weights."""
    kin, wre = sample_errors(model, method, alpha, batch, scales)
    return jnp.sum(weights * kin), jnp.sum(weights * wre)

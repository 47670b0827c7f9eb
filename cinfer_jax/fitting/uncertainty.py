r"""Uncertainty of a fit: the Laplace / Gauss-Newton covariance at the optimum.

**Objective.**  IRLS with ``w_i = 1 / (1 + E_i^a)`` (paper Algorithm 1, ``a = 1`` by
default) converges to a stationary point of the robust objective
``sum_i rho(E_i)`` with ``rho'(E) = 1 / (1 + E^a)`` (for ``a = 1`` the Cauchy loss
``log(1 + E)``), where ``E_i = |e_i|^2`` and ``e_i`` are sample ``i``'s rows of
:func:`cinfer_jax.fitting.objectives.residuals` *without* the weights (kinematic rows over the
length / angle scale and, for the wrench method, the friction-resolved force and moment
residuals over their scales).  The fit is therefore an M-estimator and its covariance is
the **M-estimator sandwich** of that objective (with one IRLS iteration, plain least
squares: ``rho' = 1``, ``rho'' = 0``)::

    H = sum_i [ 2 rho'(E_i) J_i^T J_i + rho''(E_i) g_i g_i^T ],   g_i = 2 J_i^T e_i
    s_i = rho'(E_i) g_i / (1 - h_i)              (h_i: leverages, :func:`leverages`)
    M = f(b) n / (n - m) sum_{|l| <= L} (1 - |l| / (L + 1)) sum_i s_i s_{i+l}^T
                                 (Newey-West, :func:`hac_meat`; L: the bandwidth, :func:`_bandwidth`;
                                  f(b): the fixed-b factor, :func:`fixed_b_factor`, b = (L + 1) / n)
    Cov = H^+ M H^+            (an item of q dimensions: times f_q(b) / f(b), its own region's)

``J_i = de_i / dtheta`` is differentiated *through* the per-sample multiplier least
squares (the full variable-projection Jacobian, ``lam(alpha)`` re-optimised rather than
held fixed as in the solver's residual).  ``H`` is the Gauss-Newton Hessian of the robust
objective at the final errors (the weights recomputed there, which is where IRLS
converges).  Why the ``rho''`` term: without it (the fixed-weight sandwich) the regions
under-cover the truth for ``ball_joint``, whose ``rho''`` term is negative (down-weighting
flattens the objective, so the fixed-weight bread overstates the information); with it
they cover it far more often (figures: benchmarks/README.md,
cinfer_jax.fitting.uncertainty).  The sandwich needs no noise level: the scales are
2.5-4x the estimated noise and differ between kinematic and wrench rows, so no single
``s^2`` would fit all rows.  The
classical ``s^2 (J^T W J)^+``, ``s^2 = sum_i w_i E_i / (n k - m)``, is also returned
(``classical``) for comparison: it under-covers badly (see ``experiments/calibration.py``).

**Tangent space.**  Parameters are flattened constrained values ``x`` (unit vectors unit,
``t`` orthogonal to ``s``).  ``e`` is evaluated at ``constrain(x)``, so it does not change
along the directions the retraction removes (a unit vector's length, ``t``'s component
along ``s``).  The tangent basis ``T`` (``p x t``, ``t = model.tangent_dim``, gauges included) is
the ``t`` leading left singular vectors of ``d constrain / dx`` at the optimum (singular
values 1 on the tangent space, 0 across it); ``J_i`` above is ``(de_i/dx) T``, and the
parameter covariance reported is ``T Cov T^T`` (``p x p``, rank ``m``).

**Unidentified directions.**  With the columns of ``J`` equilibrated (lengths and angles
made comparable), ``H = V diag(lam) V^T``; directions with ``lam <= RTOL max|lam|`` (or
negative) are not determined by the data.  The sandwich would give them *zero* variance
(their score is zero too), so along them the covariance is ``2 s^2 / max(lam, RTOL
max|lam|)`` instead: huge, finite, and an item whose variance comes mostly from them (or
whose standard error passes :data:`UNIDENTIFIED_LIMITS`) is flagged ``unidentified``.
A flagged item's reported region (``FitResult.covariance["geometry"]``) is then the ball
of its standard error, not the linearised ellipsoid (:func:`unidentified_regions`).

**Geometry.**  ``Cov_g = G Cov G^T`` with ``G = d geometry / dx T`` (``jacfwd``).  Reported
per type (:mod:`cinfer_jax.models.geometry_types`): a direction as ``sqrt(trace)`` of its
covariance projected on the plane normal to it (the 2x2 tangent covariance), in degrees;
a point as ``sqrt(trace)`` of its 3x3 covariance in millimetres (a line's point: across
the line, the 2x2 part that matters); lengths and plane offsets in millimetres; a pitch
in its own unit (m/rad).

Everything is traceable and computed inside the fitting program, vmapped over its lanes
(no extra compiled program); values stay finite for degenerate data (zero residuals,
zero Jacobian columns, rank-deficient or indefinite ``H``), and a lane whose Jacobian or
information matrix overflowed reports every item unidentified instead of decomposing a
non-finite matrix (:func:`cinfer_jax.core.linalg.finite_or_identity`).  The
eigen-decompositions are :func:`cinfer_jax.core.linalg.symmetric_eigh` (Jacobi rotations), not
LAPACK: batched LAPACK calls deadlocked XLA's thread pool (see there).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from cinfer_jax.core.linalg import finite_or_identity, symmetric_eigh
from cinfer_jax.fitting.objectives import Method, ObjectiveScales, residual_rows
from cinfer_jax.models.base import ConstraintModel
from cinfer_jax.models.geometry_types import CHI2_95_2D

RTOL = 1e-10  # identified eigen-directions of the equilibrated information: lam > RTOL lam_max
Z95 = 1.959963984540054
CHI2_95 = {1: 3.841458820694124, 2: CHI2_95_2D, 3: 7.814727903251178}
# A standard error past these bounds means the data do not determine the item (flagged).
UNIDENTIFIED_LIMITS = {"deg": 30.0, "mm": 100.0, "": 0.1}
MAX_VARIANCE = 1e12  # caps a variance (in the item's unit squared) so JSON stays finite


def full_residuals(model: ConstraintModel, method, scales: ObjectiveScales, alpha, batch, weights):
    """``(N, rows)``: :func:`cinfer_jax.fitting.objectives.residuals` per sample for constrained
    ``alpha``, differentiable through the multiplier least squares (``lam(alpha)``)."""
    return residual_rows(alpha, batch, weights, model, method, scales, fixed_multipliers=False)


# The HAC bandwidth's cap as a share of the samples (0 turns the HAC meat off: the plain
# sum of outer products).  A quarter: beyond it a window cannot estimate its long-run
# variance at all.  On since its regions use fixed-b critical values
# (:func:`fixed_b_factor`): without them the HAC meat lowered the outside windows'
# coverage at 40 and 120 samples while it raised it on 360 and whole recordings; with
# them and the leverage correction it raised every length (figures: benchmarks/README.md,
# cinfer_jax.fitting.uncertainty).
HAC_MAX_SHARE = 0.25


def _meat_gradient(model: ConstraintModel, method, batch, js, rows, grad):
    """(N, m) ``dE_i / dtheta`` for the meat: ``grad`` with the twist rows' part times
    ``sqrt(m_c)`` (``m_c`` the samples a smoothed twist shares its noise with,
    :func:`cinfer_jax.data.batch.correlation_samples`).  Why: the objective counts each twist
    row ``1 / m_c`` (:func:`cinfer_jax.fitting.objectives.twist_rows`), right for the bread, but
    the rows of neighbouring samples carry nearly the same noise, so the variance of their
    summed scores is ``m_c`` times what independent samples would give; without the factor
    a 12-sample hinge window reported its axis as far more precise than it was (figures:
    benchmarks/README.md, cinfer_jax.fitting.uncertainty).

    Kept beside the HAC meat, which also sees the smoothing's correlation, because the
    two are not the same correction: with the factor dropped, or cut to
    ``sqrt(m_c / (L + 1))`` (only what a bandwidth ``L`` below ``m_c`` misses), the outside
    ``fit_10s/`` windows' coverage fell from 0.95 / 0.98 / 0.98 / 0.98 (40 / 120 / 360 /
    whole) to 0.87 / 0.93 / 0.93 / 0.95 (dropped) and 0.90 / 0.93 / 0.93 / 0.95 (cut); more
    cells read inside 85-99 % (0.41 -> 0.59 / 0.61) but axial items fell below it for
    real (``radius`` at 360 samples 6 of 12, ``center`` at 40 0.75 of 180, Wilson
    intervals wholly below 0.85): a rotation's smoothed twist is off along the arc by
    more than its noise, over longer than ``m_c`` samples (the :data:`TWIST_FLOOR
    <cinfer_jax.fitting.objectives.TWIST_FLOOR>` comment), which the factor covers and a
    ``m_c``-sample bandwidth does not (2026-12-23, not committed as a switch).  The twist rows are the last
    ``k`` of each sample's rows for the wrench method
    (:func:`cinfer_jax.fitting.objectives.residual_rows`)."""
    k = model.num_equations
    if not Method.parse(method).uses_wrench or rows.shape[1] < 6 + 2 * k:
        return grad
    extra = jnp.sqrt(jnp.maximum(batch.noise[:, 6], 1.0)) - 1.0
    return grad + 2.0 * extra[:, None] * jnp.einsum("nkm,nk->nm", js[:, -k:], rows[:, -k:])


def _bandwidth(batch, n):
    """The HAC bandwidth in samples: the errors' correlation length (the batch's last noise
    column, :func:`cinfer_jax.data.batch.correlation_samples`), at most :data:`HAC_MAX_SHARE` of
    the samples (a window shorter than a few correlation lengths cannot estimate its
    long-run variance: at a bandwidth near its length the scores, which sum to zero at the
    optimum, cancel)."""
    lag = batch.noise[0, 6] if batch.noise.shape[-1] > 6 else jnp.asarray(0.0)
    return jnp.clip(jnp.minimum(lag, HAC_MAX_SHARE * n), 0.0, n)


# A sample's leverage is capped here before the jackknife factor 1 / (1 - h): a sample
# that alone determines a direction would otherwise make the meat unbounded.
MAX_LEVERAGE = 0.8


def leverages(js: jnp.ndarray, grad: jnp.ndarray, rho1: jnp.ndarray, rho2: jnp.ndarray,
              binv: jnp.ndarray) -> jnp.ndarray:
    """(N,) each sample's leverage ``h_i = tr(H^+ H_i)`` on the fit, ``H_i = 2 rho'_i
    J_i^T J_i + rho''_i g_i g_i^T`` its share of the bread (so ``sum_i h_i`` is the rank of
    ``H``), clipped to ``[0, MAX_LEVERAGE]``.

    Why: the meat divides each score by ``1 - h_i`` (HC3, the jackknife's small-sample
    form of the sandwich; MacKinnon and White 1985).  A sample's residual is smaller than
    its noise by about the share of it the fit absorbed, so the plain sum of squared
    scores understates the variance where ``m / n`` is not small: on the outside
    40- and 120-sample windows of the four worst-covered models, the nominal 95 % regions
    covered 0.74 of the items with the plain meat and 0.80 with this one (figures:
    benchmarks/README.md, cinfer_jax.fitting.uncertainty)."""
    own = 2.0 * rho1 * jnp.einsum("nkm,ml,nkl->n", js, binv, js) + rho2 * jnp.einsum("nm,ml,nl->n", grad, binv, grad)
    return jnp.clip(own, 0.0, MAX_LEVERAGE)


# Fixed-b 95 % critical values of the Wald statistic of ``q`` = 1, 2, 3 items whose
# covariance holds a Bartlett HAC meat at a bandwidth share ``b`` of the samples, held
# fixed as the samples grow (Kiefer and Vogelsang 2005), at the shares of
# FIXED_B_GRID; simulated by experiments/fixed_b_table.py (500 samples, 40,000 series per
# value, seed 0).  At b = 0 the chi-square values (CHI2_95).  For q = 1 they are Kiefer and
# Vogelsang's polynomial c(b)^2, c(b) = 1.96 + 2.9694 b + 0.4160 b^2 - 0.5324 b^3
# (checked in tests/test_uncertainty.py).
FIXED_B_GRID = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
FIXED_B_95 = {
    1: (CHI2_95[1], 4.054, 4.392, 4.959, 5.625, 6.423, 7.210, 8.058, 10.194, 11.960),
    2: (CHI2_95[2], 6.408, 7.279, 8.758, 10.312, 12.288, 14.738, 16.695, 21.871, 26.842),
    3: (CHI2_95[3], 8.503, 9.859, 12.508, 15.934, 19.611, 23.784, 27.667, 36.575, 46.053),
}


def fixed_b_factor(b, dim: int = 1):
    """``cv_q(b) / chi2_q``: the factor on a covariance with a Bartlett HAC meat whose
    bandwidth ``M = b n`` is not a vanishing share of the ``n`` samples, so that the
    nominal 95 % region of a ``q = dim``-dimensional item (``chi2_95(q)``) has the fixed-b
    coverage (interpolated in :data:`FIXED_B_95`, ``b`` clipped to its grid).

    Why: a bandwidth of a few correlation lengths is a large share of a short window,
    and there the HAC estimate is both biased low (the scores sum to zero at the
    optimum, so the long windows of summed scores cancel) and noisy; the usual
    chi-square critical values then under-cover.  Fixed-b theory gives the critical
    values that account for both.  They grow faster with ``b`` the more dimensions the
    region has (the noise of a ``q x q`` estimate enters its inverse): at ``b = 0.3``,
    2.1x chi-square for one dimension, 2.8x for two, 3.5x for three, so the
    one-dimensional factor alone (as before) under-covered directions and points on
    short windows (figures: benchmarks/README.md, cinfer_jax.fitting.uncertainty)."""
    grid = jnp.asarray(FIXED_B_GRID)
    b = jnp.clip(b, 0.0, grid[-1])
    return jnp.interp(b, grid, jnp.asarray(FIXED_B_95[dim])) / CHI2_95[dim]


def hac_meat(score: jnp.ndarray, lag) -> jnp.ndarray:
    """``sum_{|l| <= L} (1 - |l| / (L + 1)) Gamma_l`` (Newey-West, Bartlett weights) of the
    per-sample scores ``score (N, m)`` (time order, padding zero), bandwidth ``L = lag``
    (traced): computed exactly as ``(1 / (L + 1)) sum_t S_t S_t^T`` over every window
    ``S_t`` of ``L + 1`` consecutive scores that overlaps the samples (``O(N m^2)``, one
    program for any bandwidth).  ``L = 0``: the plain ``sum_i s_i s_i^T``.

    Why: the wrench rows use poses and velocities smoothed over 0.2 s (24 samples at
    120 Hz), and two-clock data are low-passed, so neighbouring samples' scores are
    correlated and the independent-sample meat is too small (on outside recordings the
    95 % regions under-covered the truth; figures: benchmarks/README.md,
    cinfer_jax.fitting.uncertainty)."""
    n = score.shape[0]
    lag = jnp.round(jnp.asarray(lag, score.dtype))
    csum = jnp.concatenate([jnp.zeros((1, score.shape[1]), score.dtype), jnp.cumsum(score, axis=0)])
    starts = jnp.arange(-n, n)  # every window [t, t + L] that can overlap [0, n) for L < n
    hi = jnp.clip(starts + lag.astype(jnp.int32) + 1, 0, n)
    lo = jnp.clip(starts, 0, n)
    sums = csum[hi] - csum[lo]
    return sums.T @ sums / (lag + 1.0)


def laplace(model: ConstraintModel, method, scales: ObjectiveScales, alpha, batch, weights=None,
            exponent: float | None = 1.0) -> dict:
    """Covariances of one fit (traceable; see the module docstring).

    ``exponent``: the IRLS exponent ``a`` (the fit is the M-estimator of
    ``rho'(E) = 1 / (1 + E^a)``), or ``None`` for plain least squares (one IRLS
    iteration).  ``weights`` is unused (the weights are recomputed from the final errors,
    which is what IRLS converges to); kept for the summary's signature.

    Returns ``{"params": (p, p)`` covariance of the flattened constrained parameters
    (:func:`param_names` order), ``"geometry": {key: (d, d)}``, ``"classical": {key:
    (d, d)}`` (``s^2 (J^T W J)^+`` propagated, for comparison), ``"weak": {key: ()}`` (the
    variance trace contributed by unidentified directions), ``"s2": ()}``.
    """
    del weights
    method = Method.parse(method)
    flat, unravel = ravel_pytree(alpha)
    m = model.num_effective_params  # the degrees of freedom the fit uses (gauges excluded)
    mask = batch.mask

    def constrained(x):
        return model.constrain(unravel(x))

    def res(x):
        return full_residuals(model, method, scales, constrained(x), batch, mask)

    # (N, k, p) Jacobian and the (N, k) unweighted e_i (zero for padding) from one pass
    jac, rows = jax.jacfwd(lambda x: (res(x),) * 2, has_aux=True)(flat)
    n_samples, k = rows.shape
    cjac, finite = finite_or_identity(jax.jacfwd(lambda x: ravel_pytree(constrained(x))[0])(flat))
    _, u = symmetric_eigh(cjac @ cjac.T)  # left singular vectors, ascending singular values
    basis = u[:, ::-1][:, :model.tangent_dim]  # (p, t) tangent space of the parameter constraints
    jt = jnp.einsum("nkp,pm->nkm", jac, basis)
    jt = jnp.where(jnp.isfinite(jt), jt, 0.0)
    rows = jnp.where(jnp.isfinite(rows), rows, 0.0)

    err = jnp.sum(rows * rows, axis=1)  # E_i
    if exponent is None:
        rho1, rho2 = mask, jnp.zeros_like(err)
    else:
        a = float(exponent)
        e = jnp.maximum(err, 1e-12)
        ea = e**a
        rho1 = mask / (1.0 + ea)  # rho'(E): the IRLS weight
        rho2 = -mask * a * ea / (e * (1.0 + ea) ** 2)  # rho''(E)
    cols = jnp.sqrt(jnp.einsum("n,nkm->m", rho1, jt * jt))
    cols = jnp.maximum(cols, 1e-8 * jnp.max(cols) + 1e-300)
    js = jt / cols
    grad = 2.0 * jnp.einsum("nkm,nk->nm", js, rows)  # dE_i / dtheta
    gn = 2.0 * jnp.einsum("n,nkm,nkl->ml", rho1, js, js)
    bread = gn + jnp.einsum("n,nm,nl->ml", rho2, grad, grad)
    bread, bread_finite = finite_or_identity(0.5 * (bread + bread.T))
    lam, vec = symmetric_eigh(bread)
    top = jnp.maximum(jnp.max(jnp.abs(lam)), 1e-300)
    ident = lam > RTOL * top
    inv_ident = jnp.where(ident, 1.0 / jnp.where(ident, lam, 1.0), 0.0)
    inv_weak = jnp.where(ident, 0.0, 1.0 / jnp.maximum(lam, RTOL * top))
    binv = (vec * inv_ident) @ vec.T

    n = jnp.maximum(jnp.sum(mask), 1.0)
    score = rho1[:, None] * _meat_gradient(model, method, batch, js, rows, grad)
    score = score / (1.0 - leverages(js, grad, rho1, rho2, binv))[:, None]
    lag = jnp.round(_bandwidth(batch, n))  # hac_meat's own rounding, so the share is of the lag it uses
    bandwidth_share = jnp.where(lag > 0, (lag + 1.0) / n, 0.0)  # Bartlett weights vanish at lag L + 1
    # the parameters' covariance for one-dimensional regions; items of more dimensions
    # are scaled to theirs below
    meat = hac_meat(score, lag) * (n / jnp.maximum(n - m, 1.0)) * fixed_b_factor(bandwidth_share)
    s2 = jnp.sum(rho1 * err) / jnp.maximum(n * k - m, 1.0)
    weak = 2.0 * s2 * (vec * inv_weak) @ vec.T
    sandwich = binv @ meat @ binv
    unscale = jnp.outer(1.0 / cols, 1.0 / cols)
    cov_t = (sandwich + weak) * unscale
    gn, gn_finite = finite_or_identity(0.5 * gn)
    finite = finite & bread_finite & gn_finite
    glam, gvec = symmetric_eigh(gn)
    gtop = jnp.maximum(jnp.max(glam), 1e-300)
    classical_t = s2 * (gvec / jnp.maximum(glam, RTOL * gtop)) @ gvec.T * unscale
    weak_t = weak * unscale
    # A Jacobian or information matrix that overflowed (a diverged restart lane): nothing
    # is determined, every item is flagged (the identity was decomposed instead).
    undetermined = MAX_VARIANCE * jnp.eye(cov_t.shape[0], dtype=cov_t.dtype)
    cov_t, classical_t, weak_t = (jnp.where(finite, c, undetermined) for c in (cov_t, classical_t, weak_t))

    geo_jac = jax.jacfwd(lambda x: {key: jnp.reshape(v, (-1,)) for key, v in model.geometry(constrained(x)).items()})(flat)
    geometry, classical, weak_var = {}, {}, {}
    for key, g in geo_jac.items():
        gt = jnp.where(jnp.isfinite(g), g, 0.0) @ basis  # (d, m)
        none = MAX_VARIANCE * jnp.eye(gt.shape[0], dtype=gt.dtype)
        dim = model.geometry_types[key].region_dim
        to_dim = fixed_b_factor(bandwidth_share, dim) / fixed_b_factor(bandwidth_share)
        geometry[key] = jnp.where(finite, to_dim * (gt @ cov_t @ gt.T), none)
        classical[key] = jnp.where(finite, gt @ classical_t @ gt.T, none)
        weak_var[key] = jnp.where(finite, jnp.trace(gt @ weak_t @ gt.T), jnp.trace(none))
    return {"params": basis @ cov_t @ basis.T, "geometry": geometry, "classical": classical, "weak": weak_var,
            "s2": s2}


def param_names(model: ConstraintModel) -> list[str]:
    """Labels of the flattened parameters (``ravel_pytree`` order: sorted names)."""
    out = []
    for name in sorted(model.params):
        size = model.params[name].size
        out += [name] if size == 1 and not model.params[name].shape else [f"{name}[{i}]" for i in range(size)]
    return out


def key_name(key: str, kind) -> str:
    """The JSON key of an item's standard error: ``normal_deg``, ``offset_mm``, ``pitch``."""
    return f"{key}_{kind.report_unit}" if kind.report_unit else key


def item_covariance(key: str, kind, cov, geometry: dict) -> np.ndarray:
    """An item's covariance in its reported unit (rad -> deg, m -> mm), read through its
    type's projector (:meth:`~cinfer_jax.models.geometry_types.Quantity.tangent_projector`)."""
    cov = np.atleast_2d(np.asarray(cov, float))
    proj = kind.tangent_projector(key, geometry)
    if proj is not None:
        cov = proj @ cov @ proj
    return np.clip(cov * kind.report_factor**2, -MAX_VARIANCE, MAX_VARIANCE)


def standard_errors(model: ConstraintModel, geometry: dict, cov: dict, weak: dict | None = None) -> dict:
    """``{"normal_deg": ..., "offset_mm": ..., "unidentified": [keys]}`` from geometry
    covariances (``sqrt(trace)`` of each item's projected covariance).  An item is
    *unidentified* when its standard error passes :data:`UNIDENTIFIED_LIMITS` (30 deg,
    100 mm, 0.1 for a pitch) or most of its variance comes from directions the data do
    not determine (``weak``)."""
    out, flagged = {}, []
    for key, kind in model.geometry_types.items():
        c = item_covariance(key, kind, cov[key], geometry)
        se = float(np.sqrt(max(float(np.trace(c)), 0.0)))
        out[key_name(key, kind)] = se
        weak_fraction = 0.0
        if weak is not None:
            total = float(np.trace(np.atleast_2d(np.asarray(cov[key], float))))
            weak_fraction = float(weak[key]) / total if total > 0 else 0.0
        if se > UNIDENTIFIED_LIMITS[kind.report_unit] or weak_fraction > 0.5 or not np.isfinite(se):
            flagged.append(key)
    out["unidentified"] = flagged
    return out


def unidentified_regions(model: ConstraintModel, geometry: dict, cov: dict, unidentified) -> dict:
    """``cov`` (geometry covariances, SI units, ``{key: (d, d)}``) with each item of
    ``unidentified`` of more than one dimension replaced by the **ball of its standard
    error**: ``(trace(P C P) / rank P) P``, ``P`` its type's tangent projector (the
    identity for a point), so its standard error (``sqrt(trace)``) is unchanged and its
    95 % region is the ball of that radius (scaled by ``chi2_95``).  Identified items
    and one-dimensional ones (an offset, a radius, a pitch: an interval has no thin axis)
    are returned as they are.

    Why: an unidentified item's linearised region is an ellipsoid whose long axis (what
    the data do not determine) reaches far past where the linearisation of the geometry
    holds.  Along it the item moves on a curve (a hinge seen over a short arc: the centre
    slides along the radius while the axis tilts), and the ellipsoid's thin axes, tangent
    to that curve at the fit, claim a precision across it that nothing supports.  On the
    outside ``fit_10s/`` hinge windows of 40 samples (axial, axial_relaxed), 22 of the 68
    flagged centres lay outside their ellipsoids (on axial ones about 100 mm off, with
    standard errors of metres).  The ball says only what the fit supports: the item is not determined to
    better than its standard error.  The price: a flagged item whose unidentified
    directions really are flat (a contact point that never turns, known only along the
    normal) loses the precision of its identified component; it is flagged either way."""
    flagged = set(unidentified)
    out = dict(cov)
    for key, kind in model.geometry_types.items():
        c = np.atleast_2d(np.asarray(cov[key], float))
        if key not in flagged or c.shape[0] < 2:
            continue
        proj = kind.tangent_projector(key, geometry)
        proj = np.eye(c.shape[0]) if proj is None else proj
        rank = max(int(round(float(np.trace(proj)))), 1)
        out[key] = float(np.trace(proj @ c @ proj)) / rank * proj
    return out


def covers(model: ConstraintModel, truth: dict, geometry: dict, cov: dict, level: str = "95") -> dict[str, bool]:
    """Per item: whether the truth lies in the nominal 95 % confidence region of the fit,
    ``delta^T Cov^+ delta <= chi2_95(rank)`` with ``delta`` the item's error (directions
    sign-aligned and taken in the tangent plane, a line's point across the line, a
    plane offset after aligning the normals)."""
    out = {}
    for key, kind in model.geometry_types.items():
        delta = kind.truth_delta(key, truth, geometry)
        c = item_covariance(key, kind, cov[key], geometry)
        proj = kind.tangent_projector(key, geometry)
        if proj is not None:
            delta = proj @ delta
        w, v = np.linalg.eigh(c)
        keep = w > 1e-12 * max(w.max(), 1e-300)
        rank = int(max(1, keep.sum()))
        z = (v.T @ delta)[keep]
        d2 = float(np.sum(z * z / w[keep])) if keep.any() else (0.0 if np.allclose(delta, 0) else np.inf)
        out[key] = bool(d2 <= CHI2_95[min(rank, 3)])
    return out

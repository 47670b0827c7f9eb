"""What a fit reports: :class:`FitResult` (parameters, geometry, errors, quality,
uncertainty), the best restart by a common robust loss, and the loop-free summary
program of the chosen fits."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.data import noise as noise_mod
from cinfer_jax.data.batch import SampleBatch
from cinfer_jax.data.noise import residual_noise
from cinfer_jax.fitting import solvers
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.irls import IRLSResult
from cinfer_jax.fitting.objectives import Method, ObjectiveScales, residual_stats, sample_terms
from cinfer_jax.fitting.uncertainty import laplace, param_names, standard_errors, unidentified_regions
from cinfer_jax.jit import programs
from cinfer_jax.models.base import ConstraintModel

# -- results -------------------------------------------------------------------------------

def _jsonable(tree):
    return jax.tree_util.tree_map(lambda x: np.asarray(x).tolist(), tree)


@dataclass(frozen=True)
class FitResult:
    """A fitted constraint.

    model, method: what was fitted and how.
    params: the constrained parameters (unit vectors unit, ``s . t = 0``), numpy arrays.
    geometry: interpretable world-frame geometry (see each model's docstring).
    objective: final ``J = sum_i w_i E_i`` (dimensionless, see :mod:`cinfer_jax.fitting.objectives`).
    kinematic_error, wrench_error: the paper's ``K_error`` (m^2) and ``W_error`` (N^2)
        with the final weights (``wrench_error`` is also reported for kinematic fits).
    weights: (n,) final normalised IRLS weights of the samples.
    restart_objectives: final objective ``sum w_i E_i`` of every restart fitted on all
        samples (all ``restarts``, or the ``polish`` best after exploring on a subsample),
        each with its *own* weights, so not comparable across restarts.
    restart_losses: the common yardstick the restart is chosen by: the mean Cauchy loss
        ``log(1 + E_i)`` over all samples (what IRLS with ``a = 1`` minimises), per restart.
    status: solver status of the chosen restart (see :mod:`cinfer_jax.fitting.solvers`).
    noise: the recording's noise estimate and the scales used (:func:`cinfer_jax.data.noise.report`).
    quality: fit-quality signal, RMS residuals over the samples in units of the noise
        scales used (``kinematic_rms``: of the effective-variance rows, 1 is a residual at
        the noise the pose noise predicts there plus the paper's scale;
        ``force_rms``, ``moment_rms``: 1 is a residual at the scale, which is 4x the
        estimated per-axis noise) and ``poor_fraction``, the share of samples with a total
        error above 5x the scales.
    uncertainty: standard errors of the geometry from the Laplace / Gauss-Newton
        covariance at the optimum (:mod:`cinfer_jax.fitting.uncertainty`), keyed by item and unit:
        ``"normal_deg"`` (directions: sqrt(trace) of the 2x2 tangent covariance, degrees),
        ``"offset_mm"``, ``"radius_mm"``, ``"center_mm"``, ``"contact_point_body_mm"``
        (lengths and points, mm; points sqrt(trace) of the 3x3 covariance), ``"pitch"``
        (m/rad); ``"unidentified"`` lists the items the data do not determine (their
        standard errors are then large and not to be trusted as numbers).
    residual_noise: the per-axis sensor noise this fit's wrench residual implies,
        ``{"force", "moment"}`` (NaN where the residual leaves too little rank to tell)
        and their information (:func:`cinfer_jax.data.noise.residual_noise`).
    residual_stats: (n, 11) per-sample residual statistics
        (:func:`cinfer_jax.fitting.objectives.residual_stats`), the BIC's input.
    covariance: ``{"param_names", "params" (p, p)`` covariance of the flattened
        constrained parameters, ``"geometry": {key: (d, d)}`` (SI units; an unidentified
        item's is the ball of its standard error,
        :func:`cinfer_jax.fitting.uncertainty.unidentified_regions`), ``"classical"``
        (the ``s^2 (J^T J)^+`` alternative, for comparison), ``"s2"}``.
    """

    model: str
    method: str
    params: dict
    geometry: dict
    objective: float
    kinematic_error: float
    wrench_error: float
    weights: np.ndarray
    restart_objectives: np.ndarray
    status: int
    num_samples: int
    noise: dict = field(default_factory=dict)
    quality: dict = field(default_factory=dict)
    restart_losses: np.ndarray | None = None
    residual_noise: dict = field(default_factory=dict)
    residual_stats: np.ndarray | None = field(default=None, repr=False)
    uncertainty: dict = field(default_factory=dict)
    covariance: dict = field(default_factory=dict)
    # The noise model the fit was made under (its recording's, with the wrench noise the
    # fit's residual found): a value, so a later call starts from its own data.
    noise_model: noise_mod.NoiseModel | None = field(default=None, repr=False)

    @property
    def poor(self) -> bool:
        """Whether the fit explains the data poorly: most samples' residuals above 5x the
        objective's noise scales (see ``quality``)."""
        return bool(self.quality.get("poor_fraction", 0.0) > 0.5)

    @property
    def status_name(self) -> str:
        return solvers.STATUS_NAMES.get(self.status, str(self.status))

    def to_dict(self) -> dict:
        """JSON-ready ``{"model", "method", "objective", "params", "geometry", ...}``."""
        return {"model": self.model, "method": self.method, "objective": float(self.objective),
                "params": _jsonable(self.params), "geometry": _jsonable(self.geometry),
                "kinematic_error": self.kinematic_error, "wrench_error": self.wrench_error,
                "status": self.status_name, "num_samples": self.num_samples,
                "restart_objectives": [float(x) for x in self.restart_objectives],
                "restart_losses": None if self.restart_losses is None else [float(x) for x in self.restart_losses],
                "noise": self.noise, "quality": self.quality, "uncertainty": self.uncertainty,
                "param_covariance": {"names": list(self.covariance.get("param_names", [])),
                                     "matrix": _jsonable(self.covariance.get("params", np.zeros((0, 0))))}}


def _robust_exponent(config: FitConfig) -> float | None:
    """The M-estimator the fit is (for its covariance): IRLS exponent ``a``, or ``None``
    for plain weighted least squares (one IRLS iteration)."""
    return float(config.irls_exponent) if config.irls_iterations > 1 else None


@programs.one_shot
def summaries(model: ConstraintModel, scales: ObjectiveScales, method: Method, exponent, uncertain, alpha, batch,
              weights):
    """:func:`_summary` of many chosen fits ``(D, ...)`` in one program (eager geometry on
    the host would compile one tiny program per operation).

    A program of its own, not a part of the fitting program: it runs once per call (no
    loop), so XLA compiles it at optimisation level 0 (:func:`cinfer_jax.jit.programs.one_shot`),
    and it holds only the chosen fit of each recording.  Inside the fitting program the
    summary with its covariance was a large share of XLA's compile time; split off (with
    :func:`starts_lanes`), a cold ``fit_many`` is faster, and a second call takes as long
    as before (figures: benchmarks/README.md, cinfer_jax.fitting.results)."""
    return jax.vmap(functools.partial(_summary, model, scales, method, exponent, uncertain))(alpha, batch, weights)


def _summary(model: ConstraintModel, scales: ObjectiveScales, method: Method, exponent, uncertain, a, b, w):
    """``(K_error, W_error, geometry, quality (4,), covariances, residual stats (N, 6))`` of
    one fit (traceable); the covariances are :func:`cinfer_jax.fitting.uncertainty.laplace` of the
    M-estimator with IRLS exponent ``exponent`` at the fit (``None`` when not
    ``uncertain``); the stats, :func:`cinfer_jax.fitting.objectives.residual_stats`, give
    the sensor noise the fit leaves unexplained (:func:`cinfer_jax.data.noise.residual_noise`) and the BIC's
    terms (:func:`cinfer_jax.fitting.objectives.residual_stats`)."""

    # One pass of the wrench terms serves both: the paper's errors (W_error is reported
    # for kinematic fits too) and the quality, whose wrench part a kinematic fit leaves out.
    t = sample_terms(model, Method.WRENCH, a, b, scales)
    kin, wre = jnp.sum(w * t.kin_m2), jnp.sum(w * (t.force2 + t.moment2))
    k2, f2, n2 = t.kin, t.force2 / t.eff.force**2, t.moment2 / t.eff.moment**2
    if not method.uses_wrench:
        f2, n2 = jnp.zeros_like(f2), jnp.zeros_like(n2)
    n = jnp.maximum(jnp.sum(b.mask), 1.0)
    rms = [jnp.sqrt(jnp.sum(b.mask * x) / n) for x in (k2, f2, n2)]
    poor = jnp.sum(b.mask * ((k2 + f2 + n2) > 25.0)) / n
    cov = laplace(model, method, scales, a, b, w, exponent) if uncertain else None
    stats = residual_stats(model, scales, a, b)
    return kin, wre, model.geometry(a), jnp.stack(rms + [poor]), cov, stats


def best_restarts(results: IRLSResult, xp=np) -> np.ndarray:
    """(D,) index of the restart with the lowest finite robust loss per recording
    (``xp=jax.numpy`` inside a program, so a program that goes on with the chosen fit
    applies the same rule as the host).

    Each restart ends with its own IRLS weights, so its final ``J = sum w_i E_i`` is
    measured on its own yardstick: a restart that down-weights most of the data (a
    degenerate fit that explains a few samples) can have the lowest ``J``.  The common
    yardstick is the loss of the M-estimator that IRLS minimises, ``mean_i log(1 + E_i)``
    over every real sample (the Cauchy loss; the weights ``1 / (1 + E)`` are its IRLS
    weights), which ``IRLSResult.robust_loss`` carries.  Ties (equal to the last bit)
    go to the lower objective, then to the lower index.
    """
    loss = xp.asarray(results.robust_loss)
    values = xp.asarray(results.objective)
    loss = xp.where(xp.isfinite(loss), loss, xp.inf)
    values = xp.where(xp.isfinite(values), values, xp.inf)
    tied = loss == xp.min(loss, axis=-1, keepdims=True)
    return xp.argmin(xp.where(tied, values, xp.inf), axis=-1)


def chosen_restarts(tree, best, xp=np):
    """The leaves of a ``(D, R, ...)`` tree at each recording's restart ``best (D,)``."""
    rows = xp.arange(best.shape[0])
    return jax.tree_util.tree_map(lambda x: xp.asarray(x)[rows, best], tree)


def summary_static(config: FitConfig) -> tuple:
    """The static values :func:`summaries` takes after the model: ``(scales, method,
    IRLS exponent or None, uncertainty)``."""
    return config.scales, config.method, _robust_exponent(config), config.uncertainty


def chosen_summaries(model: ConstraintModel, config: FitConfig, batch: SampleBatch, chosen: IRLSResult) -> tuple:
    """``(K_error, W_error, geometry, quality (D, 4), covariances or None)`` (numpy, leading
    axis D) of one chosen fit per recording (``chosen``: :func:`chosen_restarts` of a
    call's results), see :func:`_summary`."""
    return programs.call_padded(programs.get(summaries, model, *summary_static(config)), chosen.params, batch,
                                chosen.weights)


def make_results(model: ConstraintModel, config: FitConfig, batch: SampleBatch, results: IRLSResult,
                 num_samples, summary: tuple | None = None) -> list[FitResult]:
    """Pick each recording's best restart and assemble :class:`FitResult` s (the paper's
    error terms and the geometry of all of them in one batched call).  ``summary``:
    :func:`chosen_summaries` of these results when the caller has computed it already
    (in a program of its own)."""
    best = best_restarts(results)
    chosen = chosen_restarts(results, best)
    if summary is None:
        summary = chosen_summaries(model, config, batch, chosen)
    kin, wre, geometry, quality, cov, stats = summary
    noise_rows = np.asarray(batch.noise)[:, 0]
    mask = np.asarray(batch.mask) > 0
    values = np.asarray(results.objective)
    out = []
    names = param_names(model)
    for d, n in enumerate(num_samples):
        geo_d = {k: v[d] for k, v in geometry.items()}
        cov_d = None if cov is None else jax.tree_util.tree_map(lambda x: np.asarray(x[d]), cov)
        out.append(FitResult(
            model=model.name, method=config.method.value, params=jax.tree_util.tree_map(lambda x: x[d], chosen.params),
            geometry=geo_d, objective=float(values[d, best[d]]),
            kinematic_error=float(kin[d]), wrench_error=float(wre[d]),
            weights=np.asarray(chosen.weights[d])[:n], restart_objectives=values[d],
            restart_losses=np.asarray(results.robust_loss)[d], status=int(chosen.status[d]), num_samples=int(n),
            noise=noise_report(noise_rows[d], config.scales),
            quality=dict(zip(("kinematic_rms", "force_rms", "moment_rms", "poor_fraction"),
                             (float(x) for x in quality[d]))),
            residual_noise=dict(zip(("force", "moment", "force_info", "moment_info"),
                                    residual_noise(np.asarray(stats[d])[mask[d]]))),
            residual_stats=np.asarray(stats[d])[:n],
            **_uncertainty_fields(model, names, geo_d, cov_d)))
    return out


def _uncertainty_fields(model: ConstraintModel, names, geometry: dict, cov: dict | None) -> dict:
    """A :class:`FitResult`'s ``uncertainty`` and ``covariance`` from one fit's
    covariances (:func:`cinfer_jax.fitting.uncertainty.laplace`, numpy; None: not computed)."""
    if cov is None:
        return {"uncertainty": {}, "covariance": {}}
    errors = standard_errors(model, geometry, cov["geometry"], cov["weak"])
    regions = unidentified_regions(model, geometry, cov["geometry"], errors["unidentified"])
    return {"uncertainty": errors,
            "covariance": {"param_names": names, "params": cov["params"], "geometry": regions,
                           "classical": cov["classical"], "s2": float(cov["s2"])}}


def with_uncertainty(model: ConstraintModel, config: FitConfig, batch: SampleBatch, fits) -> list[FitResult]:
    """``fits`` (of ``model`` under ``config``, one per recording of ``batch (D, N, ...)``)
    with their ``uncertainty`` and ``covariance`` at their own parameters: the summary
    program with the covariance (:func:`summaries`), no refit.

    Why: a caller that fitted without the uncertainty (a selection, which does not use
    it) and later needs it for the fits it keeps (segmentation's identification test)
    got it by fitting those recordings again, which cost more than the summary (figures:
    docs/performance.md)."""
    fits = list(fits)
    config = replace(config, uncertainty=True)
    size = int(batch.mask.shape[-1])
    params = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *[f.params for f in fits])
    weights = np.stack([np.pad(np.asarray(f.weights, float), (0, size - len(f.weights))) for f in fits])
    _, _, geometry, _, cov, _ = programs.call_padded(programs.get(summaries, model, *summary_static(config)),
                                                     params, batch, weights.astype(np.asarray(batch.mask).dtype))
    names = param_names(model)
    return [replace(f, **_uncertainty_fields(model, names, {k: v[d] for k, v in geometry.items()},
                                             jax.tree_util.tree_map(lambda x: x[d], cov)))
            for d, f in enumerate(fits)]


def noise_report(row, scales: ObjectiveScales) -> dict:
    """The JSON ``"noise"`` entry of a fit from its batch's noise row (7,)."""

    row = [float(x) for x in row[:len(noise_mod.COLUMNS)]]  # the batch's last column is no noise figure
    estimate = noise_mod.NoiseModel(*row, wrench=bool(row[2] > 0.0 or row[3] > 0.0))
    return noise_mod.report(estimate, adaptive=scales.adaptive, scales=scales)

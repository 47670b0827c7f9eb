"""Per-sample error metrics (paper Section VI-A), all samples at once.

Kinematic: the closest pose ``(r*, q*)`` on the fitted constraint is the paper's penalised
least squares, solved per sample (Levenberg-Marquardt from the measured pose; the loop
over steps outside, the per-sample step vmapped over every sample of every fit) on the
residuals

    [r* - r,  log(conj(q) (x) q*/|q*|),  sqrt(W) Phi(r*, q*),  sqrt(W) (q*^T q* - 1)]

with ``W = 1000``.  Squared distances make it a least-squares problem (the paper writes
the unsquared sum; the minimiser differs only by the small penalty leakage).  Then
``D_r = |r* - r|`` and ``D_q = angle(conj(q) (x) q*)``.

Wrench: with the per-sample multipliers of the virtual-work least squares and the
friction-resolved wrench ``(F_r, N_r)`` (as in the objective, so friction alone does not
count as error), ``E_F = |Phi_r^T lam + F_r| / |F|`` and
``E_N = |Phi_pi^T lam + N_r| / |N|``.

**Noise floor.**  A ratio of two noise-level vectors is meaningless (a relaxed grip
transmits almost no moment, so ``|N|`` is sensor noise and ``E_N`` would be ~1 for any
model).  Rule: a residual whose norm is below the floor (default 0.15 N and 0.015 N m,
three times the default synthetic sensor noise per axis) is indistinguishable from noise
and scores ``E = 0``; above it ``E = |residual| / |measured|``, which is finite because
the measured norm is then at least the floor.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.geometry import quat_angle, quat_conjugate, quat_log, quat_multiply, safe_norm, safe_normalize
from cinfer_jax.data.batch import stack_batches
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.data.noise import floored
from cinfer_jax.fitting.objectives import ObjectiveScales, effective_scales, sample_wrench_fit
from cinfer_jax.fitting.results import FitResult
from cinfer_jax.fitting.solvers import LevenbergMarquardt, run_lanes
from cinfer_jax.jit import programs
from cinfer_jax.models.base import ConstraintModel, get_model


@dataclass(frozen=True)
class MetricConfig:
    """penalty_weight: the paper's W.  closest_pose_iterations: LM steps per sample.
    force_floor (N), moment_floor (N m): residuals below these score zero (see above).
    scales: the objective scales whose friction rest gate and moment weighting the wrench
    metrics share with the fit.  adaptive: floors become ``max(floor, 2 x`` the
    recording's estimated force / moment noise ``)`` (:mod:`cinfer_jax.data.noise`; the
    estimate is an array in the batch, not part of the program)."""

    penalty_weight: float = 1000.0
    closest_pose_iterations: int = 15
    force_floor: float = 0.15
    moment_floor: float = 0.015
    scales: ObjectiveScales = field(default_factory=ObjectiveScales)
    adaptive: bool = True

    @classmethod
    def paper(cls) -> "MetricConfig":
        return cls(scales=ObjectiveScales.constant(), adaptive=False)


class SampleMetrics(NamedTuple):
    """Per-sample metrics (n,) each: D_r (m), D_q (rad), E_F, E_N (dimensionless), and
    the norms of the friction-resolved force and moment residuals ``|Phi_r^T lam + F_r|``
    (N) and ``|Phi_pi^T lam + N_r|`` (N m) that E_F and E_N are ratios of (the BIC
    selector's wrench likelihood, :func:`cinfer_jax.inference.selection.log_likelihoods`)."""

    d_r: np.ndarray
    d_q: np.ndarray
    e_f: np.ndarray
    e_n: np.ndarray
    f_res: np.ndarray | None = None
    n_res: np.ndarray | None = None


@programs.inline_calls
def _closest_pose_residual(model: ConstraintModel, penalty_weight: float, x, r, q_turned, alpha):
    """Residuals of the closest-pose problem for one sample; ``x = [r* (3), q* (4)]``,
    ``q_turned`` the measured quaternion and the accumulated rotation (one lane argument)."""
    q, turned = q_turned
    root_w = jnp.sqrt(penalty_weight)
    r_star, q_star = x[:3], x[3:]
    angle = quat_log(quat_multiply(quat_conjugate(q), safe_normalize(q_star)))
    return jnp.concatenate([r_star - r, angle, root_w * model.phi_at(r_star, q_star, alpha, turned),
                            root_w * (q_star @ q_star - 1.0)[None]])


def closest_poses(model: ConstraintModel, config: MetricConfig, alpha, position, quat, lanes=None, turned=None):
    """``(r*, q*)`` of many samples: Levenberg-Marquardt from the measured poses, the loop
    outside and the per-sample step vmapped inside (traceable).  ``turned``: the samples'
    accumulated rotations (:attr:`cinfer_jax.data.batch.SampleBatch.turned`; zeros if not given).

    ``lanes(f)`` maps a per-sample ``f(x, r, q, alpha)`` over the samples' axes; by default
    ``position (N, 3)``, ``quat (N, 4)`` share one ``alpha``.
    """
    lanes = lanes or (lambda f: jax.vmap(f, in_axes=(0, 0, 0, None)))
    solver = LevenbergMarquardt(maxiter=config.closest_pose_iterations)
    res = functools.partial(_closest_pose_residual, model, config.penalty_weight)
    x0 = jnp.concatenate([position, quat], axis=-1)
    turned = jnp.zeros_like(position) if turned is None else turned
    state = run_lanes(solver, res, x0, (position, (quat, turned), alpha), lanes)
    x = jnp.where(jnp.isfinite(state.cost)[..., None], state.x, x0)
    return x[..., :3], x[..., 3:] / jnp.linalg.norm(x[..., 3:], axis=-1, keepdims=True)


@programs.inline_calls
def _wrench_metrics(model, config, alpha, r, q, v, omega, force, moment, noise, turned):
    fit = sample_wrench_fit(model, alpha, r, q, v, omega, force, moment,
                            effective=effective_scales(config.scales, noise), turned=turned)
    res_f, res_n = safe_norm(fit.force_residual), safe_norm(fit.moment_residual)
    use = noise if config.adaptive else jnp.zeros_like(noise)
    force_floor = floored(config.force_floor, "force_floor", use[2])
    moment_floor = floored(config.moment_floor, "moment_floor", use[3])
    e_f = jnp.where(res_f > force_floor, res_f / jnp.maximum(safe_norm(force), force_floor), 0.0)
    e_n = jnp.where(res_n > moment_floor, res_n / jnp.maximum(safe_norm(moment), moment_floor), 0.0)
    return e_f, e_n, res_f, res_n


@programs.inline_calls
def pose_distances(r, q, r_star, q_star):
    """``(D_r, D_q)`` between measured and closest poses (any leading axes)."""
    d_r = safe_norm(r_star - r)
    d_q = quat_angle(quat_multiply(quat_conjugate(q), q_star))
    return d_r, d_q


def batch_metrics(model: ConstraintModel, config: MetricConfig, alpha, batch):
    """``(d_r, d_q, e_f, e_n, f_res, n_res)``, (D, N) each, of fits ``alpha (D, ...)`` over stacked
    (padded) batches ``(D, N, ...)`` (traceable)."""
    lanes = lambda f: jax.vmap(jax.vmap(f, in_axes=(0, 0, 0, None)), in_axes=(0, 0, 0, 0))  # noqa: E731
    r_star, q_star = closest_poses(model, config, alpha, batch.position, batch.quat, lanes, batch.turned)
    d_r, d_q = jax.vmap(jax.vmap(pose_distances))(batch.position, batch.quat, r_star, q_star)
    per_sample = functools.partial(_wrench_metrics, model, config)
    e_f, e_n, f_res, n_res = jax.vmap(jax.vmap(per_sample, in_axes=(None, 0, 0, 0, 0, 0, 0, 0, 0)))(
        alpha, batch.smooth_position, batch.smooth_quat, batch.velocity, batch.angular_velocity, batch.force,
        batch.moment, batch.noise, batch.turned)  # the wrench's regressors at the smoothed poses, as the objective
    return d_r, d_q, e_f, e_n, f_res, n_res


def sample_metrics(demo: Demonstration, fit: FitResult | str, params: dict | None = None,
                   config: MetricConfig | None = None) -> SampleMetrics:
    """Metrics of every sample of ``demo`` against a fit (or a model name and its params)."""
    if isinstance(fit, FitResult):
        return sample_metrics_many([demo], [fit], config)[0]
    return _metrics_of(get_model(fit), [demo], [params], config)[0]


def sample_metrics_many(demos, fits, config: MetricConfig | None = None) -> list[SampleMetrics]:
    """:func:`sample_metrics` of many demonstrations (each with its own fit of one model)
    in one call, padded to a common size: one compiled program per model instead of
    one per segment length (what made a warm ``cinfer infer`` slow)."""
    fits = list(fits)
    return _metrics_of(get_model(fits[0].model), demos, [f.params for f in fits], config)


def _metrics_of(model, demos, params, config) -> list[SampleMetrics]:
    demos = list(demos)
    alpha = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *params)
    out = programs.call_padded(programs.get(_constrained_metrics, model, config or MetricConfig()), alpha,
                               stack_batches(demos))
    return [SampleMetrics(*(np.asarray(x)[i, : len(d)] for x in out)) for i, d in enumerate(demos)]


@programs.one_shot
def _constrained_metrics(model, config, alpha, batch):
    return batch_metrics(model, config, jax.vmap(model.constrain)(alpha), batch)

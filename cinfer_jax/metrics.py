"""Per-sample error metrics (paper Section VI-A), all samples at once.

Kinematic: the closest pose ``(r*, q*)`` on the fitted constraint is the paper's penalised
least squares, solved per sample (vmapped, jitted, Levenberg-Marquardt from the measured
pose) on the residuals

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
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.data import Demonstration
from cinfer_jax.fitting import FitResult, batch_from_demo, stack_batches
from cinfer_jax.geometry import quat_angle, quat_conjugate, quat_log, quat_multiply, safe_norm, safe_normalize
from cinfer_jax.models.base import ConstraintModel, get_model
from cinfer_jax.objectives import sample_wrench_fit
from cinfer_jax.solvers import LevenbergMarquardt


@dataclass(frozen=True)
class MetricConfig:
    """penalty_weight: the paper's W.  closest_pose_iterations: LM steps per sample.
    force_floor (N), moment_floor (N m): residuals below these score zero (see above)."""

    penalty_weight: float = 1000.0
    closest_pose_iterations: int = 15
    force_floor: float = 0.15
    moment_floor: float = 0.015


class SampleMetrics(NamedTuple):
    """Per-sample metrics (n,) each: D_r (m), D_q (rad), E_F, E_N (dimensionless)."""

    d_r: np.ndarray
    d_q: np.ndarray
    e_f: np.ndarray
    e_n: np.ndarray


def closest_pose(model: ConstraintModel, alpha, r, q, config: MetricConfig):
    """``(r*, q*)`` for one sample (traceable)."""
    root_w = jnp.sqrt(config.penalty_weight)

    def residual(x, r, q, alpha):
        angle = quat_log(quat_multiply(quat_conjugate(q), safe_normalize(x["q"])))
        return jnp.concatenate([x["r"] - r, angle, root_w * model.phi(x["r"], x["q"], alpha),
                                root_w * (x["q"] @ x["q"] - 1.0)[None]])

    def cost(x, *args):
        res = residual(x, *args)
        return res @ res

    solver = LevenbergMarquardt(maxiter=config.closest_pose_iterations)
    out = solver.minimize(cost, residual, {"r": r, "q": q}, r, q, alpha)
    return out.params["r"], safe_normalize(out.params["q"])


def _sample_metrics(model, config, alpha, r, q, v, omega, force, moment):
    r_star, q_star = closest_pose(model, alpha, r, q, config)
    d_r = safe_norm(r_star - r)
    d_q = quat_angle(quat_multiply(quat_conjugate(q), q_star))
    fit = sample_wrench_fit(model, alpha, r, q, v, omega, force, moment)
    res_f, res_n = safe_norm(fit.force_residual), safe_norm(fit.moment_residual)
    e_f = jnp.where(res_f > config.force_floor, res_f / jnp.maximum(safe_norm(force), config.force_floor), 0.0)
    e_n = jnp.where(res_n > config.moment_floor, res_n / jnp.maximum(safe_norm(moment), config.moment_floor), 0.0)
    return d_r, d_q, e_f, e_n


def _batch_metrics(model, config, alpha, batch):
    """``(d_r, d_q, e_f, e_n)``, (N,) each, of one fit over one (padded) batch."""
    return jax.vmap(functools.partial(_sample_metrics, model, config), in_axes=(None, 0, 0, 0, 0, 0, 0))(
        alpha, batch.position, batch.quat, batch.velocity, batch.angular_velocity, batch.force, batch.moment)


@functools.lru_cache(maxsize=None)
def metrics_program(model: ConstraintModel, config: MetricConfig):
    """Jitted ``(alpha, batch) -> (d_r, d_q, e_f, e_n)`` over all (padded) samples."""
    return jax.jit(functools.partial(_batch_metrics, model, config))


def sample_metrics(demo: Demonstration, fit: FitResult | str, params: dict | None = None,
                   config: MetricConfig | None = None) -> SampleMetrics:
    """Metrics of every sample of ``demo`` against a fit (or a model name and its params)."""
    model = get_model(fit.model if isinstance(fit, FitResult) else fit)
    alpha = jax.tree_util.tree_map(jnp.asarray, fit.params if isinstance(fit, FitResult) else params)
    alpha = model.constrain(alpha)
    batch = batch_from_demo(demo)
    out = metrics_program(model, config or MetricConfig())(alpha, batch)
    return SampleMetrics(*(np.asarray(x)[: len(demo)] for x in out))


@functools.lru_cache(maxsize=None)
def metrics_many_program(model: ConstraintModel, config: MetricConfig):
    """Jitted ``(alpha (D, ...), batches (D, N, ...)) -> (d_r, d_q, e_f, e_n) (D, N)``."""
    return jax.jit(jax.vmap(functools.partial(_batch_metrics, model, config)))


def sample_metrics_many(demos, fits, config: MetricConfig | None = None) -> list[SampleMetrics]:
    """:func:`sample_metrics` of many demonstrations (each with its own fit of one model)
    in one call, padded to a common size: one compiled program per model instead of
    one per segment length (what made a warm ``cinfer infer`` slow)."""
    demos, fits = list(demos), list(fits)
    model = get_model(fits[0].model)
    alpha = jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *[f.params for f in fits])
    alpha = jax.vmap(model.constrain)(alpha)
    out = metrics_many_program(model, config or MetricConfig())(alpha, stack_batches(demos))
    return [SampleMetrics(*(np.asarray(x)[i, : len(d)] for x in out)) for i, d in enumerate(demos)]

"""Robust fitting: IRLS (paper Algorithm 1) around BFGS, all restarts in one jitted call.

Structure (each level written for one item, ``vmap`` applied outside):

* :func:`irls` fits one initial guess: ``w <- w / sum(w)``; minimise ``J = sum w_i E_i``
  (Levenberg-Marquardt by default, jaxopt BFGS on request) warm-started from the previous
  solution; ``E_i`` per-sample errors; ``w_i <- 1 / (1 + E_i^a)``; repeated
  ``irls_iterations`` times (see :class:`FitConfig` for ``a``).
* :func:`fit_program` builds, once per ``(model, config)``, a jitted program that draws
  the initial guesses (restart 0 the model's data-driven ``guess`` if it has one, the
  rest random) and runs :func:`irls` on all of them under ``vmap``.  The data are
  arguments, never closed over, and padded to a few bucket sizes, so one compiled
  program serves every recording of a similar length.
* :func:`fit` is the user entry point: Demonstration in, :class:`FitResult` out, the best
  restart chosen by final objective.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax import solvers
from cinfer_jax.data import Demonstration
from cinfer_jax.models.base import ConstraintModel, DataStats, get_model
from cinfer_jax.objectives import (
    ObjectiveScales, SampleBatch, check_method, combined_errors, objective, paper_errors, residuals)


class FitError(ValueError):
    """A fit that cannot be attempted (too few samples, bad options), with a one-line reason."""


@dataclass(frozen=True)
class FitConfig:
    """Everything that shapes the compiled fitting program (hashable; one program each).

    method: ``"wrench"`` (kinematic + wrench, the paper's method) or ``"kinematic"``.
    restarts: initial guesses fitted in parallel (restart 0 is data-driven).
    irls_iterations: Algorithm 1's N (1 = plain weighted least squares).
    irls_exponent: ``a`` in the reweighting ``w = 1 / (1 + E^a)``.  The paper uses 0.1 on
        its error in SI units; our ``E`` is the squared, noise-normalised error, for which
        ``a = 1`` is exactly the IRLS weight of the Cauchy M-estimator.  Measured on the
        chess-style test (30 % free-space samples in a planar-relaxed segment): with
        ``a = 0.1`` ten iterations left the plane 34 mm off (no better than one), with
        ``a = 1`` 0.3 mm and 0.02 deg.  ``a = 0.1`` remains available.
    solver: a minimiser from :mod:`cinfer_jax.solvers` (default Levenberg-Marquardt;
        ``solvers.BFGS()`` is the paper's BFGS).
    scales: objective noise scales, see :mod:`cinfer_jax.objectives`.
    """

    method: str = "wrench"
    restarts: int = 8
    irls_iterations: int = 10
    irls_exponent: float = 1.0
    solver: object = field(default_factory=solvers.LevenbergMarquardt)
    scales: ObjectiveScales = field(default_factory=ObjectiveScales)

    def __post_init__(self):
        check_method(self.method)
        if self.restarts < 1:
            raise FitError(f"restarts must be at least 1, got {self.restarts}")
        if self.irls_iterations < 1:
            raise FitError(f"irls_iterations must be at least 1, got {self.irls_iterations}")


# -- data --------------------------------------------------------------------------------

def bucket_size(n: int) -> int:
    """Padded length for n samples: the next of 16, 24, 32, 48, 64, ... (powers of two
    and 1.5 times them), so sweeps over n compile a handful of programs, not one per n,
    and waste at most a third."""
    size = 16
    while size < n:
        size = size * 3 // 2 if (size & (size - 1)) == 0 else (size // 3) * 4
    return size


def batch_from_demo(demo: Demonstration, pad_to: int | None = None) -> SampleBatch:
    """Arrays of a demonstration, padded (by repeating the last sample, mask 0)."""
    n = len(demo)
    size = bucket_size(n) if pad_to is None else pad_to
    if size < n:
        raise FitError(f"pad_to={size} is smaller than the {n} samples")
    idx = np.minimum(np.arange(size), n - 1)
    mask = (np.arange(size) < n).astype(float)
    return SampleBatch(*(jnp.asarray(a[idx]) for a in (demo.position, demo.quat, demo.velocity,
                                                       demo.angular_velocity, demo.force, demo.moment)),
                       mask=jnp.asarray(mask))


def data_stats(batch: SampleBatch, use_wrench: bool) -> DataStats:
    """Weighted summary of the batch for initial guesses (traceable)."""
    m = batch.mask
    total = jnp.maximum(jnp.sum(m), 1.0)
    centroid = (m @ batch.position) / total
    rel = batch.position - centroid
    cov = (rel * m[:, None]).T @ rel / total
    _, axes = jnp.linalg.eigh(cov + 1e-18 * jnp.eye(3))
    scale = jnp.maximum(jnp.sqrt(jnp.trace(cov)), 1e-2)
    first = jnp.argmax(m)
    if use_wrench:
        fcov = (batch.force * m[:, None]).T @ batch.force / total
        _, faxes = jnp.linalg.eigh(fcov + 1e-18 * jnp.eye(3))
        force_axis = faxes[:, 2]
        force_axis = jnp.where(force_axis @ (m @ batch.force) < 0.0, -force_axis, force_axis)
    else:
        force_axis = jnp.zeros(3)
    # Kasa circle fit in the plane of the two largest axes: x^2 + y^2 = 2 a x + 2 b y + c.
    xy = rel @ axes[:, 1:]
    design = jnp.concatenate([2.0 * xy, jnp.ones((xy.shape[0], 1))], axis=1)
    rhs = jnp.sum(xy * xy, axis=1)
    gram = (design * m[:, None]).T @ design
    coef = jnp.linalg.solve(gram + 1e-12 * jnp.trace(gram) * jnp.eye(3), (design * m[:, None]).T @ rhs)
    circle_center = centroid + axes[:, 1:] @ coef[:2]
    circle_radius = jnp.sqrt(jnp.maximum(coef[2] + coef[:2] @ coef[:2], 0.0))
    return DataStats(centroid, scale, axes, batch.quat[first], batch.position[first], force_axis,
                     circle_center, circle_radius)


# -- IRLS for one initial guess ------------------------------------------------------------

class IRLSResult(NamedTuple):
    params: dict  # constrained parameters
    objective: jnp.ndarray  # () final J with the last weights
    weights: jnp.ndarray  # (N,) normalised weights of the last BFGS fit
    status: jnp.ndarray  # () int32 solver status of the last BFGS fit
    num_steps: jnp.ndarray  # () BFGS iterations, summed over IRLS iterations


def irls(model: ConstraintModel, config: FitConfig, alpha0: dict, batch: SampleBatch) -> IRLSResult:
    """Algorithm 1 for one initial guess (traceable; vmap it over guesses)."""
    fun = functools.partial(objective, model=model, method=config.method, scales=config.scales)
    residual_fun = functools.partial(residuals, model=model, method=config.method, scales=config.scales)

    def step(_, carry):
        alpha, weights, _, _, steps = carry
        weights = weights / jnp.maximum(jnp.sum(weights), 1e-300)  # Normalisation
        result = config.solver.minimize(fun, residual_fun, alpha, batch, weights)  # BFGS / LM minimisation
        alpha = model.constrain(result.params)
        errors = combined_errors(model, config.method, alpha, batch, config.scales)  # fit errors
        new_weights = batch.mask / (1.0 + jnp.maximum(errors, 0.0) ** config.irls_exponent)  # Regularisation
        return alpha, new_weights, (result.value, weights), result.status, steps + result.num_steps

    init = (model.constrain(alpha0), batch.mask, (jnp.asarray(jnp.inf), batch.mask), jnp.int32(0), jnp.int32(0))
    alpha, _, (value, weights), status, steps = jax.lax.fori_loop(0, config.irls_iterations, step, init)
    return IRLSResult(alpha, value, weights, status, steps)


def initial_guesses(model: ConstraintModel, key: jax.Array, stats: DataStats, restarts: int) -> dict:
    """(restarts, ...) stacked initial guesses: the data-driven guess first (if any)."""
    keys = jax.random.split(key, restarts)
    guesses = jax.vmap(model.random_init, in_axes=(0, None))(keys, stats)
    if model.guess is not None:
        first = model.guess(stats)
        guesses = jax.tree_util.tree_map(lambda g, f: g.at[0].set(f), guesses, first)
    return guesses


def _restarts_from_key(model: ConstraintModel, config: FitConfig, key, batch) -> IRLSResult:
    """All restarts for one batch: initial guesses from the data, IRLS on each (vmapped)."""
    stats = data_stats(batch, use_wrench=config.method == "wrench")
    guesses = initial_guesses(model, key, stats, config.restarts)
    return jax.vmap(lambda g: irls(model, config, g, batch))(guesses)


@functools.lru_cache(maxsize=None)
def fit_program(model: ConstraintModel, config: FitConfig):
    """Jitted ``(key, batch) -> IRLSResult`` stacked over restarts; built once per pair."""
    return jax.jit(functools.partial(_restarts_from_key, model, config))


@functools.lru_cache(maxsize=None)
def fit_many_program(model: ConstraintModel, config: FitConfig, devices: tuple = ()):
    """Jitted ``(keys (D,), batches (D, N, ...)) -> IRLSResult (D, restarts, ...)``: many
    recordings (segments, windows) times restarts in one call.

    With ``devices`` (two or more), the recording axis is split across them with
    ``shard_map``: each device fits its own recordings and nothing is communicated
    (letting the partitioner shard the vmapped program instead was 2-3x slower on CPU).
    ``D`` must then be a multiple of the device count.
    """
    batched = jax.vmap(functools.partial(_restarts_from_key, model, config))
    if len(devices) < 2:
        return jax.jit(batched)
    mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
    spec = jax.sharding.PartitionSpec("batch")
    # check_vma=False: the solvers start loop carries from constants (unvarying across
    # devices); every lane is independent, so there is nothing for the check to protect.
    return jax.jit(jax.shard_map(batched, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False))


@functools.lru_cache(maxsize=None)
def restarts_program(model: ConstraintModel, config: FitConfig):
    """Jitted ``(guesses, batch) -> IRLSResult`` for given stacked initial guesses."""
    return jax.jit(jax.vmap(lambda g, b: irls(model, config, g, b), in_axes=(0, None)))


@functools.lru_cache(maxsize=None)
def single_program(model: ConstraintModel, config: FitConfig):
    """Jitted ``(guess, batch) -> IRLSResult`` for one initial guess (no vmap)."""
    return jax.jit(lambda g, b: irls(model, config, g, b))


def release_programs() -> None:
    """Drop every compiled program this package and JAX hold in memory.

    Each compiled XLA:CPU executable keeps its machine code mapped; a paper-size sweep
    (8 models x 2 methods x 7 paddings, plus metrics) kept ~200 alive and LLVM failed
    with "Cannot allocate memory" (the process hit the kernel's map-count limit, with
    RAM to spare).  Long runs call this between models; with the persistent compilation
    cache on, programs needed again load from disk instead of recompiling.
    """
    for program in (fit_program, fit_many_program, restarts_program, single_program, _terms_program):
        program.cache_clear()
    from cinfer_jax import metrics, sweep  # noqa: PLC0415  (they import this module)

    metrics.metrics_program.cache_clear()
    metrics.metrics_many_program.cache_clear()
    sweep.fit_error_program.cache_clear()
    jax.clear_caches()


# -- results -------------------------------------------------------------------------------

def _to_numpy(tree):
    return jax.tree_util.tree_map(lambda x: np.asarray(x), tree)


def _jsonable(tree):
    return jax.tree_util.tree_map(lambda x: np.asarray(x).tolist(), tree)


@dataclass(frozen=True)
class FitResult:
    """A fitted constraint.

    model, method: what was fitted and how.
    params: the constrained parameters (unit vectors unit, ``s . t = 0``), numpy arrays.
    geometry: interpretable world-frame geometry (see each model's docstring).
    objective: final ``J = sum_i w_i E_i`` (dimensionless, see :mod:`cinfer_jax.objectives`).
    kinematic_error, wrench_error: the paper's ``K_error`` (m^2) and ``W_error`` (N^2)
        with the final weights (``wrench_error`` is also reported for kinematic fits).
    weights: (n,) final normalised IRLS weights of the samples.
    restart_objectives: (restarts,) final objective of every restart.
    status: solver status of the chosen restart (see :mod:`cinfer_jax.solvers`).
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

    @property
    def status_name(self) -> str:
        return solvers.STATUS_NAMES.get(self.status, str(self.status))

    def to_dict(self) -> dict:
        """JSON-ready ``{"model", "method", "objective", "params", "geometry", ...}``."""
        return {"model": self.model, "method": self.method, "objective": float(self.objective),
                "params": _jsonable(self.params), "geometry": _jsonable(self.geometry),
                "kinematic_error": self.kinematic_error, "wrench_error": self.wrench_error,
                "status": self.status_name, "num_samples": self.num_samples,
                "restart_objectives": [float(x) for x in self.restart_objectives]}


@functools.lru_cache(maxsize=None)
def _terms_program(model: ConstraintModel, scales: ObjectiveScales):
    return jax.jit(lambda alpha, batch, weights: paper_errors(model, "wrench", alpha, batch, weights, scales))


def make_result(model: ConstraintModel, config: FitConfig, batch: SampleBatch, results: IRLSResult,
                num_samples: int) -> FitResult:
    """Pick the best restart and assemble a :class:`FitResult`."""
    values = np.asarray(results.objective)
    finite = np.isfinite(values)
    best = int(np.argmin(np.where(finite, values, np.inf))) if finite.any() else 0
    chosen = jax.tree_util.tree_map(lambda x: x[best], results)
    kin, wre = _terms_program(model, config.scales)(chosen.params, batch, chosen.weights)
    params = _to_numpy(chosen.params)
    return FitResult(
        model=model.name, method=config.method, params=params,
        geometry=_to_numpy(model.geometry(chosen.params)), objective=float(values[best]),
        kinematic_error=float(kin), wrench_error=float(wre),
        weights=np.asarray(chosen.weights)[:num_samples], restart_objectives=values,
        status=int(chosen.status), num_samples=num_samples)


def check_fittable(demo: Demonstration, model: ConstraintModel) -> None:
    if not isinstance(demo, Demonstration):
        raise FitError(f"expected a Demonstration, got {type(demo).__name__}")
    if len(demo) < model.min_samples:
        raise FitError(f"too few samples to fit {model.name}: {len(demo)} (need at least {model.min_samples})")


def fit(demo: Demonstration, model: str | ConstraintModel = "planar", method: str = "wrench", *,
        restarts: int = 8, irls_iterations: int = 10, seed: int = 0, config: FitConfig | None = None) -> FitResult:
    """Fit one constraint model to a demonstration.

    ``config`` overrides ``method``, ``restarts`` and ``irls_iterations`` when given.
    Raises :class:`FitError` (too few samples, bad options) or
    :class:`~cinfer_jax.models.UnknownModelError`.
    """
    model = get_model(model)
    config = config or FitConfig(method=check_method(method), restarts=restarts, irls_iterations=irls_iterations)
    check_fittable(demo, model)
    batch = batch_from_demo(demo)
    results = fit_program(model, config)(jax.random.PRNGKey(seed), batch)
    return make_result(model, config, batch, results, len(demo))


def stack_batches(demos, pad_to: int | None = None) -> SampleBatch:
    """Demonstrations padded to one common size and stacked: (D, N, ...)."""
    size = pad_to or bucket_size(max(len(d) for d in demos))
    batches = [batch_from_demo(d, pad_to=size) for d in demos]
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *batches)


# Lanes (recordings x restarts) times padded samples per compiled call.  Bounds the
# working memory of one call: XLA's temporary buffers measured (benchmarks/
# fitting_speed.py, planar-relaxed wrench fits at N = 240) at about 0.33 kB per
# lane-sample, so one chunk of 2**17 is ~42 MB, while an unchunked call grows linearly
# (169 MB for 256 windows x 8 restarts).
DEFAULT_MAX_LANE_SAMPLES = 2**17


def run_many(model: ConstraintModel, config: FitConfig, keys: jax.Array, batch: SampleBatch, *,
             max_lane_samples: int = DEFAULT_MAX_LANE_SAMPLES, devices=None) -> IRLSResult:
    """``keys (D,)``, ``batch (D, N, ...)`` -> :class:`IRLSResult` ``(D, restarts, ...)``.

    The batched fast path.  Recordings are fitted in chunks of a fixed size (the last
    padded by repeating recording 0), so memory stays bounded as ``D x restarts`` grows
    and every chunk reuses one compiled program.  With several devices (GPUs, or CPU
    host devices forced by ``XLA_FLAGS=--xla_force_host_platform_device_count=k``) each
    chunk's recording axis is sharded across them; lanes are independent, so the
    result does not depend on the device count.
    """
    devices = list(jax.devices()) if devices is None else list(devices)
    total = int(keys.shape[0])
    samples = int(batch.mask.shape[-1])
    chunk = max(1, max_lane_samples // (samples * config.restarts))
    chunk = min(chunk, total)
    chunk = -(-chunk // len(devices)) * len(devices)  # a multiple of the device count
    program = fit_many_program(model, config, tuple(devices) if len(devices) > 1 else ())
    pieces = []
    for start in range(0, total, chunk):
        idx = np.arange(start, start + chunk)
        idx = np.where(idx < total, idx, 0)
        out = program(keys[idx], jax.tree_util.tree_map(lambda x: x[idx], batch))
        pieces.append(jax.tree_util.tree_map(lambda x: np.asarray(x)[: min(chunk, total - start)], out))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *pieces)


def fit_many(demos, model: str | ConstraintModel, config: FitConfig | None = None, *, seed: int = 0,
             pad_to: int | None = None, max_lane_samples: int = DEFAULT_MAX_LANE_SAMPLES) -> list[FitResult]:
    """Fit one model to many demonstrations (segments of a recording, windows of a sweep)
    in batched jitted calls of demonstrations x restarts lanes (see :func:`run_many`).

    ``pad_to`` fixes the padded length (default: the bucket of the longest), e.g. to
    share one compiled program across a sweep's sample counts.
    """
    model = get_model(model)
    config = config or FitConfig()
    demos = list(demos)
    for demo in demos:
        check_fittable(demo, model)
    batch = stack_batches(demos, pad_to)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(demos))
    results = run_many(model, config, keys, batch, max_lane_samples=max_lane_samples)
    return [make_result(model, config, jax.tree_util.tree_map(lambda x: x[i], batch),
                        jax.tree_util.tree_map(lambda x: x[i], results), len(d)) for i, d in enumerate(demos)]

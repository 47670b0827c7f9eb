"""Robust fitting: IRLS (paper Algorithm 1) around a least-squares solver, every
recording and restart of a call in one jitted program.

Structure: **loops outside, vmap inside.**  All the fits of a call are *lanes* of one
flat layout ``(recordings D, restarts R)``; each loop (IRLS iterations, solver steps)
runs once over all lanes and its body is a ``vmap`` of a loop-free step written for one
lane.  So each body is traced once (a loop traced under ``vmap`` is re-traced by the
loop batching rule at every ``vmap`` level, which was most of a select's time; figures:
benchmarks/README.md, cinfer_jax.fitting.api), the carries are batched from the start,
and the solver loop ends as soon as every lane has converged.

* :func:`irls_lanes` is Algorithm 1 over lanes: ``w <- w / sum(w)``; minimise
  ``J = sum w_i E_i`` (Levenberg-Marquardt by default) warm-started from the previous
  solution; ``E_i`` per-sample errors; ``w_i <- 1 / (1 + E_i^a)``; repeated
  ``irls_iterations`` times (see :class:`FitConfig` for ``a``).
* :func:`fit_lanes` draws the initial guesses (restart 0 the model's data-driven
  ``guess`` if it has one, the rest random) and runs IRLS.  On long recordings the
  restarts are **explored on a subsample** (``explore_samples`` evenly spread samples)
  and only the ``polish`` best by a common robust loss are refitted on all samples;
  recordings that fit in the subsample run every restart on every sample.  Both phases
  run in one IRLS loop (:func:`explore_and_polish_lanes`): a polished fit's samples are
  cut into explore-sized pieces, one lane each, whose normal equations the solver sums.
* :func:`fit` is the user entry point: Demonstration in, :class:`FitResult` out, the best
  restart chosen by the common robust loss (:func:`best_restarts`); what a result
  reports of it (errors, geometry, covariance) comes from a second, loop-free program
  of the chosen fits only (:func:`chosen_summaries`), compiled for compile speed
  (:func:`cinfer_jax.jit.programs.one_shot`).  Programs come from :mod:`cinfer_jax.jit.programs`
  (one per model and config; ``jax.jit`` keeps one executable per padded size).
"""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np

from cinfer_jax.data import noise as noise_mod
from cinfer_jax.data.batch import SampleBatch, stack_batches, take
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.data.noise import has_wrench, refine_wrench_noise
from cinfer_jax.fitting.assembly import fit_many_program
from cinfer_jax.fitting.config import FitConfig, FitError, configured
from cinfer_jax.fitting.irls import IRLSResult
from cinfer_jax.fitting.objectives import Method, ObjectiveScales
from cinfer_jax.fitting.results import FitResult, make_results
from cinfer_jax.jit import programs
from cinfer_jax.models.base import ConstraintModel, get_model


def seed_key(seed: int) -> np.ndarray:
    """``jax.random.PRNGKey(seed)`` built on the host (an eager JAX call would compile)."""
    seed = int(seed)
    return np.array([(seed >> 32) & 0xFFFFFFFF, seed & 0xFFFFFFFF], dtype=np.uint32)


def check_fittable(demo: Demonstration, model: ConstraintModel) -> None:
    if not isinstance(demo, Demonstration):
        raise FitError(f"expected a Demonstration, got {type(demo).__name__}")
    if len(demo) < model.min_samples:
        raise FitError(f"too few samples to fit {model.name}: {len(demo)} (need at least {model.min_samples})")


def _pose_only(config: FitConfig, demos) -> FitConfig:
    """Kinematic fits for recordings that carry no wrench (all-zero force and moment)."""

    if config.method.uses_wrench and demos and not any(has_wrench(d) for d in demos):
        return replace(config, method=Method.KINEMATIC)
    return config


def fit(demo: Demonstration, model: str | ConstraintModel = "planar", method: str | None = None, *,
        seed: int = 0, config: FitConfig | None = None, **overrides) -> FitResult:
    """Fit one constraint model to a demonstration.

    Arguments:
        demo: the recording.
        model: a registered model's name (or the model).
        method: ``"wrench"`` or ``"kinematic"``; ``None``: the config's (default wrench).
        seed: the random restarts' seed.
        config: a :class:`FitConfig` (``None``: the defaults, which live there only).
        overrides: fields of the config to change, e.g. ``restarts=4, irls_iterations=5``.

    Returns a :class:`FitResult`.  Raises :class:`FitError` (too few samples, bad or
    unknown options) or :class:`~cinfer_jax.models.UnknownModelError`.
    """
    config = configured(config, method=method, **overrides)
    model = get_model(model)
    check_fittable(demo, model)
    config = _pose_only(config, [demo])
    program = fit_many_program(model, config)
    for attempt in range(2):  # the second pass only when the fit changed the wrench noise (see fit_many)
        batch = stack_batches([demo])
        out = make_results(model, config, batch, program(seed_key(seed)[None], batch), [len(demo)])[0]
        if attempt or not config.scales.adaptive:
            break
        (demo,), changed = refine_wrench_noise([demo], [[out.residual_noise]])
        if not changed:
            break
    return with_noise([out], [demo], config.scales)[0]


# Lanes (recordings x restarts) times padded samples per compiled call on CPU.  It
# bounds the working memory of one call (XLA's temporary buffers grow linearly with the
# lane-samples of an unchunked call), and it sets how many lanes wait for the slowest:
# a call's solver loop runs until its last lane has converged, so every lane of a chunk
# pays for that one's steps.  2**15 against the earlier 2**17: a select over the 80
# pieces of the long outside recording in 40-44 s instead of 55-58 s, the same fits
# (figures: benchmarks/README.md, cinfer_jax.fitting.api).
DEFAULT_MAX_LANE_SAMPLES = 2**15
# On accelerators, which run many more lanes side by side, the earlier bound (not
# measured there since).
ACCELERATOR_MAX_LANE_SAMPLES = 2**17


def default_max_lane_samples(devices=None) -> int:
    """The lane-sample bound of a call on ``devices`` (default: JAX's): CPU or not."""
    devices = list(jax.devices()) if devices is None else list(devices)
    cpu = all(d.platform == "cpu" for d in devices)
    return DEFAULT_MAX_LANE_SAMPLES if cpu else ACCELERATOR_MAX_LANE_SAMPLES


def run_many(model: ConstraintModel, config: FitConfig, keys: jax.Array, batch: SampleBatch, *,
             max_lane_samples: int | None = None, devices=None, guesses: dict | None = None) -> IRLSResult:
    """``keys (D,)``, ``batch (D, N, ...)`` -> :class:`IRLSResult` ``(D, R', ...)`` (see
    :func:`fit_lanes` for ``R'``).

    The batched fast path.  Recordings are fitted in chunks of one size (the fewest that
    the lane-sample bound allows, padded to a recording count of
    :func:`cinfer_jax.jit.programs.count_bucket` by repeating recording 0), so memory
    stays bounded as ``D x restarts`` grows and every chunk reuses one compiled program.  With several devices (GPUs, or CPU
    host devices forced by ``XLA_FLAGS=--xla_force_host_platform_device_count=k``) each
    chunk's recording axis is sharded across them; lanes are independent, so the
    result does not depend on the device count.  ``guesses``: the raw initial guesses
    ``(D, restarts, ...)`` (:func:`starts_lanes` of these keys and batch) when the caller
    has computed them already.
    """
    devices = list(jax.devices()) if devices is None else list(devices)
    max_lane_samples = max_lane_samples or default_max_lane_samples(devices)
    total = int(keys.shape[0])
    samples = int(batch.mask.shape[-1])
    largest = max(1, max_lane_samples // (samples * config.restarts))
    # As few chunks as the bound allows, each of a padded recording count
    # (programs.count_bucket): few counts, few executables, and little padding.
    chunk = min(largest, programs.count_bucket(-(-total // -(-total // largest))))
    chunk = -(-chunk // len(devices)) * len(devices)  # a multiple of the device count
    program = fit_many_program(model, config, tuple(devices) if len(devices) > 1 else ())
    pieces = []
    for start in range(0, total, chunk):
        idx = np.arange(start, start + chunk)
        idx = np.where(idx < total, idx, 0)
        part = take(batch, idx)
        out = program(keys[idx], part) if guesses is None else program.from_guesses(take(guesses, idx), part)
        pieces.append(jax.tree_util.tree_map(lambda x: np.asarray(x)[: min(chunk, total - start)], out))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *pieces)


def fit_many(demos, model: str | ConstraintModel, config: FitConfig | None = None, *, seed: int = 0,
             pad_to: int | None = None, max_lane_samples: int | None = None) -> list[FitResult]:
    """Fit one model to many demonstrations (segments of a recording, windows of a sweep)
    in batched jitted calls of demonstrations x restarts lanes (see :func:`run_many`).

    ``pad_to`` fixes the padded length (default: the bucket of the longest), e.g. to
    share one compiled program across a sweep's sample counts.
    """
    demos = list(demos)
    for attempt in range(2):
        model, config, batch, keys = prepare_many(demos, model, config, seed=seed, pad_to=pad_to)
        results = run_many(model, config, keys, batch, max_lane_samples=max_lane_samples)
        out = make_results(model, config, batch, results, [len(d) for d in demos])
        # The wrench noise is what the fit leaves unexplained (cinfer_jax.data.noise): a
        # recording whose fits change the scales the objective uses is fitted again under
        # them (the same program: the noise is an array in the batch).
        if attempt or not config.scales.adaptive:
            break
        demos, changed = refine_wrench_noise(demos, [[f.residual_noise] for f in out])
        if not changed:
            break
    return with_noise(out, demos, config.scales)


def with_noise(fits: list[FitResult], demos, scales: ObjectiveScales) -> list[FitResult]:
    """The fits with their ``noise`` entry from the recordings' noise models (each
    figure with its source, :mod:`cinfer_jax.data.noise`); the scales in it are those the fits
    used (a refit follows any change of them)."""

    return [replace(f, noise=noise_mod.report(d.noise, adaptive=scales.adaptive, scales=scales), noise_model=d.noise)
            for f, d in zip(fits, demos)]


def prepare_many(demos, model: str | ConstraintModel, config: FitConfig | None = None, *, seed: int = 0,
                 pad_to: int | None = None):
    """``(model, config, batch, keys)`` of :func:`fit_many`: checked recordings, the
    pose-only switch, one padded batch and one key per recording."""
    model = get_model(model)
    config = config or FitConfig()
    demos = list(demos)
    for demo in demos:
        check_fittable(demo, model)
    config = _pose_only(config, demos)
    batch = stack_batches(demos, pad_to)
    return model, config, batch, recording_keys(seed, len(demos))


def recording_keys(seed, count: int) -> jax.Array:
    """``(count, 2)`` restart keys: split from ``seed`` (an int), or one per recording
    (``seed`` a sequence of ints), each the key its recording's own call with that seed
    draws, so a recording's restarts do not depend on what it is batched with."""
    if isinstance(seed, (int, np.integer)):
        return jax.random.split(jax.random.PRNGKey(int(seed)), count)
    seeds = [int(s) for s in seed]
    if len(seeds) != count:
        raise FitError(f"seed: {len(seeds)} seeds for {count} recordings")
    firsts = {s: np.asarray(jax.random.split(jax.random.PRNGKey(s), 1))[0] for s in set(seeds)}
    return np.stack([firsts[s] for s in seeds])

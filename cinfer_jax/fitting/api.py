"""Robust fitting: IRLS (paper Algorithm 1) around a least-squares solver, every
recording and restart of a call in one jitted program.

Structure: **loops outside, vmap inside.**  All the fits of a call are *lanes* of one
flat layout ``(recordings D, restarts R)``; each loop (IRLS iterations, solver steps)
runs once over all lanes and its body is a ``vmap`` of a loop-free step written for one
lane.  So each body is traced once (a loop traced under ``vmap`` is re-traced by the
loop batching rule at every ``vmap`` level, which was ~85 % of a select's time), the
carries are batched from the start, and the solver loop ends as soon as every lane has
converged.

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

import functools
from dataclasses import dataclass, field, replace
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from cinfer_jax.jit import programs
from cinfer_jax.fitting import solvers
from cinfer_jax.data.batch import (  # noqa: F401  (re-exported: the fitting API takes batches)
    DataStats, SampleBatch, batch_from_demo, bucket_size, data_stats, stack_batches, subsample, take)
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.models.base import ConstraintModel, get_model
from cinfer_jax.fitting.uncertainty import laplace, param_names, standard_errors
from cinfer_jax.fitting.objectives import (
    Method, ObjectiveScales, combined_errors, objective, residuals, sample_terms, residual_stats)
from cinfer_jax.data.noise import residual_noise, update_wrench_noise
from cinfer_jax.data import noise as noise_mod
from cinfer_jax.data.noise import has_wrench


class FitError(ValueError):
    """A fit that cannot be attempted (too few samples, bad options), with a one-line reason."""


@dataclass(frozen=True)
class FitConfig:
    """Everything that shapes the compiled fitting program (hashable; one program each).

    method: :class:`~cinfer_jax.fitting.objectives.Method` (or its name): ``"wrench"``
        (kinematic + wrench, the paper's method) or ``"kinematic"``.
    restarts: initial guesses fitted in parallel (restart 0 is data-driven).
    irls_iterations: Algorithm 1's N (1 = plain weighted least squares).
    irls_exponent: ``a`` in the reweighting ``w = 1 / (1 + E^a)``.  The paper uses 0.1 on
        its error in SI units; our ``E`` is the squared, noise-normalised error, for which
        ``a = 1`` is exactly the IRLS weight of the Cauchy M-estimator.  Measured on the
        chess-style test (30 % free-space samples in a planar-relaxed segment): with
        ``a = 0.1`` ten iterations left the plane 34 mm off (no better than one), with
        ``a = 1`` 0.3 mm and 0.02 deg.  ``a = 0.1`` remains available.
    solver: a minimiser from :mod:`cinfer_jax.fitting.solvers` (default Levenberg-Marquardt;
        ``solvers.BFGS()`` is the paper's BFGS).
    scales: objective noise scales, see :mod:`cinfer_jax.fitting.objectives`.
    explore_samples: recordings padded to more samples than this explore their restarts
        on this many evenly spread samples first (0: never); also the length of the
        pieces the polish fits' samples are cut into (:class:`PieceLayout`).
    polish: how many of the explored restarts are then refitted on all samples.
    uncertainty: compute each fit's covariance and standard errors in the fitting program
        (:mod:`cinfer_jax.fitting.uncertainty`).  Costs ~30 % more compile time per program
        (planar, measured: 15 s -> 19-20 s of CPU time) and ~6 % per fit; ``False`` leaves
        ``FitResult.uncertainty`` and ``covariance`` empty.
    """

    method: Method = Method.WRENCH
    restarts: int = 8
    irls_iterations: int = 10
    irls_exponent: float = 1.0
    solver: object = field(default_factory=solvers.LevenbergMarquardt)
    scales: ObjectiveScales = field(default_factory=ObjectiveScales)
    explore_samples: int = 256
    polish: int = 2
    uncertainty: bool = True

    def __post_init__(self):
        try:
            object.__setattr__(self, "method", Method.parse(self.method))
        except ValueError as exc:
            raise FitError(str(exc)) from None
        if self.restarts < 1:
            raise FitError(f"restarts must be at least 1, got {self.restarts}")
        if self.irls_iterations < 1:
            raise FitError(f"irls_iterations must be at least 1, got {self.irls_iterations}")
        if self.polish < 1 or self.explore_samples < 0:
            raise FitError(f"polish must be at least 1 and explore_samples non-negative, got "
                           f"{self.polish} and {self.explore_samples}")

    def program_config(self) -> tuple["FitConfig", np.ndarray]:
        """``(static, limits)``: the config a compiled program is specialised on, and the
        iteration limits ``[irls_iterations, solver maxiter]`` (int32) it takes as an
        argument instead.  Loop bounds are opaque ``while_loop`` conditions anyway, so
        configs that differ only in them share one program (a sweep over iteration
        counts compiles once).  Solvers without lanes (jaxopt BFGS) keep theirs static."""
        lane_solver = hasattr(self.solver, "step") and hasattr(self.solver, "maxiter")
        maxiter = int(self.solver.maxiter) if lane_solver else 0
        # irls_iterations stays 1 or 2 in the key: whether the fit is robust at all
        # decides its covariance (see _robust_exponent).
        solver = replace(self.solver, maxiter=1) if lane_solver else self.solver
        static = replace(self, irls_iterations=min(self.irls_iterations, 2), solver=solver)
        return static, np.asarray([self.irls_iterations, maxiter], dtype=np.int32)

    def explores(self, padded_samples: int) -> bool:
        """Whether a recording padded to this many samples explores on a subsample."""
        return 0 < self.explore_samples < padded_samples and self.polish < self.restarts


# -- IRLS over lanes ---------------------------------------------------------------------

class IRLSResult(NamedTuple):
    """Per lane (leading axes: the call's recordings and restarts)."""

    params: dict  # constrained parameters
    objective: jnp.ndarray  # () final J with the last weights
    weights: jnp.ndarray  # (N,) normalised weights of the last minimisation
    status: jnp.ndarray  # () int32 solver status of the last minimisation
    num_steps: jnp.ndarray  # () solver iterations, summed over IRLS iterations
    robust_loss: jnp.ndarray  # () mean Cauchy loss log(1 + E_i) over the real samples


jax.export.register_namedtuple_serialization(IRLSResult, serialized_name="cinfer_jax.IRLSResult")

Lanes = Callable[[Callable], Callable]  # per-lane f(x, batch, weights) -> batched f


def lanes_one(f):
    return f


def lanes_restarts(f):
    """Lanes (R,) sharing one batch."""
    return jax.vmap(f, in_axes=(0, None, 0))


def lanes_recordings_restarts(f):
    """Lanes (D, R): recording d's batch for all its restarts."""
    return jax.vmap(jax.vmap(f, in_axes=(0, None, 0)), in_axes=(0, 0, 0))


def _errors_from_residual(r, batch, w):
    """``E_i`` from a weighted residual ``sqrt(w_i) rows_i`` (one lane; 0 where w = 0)."""
    rows = r.reshape(batch.mask.shape[0], -1)
    return jnp.where(w > 0.0, jnp.sum(rows * rows, axis=1) / jnp.where(w > 0.0, w, 1.0), 0.0)


def _identity(a):
    return a


def _irls_step(model: ConstraintModel, config: FitConfig, lanes: Lanes, maxiter, total: Callable = _identity):
    """One iteration of Algorithm 1 over lanes: ``step(x, raw_weights, batch, mask) ->
    (x, raw_weights, objective, weights, status, num_steps, robust_loss)``.

    ``total`` sums a lane's value over the lanes that hold pieces of the same fit's
    samples (the identity when each lane holds all of its fit's samples): it normalises
    the weights over the whole fit, sums the solver's normal equations and makes the
    robust loss the whole fit's mean."""
    _, unravel = ravel_pytree(model.zeros())
    method, scales, solver = config.method, config.scales, config.solver
    lane_solver = hasattr(solver, "step")

    def res(x, b, w):
        return residuals(unravel(x), b, w, model, method, scales)

    def constrain_flat(x, b, w):
        return ravel_pytree(model.constrain(unravel(x)))[0]

    def errors_at(x_, b, w_):
        return combined_errors(model, method, model.constrain(unravel(x_)), b, scales)

    def minimize(x, batch, w):
        if lane_solver:
            state = solvers.run_lanes(solver, res, x, (batch, w), lanes, maxiter,
                                      total=None if total is _identity else total)
            out = lanes(lambda s, b, w_: solver.finish(s, s.x))(state, batch, w)
            if hasattr(state, "residual"):  # E_i from the final residual: no extra evaluation
                return out, lanes(_errors_from_residual)(state.residual, batch, w)
            return out, lanes(errors_at)(out.params, batch, w)
        out = lanes(lambda x_, b, w_: solver.minimize(
            functools.partial(_flat_objective, unravel, model, method, scales),
            lambda xf, *a: res(xf, *a), x_, b, w_))(x, batch, w)
        return out, lanes(errors_at)(out.params, batch, w)

    def step(x, raw_weights, batch, mask):
        weights = raw_weights / jnp.maximum(total(jnp.sum(raw_weights, axis=-1)), 1e-300)[..., None]  # Normalisation
        out, errors = minimize(x, batch, weights)  # BFGS / LM minimisation
        x = lanes(constrain_flat)(out.params, batch, weights)
        errors = jnp.where(jnp.isfinite(errors), jnp.maximum(errors, 0.0), jnp.inf)
        new_weights = mask / (1.0 + errors ** config.irls_exponent)  # Regularisation
        robust = total(jnp.sum(mask * jnp.log1p(errors), axis=-1)) / jnp.maximum(total(jnp.sum(mask, axis=-1)), 1.0)
        return x, new_weights, out.value, weights, out.status, out.num_steps, robust

    return step


def _ravel_lanes(model: ConstraintModel, alpha0: dict):
    """``(x, unravel_lanes)``: raw parameters with leading lane axes as flat constrained
    ``x (..., P)``, and the inverse for results."""
    _, unravel = ravel_pytree(model.zeros())
    lead = jax.tree_util.tree_leaves(alpha0)[0].ndim - jax.tree_util.tree_leaves(model.zeros())[0].ndim
    ravel_lane, unravel_lane = (lambda a: ravel_pytree(model.constrain(a))[0]), unravel
    for _ in range(lead):
        ravel_lane, unravel_lane = jax.vmap(ravel_lane), jax.vmap(unravel_lane)
    return ravel_lane(alpha0), unravel_lane


def _iteration_limits(config: FitConfig, limits):
    """``(irls_iterations, solver maxiter or None)`` from the config or a traced ``limits``."""
    lane_solver = hasattr(config.solver, "step")
    irls_iterations = config.irls_iterations if limits is None else limits[0]
    return irls_iterations, (None if limits is None or not lane_solver else limits[1])


def irls_lanes(model: ConstraintModel, config: FitConfig, alpha0: dict, batch: SampleBatch,
               lanes: Lanes = lanes_one, limits=None) -> IRLSResult:
    """Algorithm 1 for every lane at once (traceable).

    ``alpha0`` holds raw parameters with the lanes' leading axes; ``lanes(f)`` maps a
    per-lane ``f(x, batch, weights)`` to the batched one (:func:`lanes_restarts`,
    :func:`lanes_recordings_restarts`, or :func:`lanes_one` for a single fit).
    ``limits``: ``[irls_iterations, solver maxiter]`` as a (traced) array instead of the
    config's values (:meth:`FitConfig.program_config`).
    """
    x, unravel_lane = _ravel_lanes(model, alpha0)
    mask = _lane_mask(batch.mask, x.shape[:-1])
    irls_iterations, maxiter = _iteration_limits(config, limits)
    step = _irls_step(model, config, lanes, maxiter)

    def body(carry):
        i, (x, raw_weights, _, _, _, steps, _) = carry
        x, new_weights, value, weights, status, num_steps, robust = step(x, raw_weights, batch, mask)
        return i + 1, (x, new_weights, value, weights, status, steps + num_steps, robust)

    zeros = jnp.zeros(x.shape[:-1])
    init = (x, mask, zeros + jnp.inf, mask, zeros.astype(jnp.int32), zeros.astype(jnp.int32), zeros + jnp.inf)
    # A while loop, not fori_loop: with a static trip count XLA may unroll or clone the
    # body, which tripled compile time here; the bound is opaque this way.
    _, (x, _, value, weights, status, steps, robust) = jax.lax.while_loop(
        lambda c: c[0] < irls_iterations, body, (jnp.int32(0), init))
    return IRLSResult(unravel_lane(x), value, weights, status, steps, robust)


class PieceLayout(NamedTuple):
    """How :func:`explore_and_polish_lanes` lays both phases on one set of lanes.

    Every lane holds ``samples`` samples.  Exploring, lane ``r < restarts`` is restart
    ``r`` on an evenly spread subsample; polishing, the ``pieces`` consecutive lanes
    from ``j * pieces`` hold the recording's samples in order for polished fit ``j``.
    Lanes a phase does not use hold no samples (mask 0)."""

    samples: int
    pieces: int
    lanes: int

    @classmethod
    def of(cls, config: FitConfig, padded_samples: int) -> "PieceLayout":
        # Pieces as long as the explore subsample, so exploring is exactly what it was
        # with two loops.  (Longer pieces, filling the restarts' lanes, waste no lanes
        # but change the subsample: measured, the point_on_plane fit then stalled 0.001
        # deg away, which the exploration test rightly flags.)  The cost is lanes that
        # explore nothing: 10 s at 120 Hz (1536 padded) runs 12 lanes of 256 samples
        # twice, 20 % more than 8 x 256 then 2 x 1536.
        samples = config.explore_samples
        pieces = -(-padded_samples // samples)
        return cls(samples, pieces, max(config.restarts, config.polish * pieces))


def _sum_pieces(polishing, polish: int, pieces: int, a):
    """``a (D, L, ...)`` with, while ``polishing``, each polish lane's value replaced by
    the sum over its fit's pieces (unused lanes keep their own); exploring, ``a``.  Sums
    by reshape, never by a 0/1 matrix product (``0 * inf`` would leak one lane's inf
    into the others)."""
    head = a[:, : polish * pieces]
    summed = jnp.repeat(jnp.sum(head.reshape((a.shape[0], polish, pieces) + a.shape[2:]), axis=2), pieces, axis=1)
    return jnp.where(polishing, jnp.concatenate([summed, a[:, polish * pieces:]], axis=1), a)


def lanes_recordings_pieces(f):
    """Lanes (D, L), each with its own batch of samples."""
    return jax.vmap(jax.vmap(f))


def explore_and_polish_lanes(model: ConstraintModel, config: FitConfig, guesses: dict, batch: SampleBatch,
                             limits=None) -> IRLSResult:
    """Explore every restart on a subsample, then polish the ``polish`` best on all
    samples, **in one IRLS loop** over one set of lanes (traceable; a lane solver with
    ``evaluate``/``update``, i.e. Levenberg-Marquardt).

    ``guesses (D, R, ...)`` raw, ``batch (D, N, ...)``; returns :class:`IRLSResult`
    ``(D, polish, ...)``.  Why one loop: two loops (explore, then polish, on differently
    shaped lanes) put two copies of the IRLS and solver bodies in the program, and
    those were most of its trace and compile time (planar: 7.5 s of XLA compile with
    two, 4.9 s with one).  So the polish fits' samples are cut into pieces as long as
    an explored restart's subsample (:class:`PieceLayout`), each piece a lane, and the
    solver sums each fit's normal equations and cost over its pieces
    (``run_lanes(total=...)``): the steps are those of one lane holding every sample.
    Iterations ``0..n-1`` explore, ``n..2n-1`` polish, starting where the best
    explored restarts (lowest robust loss) ended, with fresh weights.
    """
    restarts, polish = config.restarts, config.polish
    n_samples = int(batch.mask.shape[-1])
    layout = PieceLayout.of(config, n_samples)
    n_lanes, pieces, size = layout.lanes, layout.pieces, layout.samples
    x_explore, unravel_lane = _ravel_lanes(model, guesses)  # (D, R, P); unravel takes any lane count
    used_explore = jnp.arange(n_lanes) < restarts
    used_polish = jnp.arange(n_lanes) < polish * pieces

    def on_lanes(b, lane_index, used):
        """(D, L, size) lane batches from per-recording ones (D, M, ...)."""
        out = jax.tree_util.tree_map(lambda a: a[:, lane_index], b)
        return out._replace(mask=out.mask * used[None, :, None])

    sub = jax.vmap(lambda b: subsample(b, size))(batch)  # (D, size)
    explore_batch = on_lanes(jax.tree_util.tree_map(lambda a: a[:, None], sub), np.zeros(n_lanes, int), used_explore)
    # Pieces: sample index piece * size + k, padded past N (mask 0).
    order = np.arange(pieces * size)
    in_range = jnp.asarray(order < n_samples, batch.mask.dtype)
    whole = jax.tree_util.tree_map(lambda a: a[:, np.minimum(order, n_samples - 1)].reshape(
        (a.shape[0], pieces, size) + a.shape[2:]), batch)
    whole = whole._replace(mask=whole.mask * in_range.reshape(pieces, size))
    piece_of_lane = np.minimum(np.arange(n_lanes), polish * pieces - 1) % pieces
    polish_batch = on_lanes(whole, piece_of_lane, used_polish)
    fit_of_lane = np.minimum(np.arange(n_lanes) // pieces, polish - 1)  # polished fit each lane serves

    irls_iterations, maxiter = _iteration_limits(config, limits)
    pad_lanes = n_lanes - restarts

    def body(carry):
        i, (x, raw_weights, _, _, _, steps, robust) = carry
        start_polish = i == irls_iterations
        # The switch: polish fits start from the explored restarts with the lowest robust loss.
        ranked = jnp.argsort(jnp.where(jnp.isfinite(robust[:, :restarts]), robust[:, :restarts], jnp.inf), axis=1)
        source = ranked[:, fit_of_lane]  # (D, L) explored lane each polish lane starts from
        x = jnp.where(start_polish, jnp.take_along_axis(x, source[..., None], axis=1), x)
        raw_weights = jnp.where(start_polish, polish_batch.mask, raw_weights)
        steps = jnp.where(start_polish, 0, steps)
        polishing = i >= irls_iterations
        lane_batch = jax.tree_util.tree_map(lambda e, p: jnp.where(polishing, p, e), explore_batch, polish_batch)
        step = _irls_step(model, config, lanes_recordings_pieces, maxiter,
                          functools.partial(_sum_pieces, polishing, polish, pieces))
        x, new_weights, value, weights, status, num_steps, robust = step(x, raw_weights, lane_batch, lane_batch.mask)
        return i + 1, (x, new_weights, value, weights, status, steps + num_steps, robust)

    x0 = jnp.concatenate([x_explore, jnp.broadcast_to(x_explore[:, :1], (x_explore.shape[0], pad_lanes)
                                                      + x_explore.shape[2:])], axis=1)
    zeros = jnp.zeros(x0.shape[:-1])
    init = (x0, explore_batch.mask, zeros + jnp.inf, explore_batch.mask, zeros.astype(jnp.int32),
            zeros.astype(jnp.int32), zeros + jnp.inf)
    _, (x, _, value, weights, status, steps, robust) = jax.lax.while_loop(
        lambda c: c[0] < 2 * irls_iterations, body, (jnp.int32(0), init))
    first = np.arange(polish) * pieces  # each polished fit's first piece holds its totals
    weights = weights[:, : polish * pieces].reshape(weights.shape[0], polish, pieces * size)[..., :n_samples]
    return IRLSResult(unravel_lane(x[:, first]), value[:, first], weights, status[:, first], steps[:, first],
                      robust[:, first])


def _lane_mask(mask, lane_shape):
    """Broadcast a batch mask (D, N) or (N,) to lanes ``lane_shape + (N,)``."""
    if mask.ndim == 1 or not lane_shape:
        return jnp.broadcast_to(mask, lane_shape + mask.shape[-1:])
    return jnp.broadcast_to(mask.reshape(mask.shape[:1] + (1,) * (len(lane_shape) - 1) + mask.shape[1:]),
                            lane_shape + mask.shape[-1:])


def _flat_objective(unravel, model, method, scales, x, batch, weights):
    return objective(unravel(x), batch, weights, model, method, scales)


def initial_guesses(model: ConstraintModel, key: jax.Array, stats: DataStats, restarts: int) -> dict:
    """(restarts, ...) stacked initial guesses: the data-driven guess first (if any)."""
    keys = jax.random.split(key, restarts)
    guesses = jax.vmap(model.random_init, in_axes=(0, None))(keys, stats)
    if model.guess is not None:
        first = model.guess(stats)
        guesses = jax.tree_util.tree_map(lambda g, f: g.at[0].set(f), guesses, first)
    return guesses


@programs.one_shot
def starts_lanes(model: ConstraintModel, restarts: int, use_wrench: bool, keys: jax.Array, batch: SampleBatch) -> dict:
    """``keys (D,)``, ``batch (D, N, ...)`` -> raw initial guesses ``(D, restarts, ...)``
    (:func:`initial_guesses` from each recording's :func:`~cinfer_jax.data.batch.data_stats`).

    A program of its own, run once before the fitting program (:func:`fit_many_program`):
    it holds no loop, so it compiles at optimisation level 0
    (:func:`cinfer_jax.jit.programs.one_shot`), and the random draws (threefry: ~0.6 s of XLA
    compile wherever they appear) and statistics are compiled once per model, restart
    count and shape, not once per fitting config.  Measured (planar, 10 s recording):
    statistics and guesses compiled in 1.0 s inside the fitting program, 0.4 s here."""
    stats = jax.vmap(lambda b: data_stats(b, use_wrench))(batch)
    return _guesses_lanes(model, restarts, keys, stats)


@programs.one_shot
def starts_many_lanes(models: tuple, restarts: int, use_wrench: tuple, keys: jax.Array, batch: SampleBatch) -> tuple:
    """:func:`starts_lanes` of several models (``use_wrench[i]`` for ``models[i]``) on one
    batch, in one program, the statistics computed once per wrench use: a ``select``
    builds and loads one guesses program, not one per candidate.  Same values as
    :func:`starts_lanes`."""
    stats = {w: jax.vmap(lambda b, w=w: data_stats(b, w))(batch) for w in sorted(set(use_wrench))}
    return tuple(_guesses_lanes(m, restarts, keys, stats[w]) for m, w in zip(models, use_wrench))


def _guesses_lanes(model: ConstraintModel, restarts: int, keys: jax.Array, stats: DataStats) -> dict:
    return jax.vmap(lambda k, st: initial_guesses(model, k, st, restarts))(keys, stats)


def fit_lanes(model: ConstraintModel, config: FitConfig, guesses: dict, batch: SampleBatch,
              limits=None) -> IRLSResult:
    """``guesses (D, R, ...)`` raw (:func:`starts_lanes`), ``batch (D, N, ...)`` ->
    :class:`IRLSResult` ``(D, R', ...)``: the fitting program.

    ``R'`` is ``restarts``, or ``polish`` when the recordings explore on a subsample
    (:meth:`FitConfig.explores`): then every restart is fitted on ``explore_samples``
    evenly spread samples, the ``polish`` with the lowest robust loss (the Cauchy loss
    of the final errors, the same yardstick for every restart) are refitted on all
    samples from where they ended, and only those are returned; in one loop
    (:func:`explore_and_polish_lanes`) when the solver can sum steps over pieces (LM),
    else in two.  ``limits``: see :func:`irls_lanes`.
    """
    programs.traced("fit_lanes")
    if not config.explores(int(batch.mask.shape[-1])):
        return irls_lanes(model, config, guesses, batch, lanes_recordings_restarts, limits)
    if hasattr(config.solver, "evaluate"):
        return explore_and_polish_lanes(model, config, guesses, batch, limits)
    # A solver whose steps cannot be summed over pieces: two loops.
    sub = jax.vmap(lambda b: subsample(b, config.explore_samples))(batch)
    explored = irls_lanes(model, config, guesses, sub, lanes_recordings_restarts, limits)
    best = jnp.argsort(jnp.where(jnp.isfinite(explored.robust_loss), explored.robust_loss, jnp.inf), axis=1)
    best = best[:, : config.polish]
    starts = jax.tree_util.tree_map(
        lambda p: jnp.take_along_axis(p, best.reshape(best.shape + (1,) * (p.ndim - 2)), axis=1), explored.params)
    return irls_lanes(model, config, starts, batch, lanes_recordings_restarts, limits)


def _fit_many_sharded(model: ConstraintModel, config: FitConfig, devices: tuple):
    """``fit_lanes`` with the recording axis split across ``devices`` by ``shard_map``:
    each device fits its own recordings and nothing is communicated (letting the
    partitioner shard the program instead was 2-3x slower on CPU).  ``D`` must be a
    multiple of the device count."""
    key = ("fit_lanes_sharded", model, config, devices)
    program = programs.lookup(key)
    if program is None:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        spec, replicated = jax.sharding.PartitionSpec("batch"), jax.sharding.PartitionSpec()
        # check_vma=False: loop carries start from constants (unvarying across devices);
        # every lane is independent, so there is nothing for the check to protect.
        program = programs.put(key, jax.jit(jax.shard_map(
            functools.partial(fit_lanes, model, config), mesh=mesh, in_specs=(spec, spec, replicated),
            out_specs=spec, check_vma=False)))
    return program


class FitProgram(NamedTuple):
    """``(keys (D,), batches (D, N, ...)) -> IRLSResult (D, R', ...)``: the guesses program
    (:func:`starts_lanes`), then the fitting program (:func:`fit_lanes`) called with its
    iteration limits (:meth:`FitConfig.program_config`); ``lower``/``trace`` are the
    fitting program's."""

    starts_static: tuple  # (model, restarts, use_wrench) of starts_lanes
    program: Callable
    limits: np.ndarray

    @property
    def starts(self):
        """The guesses program, looked up when used (a caller that brings its own guesses
        never adds it to the cache)."""
        return programs.get(starts_lanes, *self.starts_static)

    def __call__(self, keys, batch):
        return self.from_guesses(self.starts(keys, batch), batch)

    def from_guesses(self, guesses, batch):
        """The fitting program alone, from guesses computed elsewhere (:func:`starts_many_lanes`)."""
        return self.program(guesses, batch, self.limits)

    def _guesses(self, keys, batch):
        return jax.eval_shape(self.starts.jitted, keys, batch)  # shapes only: nothing compiled

    def lower(self, keys, batch):
        return self.program.lower(self._guesses(keys, batch), batch, self.limits)

    def trace(self, keys, batch):
        return self.program.trace(self._guesses(keys, batch), batch, self.limits)

    def _cache_size(self) -> int:
        return self.program._cache_size()


def fit_many_program(model: ConstraintModel, config: FitConfig, devices: tuple = ()) -> FitProgram:
    """Jitted ``(keys (D,), batches (D, N, ...)) -> IRLSResult (D, R', ...)``; with two or
    more ``devices`` the recording axis of the fitting program is sharded across them.
    One compiled program serves every iteration limit (:meth:`FitConfig.program_config`)."""
    static, limits = config.program_config()
    starts = (model, config.restarts, config.method.uses_wrench)
    if len(devices) >= 2:
        return FitProgram(starts, _fit_many_sharded(model, static, tuple(devices)), limits)
    return FitProgram(starts, programs.get(fit_lanes, model, static), limits)


def _given_restarts(model, config, guesses, batch):
    return irls_lanes(model, config, guesses, batch, lanes_restarts)


def _given_single(model, config, guess, batch):
    return irls_lanes(model, config, guess, batch, lanes_one)


def restarts_program(model: ConstraintModel, config: FitConfig):
    """Jitted ``(guesses (R, ...), batch) -> IRLSResult (R, ...)`` for given initial
    guesses on all samples (no exploration)."""
    return programs.get(_given_restarts, model, config)


def single_program(model: ConstraintModel, config: FitConfig):
    """Jitted ``(guess, batch) -> IRLSResult`` for one initial guess (no vmap)."""
    return programs.get(_given_single, model, config)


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
        constrained parameters, ``"geometry": {key: (d, d)}`` (SI units), ``"classical"``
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
    summary with its covariance was a third of XLA's compile time.  Measured (10 s
    recording, default config, cold, in process), with :func:`starts_lanes` split off
    too: ``fit_many`` of planar 11.0 -> 7.6 s (CPU 15.1 -> 9.5 s), prismatic 14.3 ->
    9.9 s (CPU 19.3 -> 12.6 s); a second call takes as long as before."""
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
    return _to_numpy(programs.get(summaries, model, *summary_static(config))(chosen.params, batch, chosen.weights))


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
            uncertainty={} if cov_d is None else standard_errors(model, geo_d, cov_d["geometry"], cov_d["weak"]),
            covariance={} if cov_d is None else {
                "param_names": names, "params": cov_d["params"], "geometry": cov_d["geometry"],
                "classical": cov_d["classical"], "s2": float(cov_d["s2"])}))
    return out


def noise_report(row, scales: ObjectiveScales) -> dict:
    """The JSON ``"noise"`` entry of a fit from its batch's noise row (7,)."""

    row = [float(x) for x in row[:len(noise_mod.COLUMNS)]]  # the batch's last column is no noise figure
    estimate = noise_mod.NoiseModel(*row, wrench=bool(row[2] > 0.0 or row[3] > 0.0))
    return noise_mod.report(estimate, adaptive=scales.adaptive, scales=scales)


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


def configured(config: FitConfig | None = None, **overrides) -> FitConfig:
    """``config`` (default :class:`FitConfig`) with the given fields replaced; ``None``
    values leave a field as it is.  An unknown field is a :class:`FitError` naming the
    known ones."""
    config = config or FitConfig()
    overrides = {k: v for k, v in overrides.items() if v is not None}
    unknown = sorted(set(overrides) - set(FitConfig.__dataclass_fields__))
    if unknown:
        raise FitError(f"unknown fit option(s) {', '.join(unknown)}; known: "
                       f"{', '.join(f for f in FitConfig.__dataclass_fields__)}")
    return replace(config, **overrides) if overrides else config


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
        if attempt or not (config.scales.adaptive and update_wrench_noise([demo], [[out.residual_noise]])):
            break
    return with_noise([out], [demo], config.scales)[0]


# Lanes (recordings x restarts) times padded samples per compiled call.  Bounds the
# working memory of one call: XLA's temporary buffers measured (benchmarks/
# fitting_speed.py, planar-relaxed wrench fits at N = 240) at about 0.33 kB per
# lane-sample, so one chunk of 2**17 is ~42 MB, while an unchunked call grows linearly
# (169 MB for 256 windows x 8 restarts).
DEFAULT_MAX_LANE_SAMPLES = 2**17


def run_many(model: ConstraintModel, config: FitConfig, keys: jax.Array, batch: SampleBatch, *,
             max_lane_samples: int = DEFAULT_MAX_LANE_SAMPLES, devices=None, guesses: dict | None = None) -> IRLSResult:
    """``keys (D,)``, ``batch (D, N, ...)`` -> :class:`IRLSResult` ``(D, R', ...)`` (see
    :func:`fit_lanes` for ``R'``).

    The batched fast path.  Recordings are fitted in chunks of a fixed size (the last
    padded by repeating recording 0), so memory stays bounded as ``D x restarts`` grows
    and every chunk reuses one compiled program.  With several devices (GPUs, or CPU
    host devices forced by ``XLA_FLAGS=--xla_force_host_platform_device_count=k``) each
    chunk's recording axis is sharded across them; lanes are independent, so the
    result does not depend on the device count.  ``guesses``: the raw initial guesses
    ``(D, restarts, ...)`` (:func:`starts_lanes` of these keys and batch) when the caller
    has computed them already.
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
        part = take(batch, idx)
        out = program(keys[idx], part) if guesses is None else program.from_guesses(take(guesses, idx), part)
        pieces.append(jax.tree_util.tree_map(lambda x: np.asarray(x)[: min(chunk, total - start)], out))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *pieces)


def fit_many(demos, model: str | ConstraintModel, config: FitConfig | None = None, *, seed: int = 0,
             pad_to: int | None = None, max_lane_samples: int = DEFAULT_MAX_LANE_SAMPLES) -> list[FitResult]:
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
        if attempt or not (config.scales.adaptive and update_wrench_noise(demos, [[f.residual_noise] for f in out])):
            break
    return with_noise(out, demos, config.scales)


def with_noise(fits: list[FitResult], demos, scales: ObjectiveScales) -> list[FitResult]:
    """The fits with their ``noise`` entry from the recordings' noise models (each
    figure with its source, :mod:`cinfer_jax.data.noise`); the scales in it are those the fits
    used (a refit follows any change of them)."""

    return [replace(f, noise=noise_mod.report(noise_mod.estimate_noise(d), adaptive=scales.adaptive, scales=scales))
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
    keys = jax.random.split(jax.random.PRNGKey(seed), len(demos))
    return model, config, batch, keys

"""IRLS (paper Algorithm 1) over *lanes*: all the fits of a call (recordings x restarts)
as one flat layout, each loop run once over all lanes around a ``vmap`` of a loop-free
step for one lane; exploring restarts on a subsample and polishing the best on all
samples in the same loop (:func:`explore_and_polish_lanes`)."""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from cinfer_jax.data.batch import SampleBatch, subsample
from cinfer_jax.fitting import solvers
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.objectives import combined_errors, objective, residuals
from cinfer_jax.models.base import ConstraintModel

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
        # but change the subsample: the point_on_plane fit then stalled short of its
        # optimum, which the exploration test rightly flags; figures:
        # benchmarks/README.md, cinfer_jax.fitting.irls.)  The cost is lanes that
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
    those were most of its trace and compile time (figures: benchmarks/README.md,
    cinfer_jax.fitting.irls).  So the polish fits' samples are cut into pieces as long as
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

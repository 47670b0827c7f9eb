"""Initial guesses: the first restarts the model's data-driven ``guess`` (if it has one;
one start, or a tuple of them for lanes 0, 1, ...), the rest random draws from the
model's ``init`` or its parameters' declared draws."""

from __future__ import annotations

import jax

from cinfer_jax.data.batch import DataStats, SampleBatch, data_stats
from cinfer_jax.jit import programs
from cinfer_jax.models.base import ConstraintModel


def initial_guesses(model: ConstraintModel, key: jax.Array, stats: DataStats, restarts: int) -> dict:
    """(restarts, ...) stacked initial guesses: the data-driven guesses first (if any;
    those past ``restarts`` are dropped, the first kept)."""
    keys = jax.random.split(key, restarts)
    guesses = jax.vmap(model.random_init, in_axes=(0, None))(keys, stats)
    if model.guess is not None:
        firsts = model.guess(stats)
        for lane, first in enumerate(firsts[:restarts] if isinstance(firsts, tuple) else (firsts,)):
            guesses = jax.tree_util.tree_map(lambda g, f, lane=lane: g.at[lane].set(f), guesses, first)
    return guesses


@programs.one_shot
def starts_lanes(model: ConstraintModel, restarts: int, use_wrench: bool, keys: jax.Array, batch: SampleBatch) -> dict:
    """``keys (D,)``, ``batch (D, N, ...)`` -> raw initial guesses ``(D, restarts, ...)``
    (:func:`initial_guesses` from each recording's :func:`~cinfer_jax.data.batch.data_stats`).

    A program of its own, run once before the fitting program (:func:`fit_many_program`):
    it holds no loop, so it compiles at optimisation level 0
    (:func:`cinfer_jax.jit.programs.one_shot`), and the random draws (threefry: costly to
    compile wherever they appear) and statistics are compiled once per model, restart
    count and shape, not once per fitting config; they also compile faster here than
    inside the fitting program (figures: benchmarks/README.md, cinfer_jax.fitting.starts)."""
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

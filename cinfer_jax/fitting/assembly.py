"""The fitting programs: guesses and IRLS for every recording and restart of a call, one
jitted program per model and config (:mod:`cinfer_jax.jit.programs`), sharded over
devices when there are several."""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.data.batch import SampleBatch, subsample
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.irls import (
    IRLSResult, explore_and_polish_lanes, irls_lanes, lanes_one, lanes_recordings_restarts, lanes_restarts)
from cinfer_jax.fitting.starts import starts_lanes
from cinfer_jax.jit import programs
from cinfer_jax.models.base import ConstraintModel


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
    partitioner shard the program instead was slower on CPU; figures:
    benchmarks/README.md, cinfer_jax.fitting.assembly).  ``D`` must be a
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

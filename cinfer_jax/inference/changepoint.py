"""Changepoint segmentation inside force-contact runs: where the constraint changes
while the force never drops (a pen sliding on paper and then along a ruler's edge, a
cup slid and then lifted while still loaded, a drawer pulled and then turned).

Within one force run of ``n`` samples, boundaries are chosen by **binary segmentation**
over candidate boundaries on a grid: a piece ``[x, y)`` is split at the grid point ``t``
minimising ``C(x, t) + C(t, y)`` if that is below ``C(x, y) - beta``, and the halves are
searched again, level by level, every piece of every run of a level in one batched call
per model.  A piece that no single split pays for is tried once more with a **pair** of
boundaries around the stretch its own best fit explains worst (:func:`_epidemic_pair`),
taken if it lowers ``C`` by more than ``2 beta``: a short stretch of one constraint
between two pieces of another is otherwise masked, since either half of any single split
keeps the stretch's whole misfit.  (The first version was optimal partitioning over all ``O(G^2)`` grid
windows, several times as many windows per model as here; it was replaced for that
count, not compared at equal settings; figures: benchmarks/README.md,
cinfer_jax.inference.changepoint.)

* **cost** ``C(a, b) = min_m n_ab * L_m(a, b)``: over the candidate models ``m`` and a
  loaded carry (free motion holding a load, :mod:`cinfer_jax.inference.carry`, fitted in
  closed form on all the window's samples; without it a carry was cut where different
  constraints fit its parts least badly, and the fragments were kept), the
  robust fit error of a wrench-aware fit (the selection's fitting method) of the window
  ``[a, b)``: ``L_m`` is the mean Cauchy loss ``log(1 + E_i)`` of the fit's per-sample
  errors ``E_i`` (:attr:`cinfer_jax.fitting.api.IRLSResult.robust_loss`, the yardstick the
  fitter itself ranks restarts by).  ``E_i`` is the squared residual in units of the
  *recording's* noise scales (every window inherits the whole recording's noise
  estimate), so costs of different windows and models are in one unit.  The Cauchy loss
  grows only logarithmically, so a window straddling two constraints costs about
  ``log(1 + E)`` per sample of the part its model cannot explain, and a few outliers do
  not force a boundary.  Each window is fitted on ``window_samples`` evenly spread
  samples, so every window of every run is one padded size: **one compiled program per
  model**, all windows of a recording in one batched call per model
  (:func:`cinfer_jax.fitting.api.run_many`).  The search ranks a piece's candidate
  splits by the fitted samples' mean loss times the window's length; every *decision*
  (does the best split pay ``beta``, does a boundary survive the merge, its reported
  cost drop) takes the costs on **all** the window's samples under those fits
  (:meth:`WindowCosts.full_costs`; least over the candidates and the carry).  Why:
  the subsample's mean has a sampling noise that grows like ``n / window_samples``
  while ``beta`` grows like ``log n`` (for a 5 s window its sd was about ``beta``), so
  the decisions were partly decided by which samples were drawn.  The fits stay
  subsampled: their scatter is small, and fitting every window on all its samples
  costs as many times more as the windows are longer.
* **penalty** ``beta = penalty * log(n)`` per segment: the BIC form (a segment costs its
  boundary plus the parameters of its model, each ``~ log n / 2`` in log-likelihood
  units).  ``log(1 + E)`` is not a Gaussian log-likelihood (``E`` is in units of noise
  *scales*, 2.5-4 x the per-axis noise, so for small residuals it understates
  ``-log p`` by a factor of about 3-8), so the constant is not the textbook ``k / 2``:
  the default 3 (about 20 for an 8 s run at 120 Hz) was set before evaluation and
  checked on pilot recordings (seeds 101 and 102, which the tests and study do not use):
  true changes dropped the cost by over ten times as much as spurious splits inside a
  constraint (merged away after refinement), and splits inside a loaded carry by more
  than those (a carry is no constraint, so its parts fit different models least badly;
  those pieces are rejected by the null hypothesis and reported as one rejected span;
  figures: benchmarks/README.md, cinfer_jax.inference.changepoint).
* **grid**: boundaries every ``grid_s`` seconds (coarser on long runs, at most
  ``max_grid`` points per run), pieces at least ``min_piece_s`` long; then each boundary
  is **relocated** by a local search on the grid (:func:`_relocate`: a boundary moved
  between its neighbours, two neighbours replaced by one, wherever the penalised cost
  drops; binary segmentation alone can mask a change beside its first split), then
  **refined** to one sample from the per-sample losses under the two neighbouring
  pieces' fits (:func:`_refine`), and boundaries whose cost drop no longer exceeds
  ``beta`` are merged away, weakest first.

Each boundary is reported with its time, sample index and **cost drop**
``C(left + right) - C(left) - C(right)`` on all samples: how much the best single-model
cost of the two neighbouring pieces joined exceeds that of the two apart (>= beta when it
was kept).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np

from cinfer_jax.core import progress
from cinfer_jax.data.batch import batch_from_demo, stack_batches
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.data.noise import NoiseModel, floored, inherit_noise
from cinfer_jax.fitting.api import _pose_only, run_many
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.objectives import ObjectiveScales, combined_errors
from cinfer_jax.inference.carry import CarryData, CarryFit, carry_errors, fit_carry_windows
from cinfer_jax.jit import programs
from cinfer_jax.models.base import get_model


@dataclass(frozen=True)
class ChangepointConfig:
    """grid_s: candidate boundary spacing (s).  min_piece_s: shortest piece (s).
    max_grid: most grid points per run (longer runs get a coarser grid).
    window_samples: samples each window is fitted on (evenly spread; one padded size).
    penalty: beta = penalty * log(n) per segment (see the module docstring).
    restarts, irls_iterations: of the window fits (cheaper than selection's).
    refine_step: 0 turns the per-sample refinement off (any positive value: on).
    chunk: windows per compiled call (calls are padded to whole chunks, one shape).
    Small, because a call's solver loop runs until its slowest lane has converged and
    every lane of the chunk pays for it: 16 windows against the earlier 64 took the
    long outside recording's search from 30-33 s to 19-20 s, the same boundaries
    (figures: benchmarks/README.md, cinfer_jax.inference.changepoint)."""

    grid_s: float = 0.2
    min_piece_s: float = 0.6
    max_grid: int = 200
    window_samples: int = 64
    penalty: float = 3.0
    restarts: int = 2
    irls_iterations: int = 3
    refine_step: int = 3
    chunk: int = 16

    def __post_init__(self):
        if not (self.grid_s > 0 and self.min_piece_s > 0 and self.penalty >= 0):
            raise ValueError(f"changepoint grid_s and min_piece_s must be positive and penalty non-negative, got "
                             f"{self.grid_s}, {self.min_piece_s}, {self.penalty}")
        if self.max_grid < 2 or self.window_samples < 16 or self.restarts < 1 or self.irls_iterations < 1 \
                or self.refine_step < 0:
            raise ValueError("changepoint max_grid >= 2, window_samples >= 16, restarts >= 1, irls_iterations >= 1 "
                             "and refine_step >= 0 are required")


@dataclass(frozen=True)
class Boundary:
    """A changepoint: sample ``index`` (first sample of the later piece), its ``time``
    (s), the ``cost_drop`` of splitting there (see the module docstring), and its
    support ``interval`` (first and last time, s, :func:`_refine`), ``None`` where it
    was not refined; ``clipped``: the interval reaches the edge of the refinement's
    search (it may extend further)."""

    index: int
    time: float
    cost_drop: float
    interval: tuple | None = None
    clipped: bool = False

    def to_dict(self) -> dict:
        return {"time": self.time, "index": self.index, "cost_drop": self.cost_drop,
                "interval": None if self.interval is None else [float(x) for x in self.interval],
                "interval_clipped": self.clipped}


class WindowCosts:
    """``C(a, b)`` of many windows of one recording, every candidate model fitted to all
    of them in one batched call per model (one compiled program per model)."""

    def __init__(self, demo: Demonstration, noise: NoiseModel, models, methods, config: ChangepointConfig,
                 seed: int = 0):
        self.demo, self.noise, self.config, self.seed = demo, noise, config, seed
        self.models = [get_model(m) for m in models]
        self.methods = methods
        self.fits = 0
        # The loaded-carry hypothesis (cinfer_jax.inference.carry) in the same unit.
        scales = ObjectiveScales(twist=False)
        self.carry_data = CarryData.of(demo)
        # the whole recording as one batch under the search's noise model, for pair_losses
        self.full_batch = batch_from_demo(inherit_noise(demo[0:len(demo)], noise), pad_to=len(demo))
        self.carry_scales = (floored(scales.force, "force_scale", noise.force),
                             floored(scales.moment, "moment_scale", noise.moment))

    def __call__(self, windows) -> np.ndarray:
        """(W,) costs of ``[a, b)`` windows (sample indices of the recording)."""
        windows = [(int(a), int(b)) for a, b in windows]
        if not windows:
            return np.zeros(0)
        count = len(windows)
        chunk = self.config.chunk
        windows = windows + [windows[0]] * (-count % chunk)  # whole chunks: one program shape
        size = self.config.window_samples
        pieces = []
        for a, b in windows:
            idx = np.unique(np.linspace(a, b - 1, min(size, b - a)).round().astype(int))
            pieces.append(inherit_noise(self.demo[idx], self.noise))
        lengths = np.array([b - a for a, b in windows], dtype=float)
        batch = stack_batches(pieces, pad_to=size)
        keys = jax.random.split(jax.random.PRNGKey(self.seed), len(pieces))
        best = np.full(len(windows), np.inf)
        self.last = [None] * len(windows)  # (model, method, params) of each window's best fit
        self.hypotheses = []  # every candidate's fit of every window: (model, method, scales, params (W, ...))
        # Without the twist rows: a window's twist is smoothed over 0.2 s, so near a
        # boundary it mixes both constraints and charges windows on both sides (with them
        # a slide's end was found late, inside the carry that followed; figures:
        # benchmarks/README.md, cinfer_jax.inference.changepoint).
        candidates = [(model, _pose_only(FitConfig(method=self.methods(model.name), restarts=self.config.restarts,
                                                   irls_iterations=self.config.irls_iterations, uncertainty=False,
                                                   scales=ObjectiveScales(twist=False)),
                                         pieces))
                      for model in self.models if all(len(p) >= model.min_samples for p in pieces)]

        def fitted(candidate):
            model, fit = candidate
            return run_many(model, fit, keys, batch, max_lane_samples=chunk * size * fit.restarts)

        # The models' fits are independent: on threads, one compiles while another traces.
        outs = programs.map_threads(fitted, candidates)
        for (model, fit), out in zip(candidates, outs):  # in model order: ties go to the first model, as before
            loss = np.asarray(out.robust_loss)
            loss = np.where(np.isfinite(loss), loss, np.inf)
            pick = np.argmin(loss, axis=1)
            loss = loss[np.arange(len(loss)), pick]
            chosen = jax.tree_util.tree_map(lambda x: np.asarray(x)[np.arange(len(pick)), pick], out.params)
            self.hypotheses.append((model, fit.method, fit.scales, chosen))
            for w in np.flatnonzero(loss < best):
                self.last[w] = (model, fit.method, fit.scales, jax.tree_util.tree_map(lambda x: x[w], chosen))
            best = np.minimum(best, loss)
            self.fits += len(windows)
        # A loaded carry is a hypothesis of its own: without it the search cuts a carry
        # where different constraints fit its parts least badly (module docstring).
        carries, carry_losses = fit_carry_windows(self.carry_data, windows[:count], *self.carry_scales)
        for w in np.flatnonzero(carry_losses < best[:count]):
            best[w], self.last[w] = carry_losses[w], carries[w]
        self.last = self.last[:count]
        self.carries = carries
        return (lengths * best)[:count]

    def full_costs(self, windows, hypotheses) -> np.ndarray:
        """(W,) ``sum_i log(1 + E_i)`` over *every* sample of each window ``[a, b)``,
        least over its hypotheses (each window's list from :meth:`CachedCosts._hypotheses`:
        every candidate's fit, made on the window's subsample, and its loaded carry).

        Why: the search's cost is ``n x`` the mean loss over the ``window_samples`` that
        were fitted, whose sampling noise grows like ``n / window_samples`` while the
        penalty grows like ``log n`` (for a 5 s window its sd was about the penalty), so a
        split or a boundary decided on it was partly decided by which samples were drawn.
        The fits stay subsampled (their scatter is small); the evaluation is exact."""
        totals = np.full(len(windows), np.inf)
        by_model: dict = {}
        for w, ((a, b), hyps) in enumerate(zip(windows, hypotheses)):
            for hyp in hyps:
                if isinstance(hyp, CarryFit):
                    totals[w] = min(totals[w], float(np.sum(self._carry_losses(hyp, a, b))))
                else:
                    by_model.setdefault(hyp[:3], []).append((w, a, b, hyp[3]))
        for (model, method, scales), items in by_model.items():
            losses = self.pair_losses(model, method, scales, [(a, b) for _, a, b, _ in items],
                                      [params for *_, params in items])
            for (w, *_), loss in zip(items, losses):
                totals[w] = min(totals[w], float(loss.sum()))
        return totals

    def pair_losses(self, model, method, scales, spans, params) -> list[np.ndarray]:
        """Per-sample Cauchy losses ``log(1 + E_i)`` of samples ``[a, b)`` of the recording
        under each span's constrained ``params`` (one array per span; a NaN error counts
        as an infinite loss), every (span, sample) pair in fixed chunks of
        :data:`PAIR_CHUNK` samples: one compiled program per model, whatever the spans."""
        full = self.full_batch
        lengths = np.array([b - a for a, b in spans], dtype=int)
        owner = np.repeat(np.arange(len(spans)), lengths)
        starts = np.array([a for a, _ in spans], dtype=int)
        index = (np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
                 + np.repeat(starts, lengths))
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *params)
        count = len(index)
        pad = -count % PAIR_CHUNK
        index, owner = np.append(index, np.repeat(index[:1], pad)), np.append(owner, np.repeat(owner[:1], pad))
        # the turn accumulated since each span's first sample, as a slice of its own computes it
        turned = full.turned[index] - full.turned[starts[owner]]
        rows = jax.tree_util.tree_map(lambda x: x[index][:, None], full)._replace(turned=turned[:, None])
        alpha = jax.tree_util.tree_map(lambda x: x[owner], stacked)
        program = programs.get(_sample_errors, model, method, scales)
        errors = np.concatenate([
            np.asarray(program(jax.tree_util.tree_map(lambda x: x[c:c + PAIR_CHUNK], alpha),
                               jax.tree_util.tree_map(lambda x: x[c:c + PAIR_CHUNK], rows)))[:, 0]
            for c in range(0, len(index), PAIR_CHUNK)])[:count]
        losses = np.log1p(np.maximum(np.where(np.isnan(errors), np.inf, errors), 0.0))
        return np.split(losses, np.cumsum(lengths)[:-1])

    def _carry_losses(self, carry: CarryFit, start: int, end: int) -> np.ndarray:
        return np.log1p(carry_errors(carry, self.carry_data[start:end], *self.carry_scales))

    def sample_losses(self, fit, start: int, end: int) -> np.ndarray:
        """Per-sample Cauchy loss ``log(1 + E_i)`` of samples ``[start, end)`` under a
        window's best fit (as recorded in :attr:`last`)."""
        if isinstance(fit, CarryFit):
            return self._carry_losses(fit, start, end)
        model, method, scales, params = fit
        return self.pair_losses(model, method, scales, [(start, end)], [params])[0]


PAIR_CHUNK = 2048  # (span, sample) pairs per call of the per-sample error program


@programs.one_shot
def _sample_errors(model, method, scales, alpha, batch):
    """(D, N) per-sample errors ``E_i`` of given constrained parameters (traceable)."""
    return jax.vmap(lambda a, b: combined_errors(model, method, a, b, scales))(alpha, batch)

def grid(start: int, end: int, rate: float, config: ChangepointConfig) -> np.ndarray:
    """Candidate boundaries of run ``[start, end)``, including both ends."""
    n = end - start
    step = max(int(round(config.grid_s * rate)), int(np.ceil(n / config.max_grid)), 1)
    points = np.arange(start, end, step)
    if end - points[-1] < step / 2 and len(points) > 1:
        points = points[:-1]
    return np.append(points, end)


def run_changepoints(demo: Demonstration, runs, noise: NoiseModel, models, methods,
                     config: ChangepointConfig | None = None, seed: int = 0) -> list[list[Boundary]]:
    """Boundaries inside each force run ``[a, b)`` of ``demo`` (a list per run), by
    binary segmentation with the cost and penalty of the module docstring: every piece
    is split at the grid point that lowers ``C`` most, if by more than ``beta``, level by
    level (all runs' pieces of a level in one batched call per model), then each
    boundary is refined and boundaries whose final cost drop is below ``beta`` are
    merged away."""
    config = config or ChangepointConfig()
    rate = demo.sample_rate
    min_len = max(int(round(config.min_piece_s * rate)), max(get_model(m).min_samples for m in models))
    cost = CachedCosts(WindowCosts(demo, noise, models, methods, config, seed))
    grids = [grid(a, b, rate, config) for a, b in runs]
    betas = [config.penalty * np.log(max(b - a, 2)) for a, b in runs]
    cuts = [[] for _ in runs]
    level = [(r, a, b) for r, (a, b) in enumerate(runs)]
    while level:
        options = []
        for r, x, y in level:
            ts = [int(t) for t in grids[r] if x + min_len <= t <= y - min_len]
            options.append(ts)
        windows = [(x, y) for (r, x, y), ts in zip(level, options) if ts]
        windows += [w for (r, x, y), ts in zip(level, options) for t in ts for w in ((x, t), (t, y))]
        progress.step(f"changepoint: {len(windows)} windows, {len(level)} pieces")
        cost.prefetch(windows)
        best = {}
        for (r, x, y), ts in zip(level, options):
            if ts:  # where the subsampled costs put the split; whether it pays is decided on all samples
                best[(r, x, y)] = ts[int(np.argmin([cost[(x, t)] + cost[(t, y)] for t in ts]))]
        cost.full([w for (r, x, y), t in best.items() for w in ((x, y), (x, t), (t, y))])
        nxt, unsplit = [], []
        for (r, x, y), t in best.items():
            if cost.full([(x, y)])[0] - sum(cost.full([(x, t), (t, y)])) > betas[r]:
                cuts[r].append(t)
                nxt += [(r, x, t), (r, t, y)]
            else:
                unsplit.append((r, x, y))
        # A piece no single split pays for may still hold a short stretch of another
        # constraint between two of the same (an epidemic change): try the pair of
        # boundaries around the stretch its own best fit explains worst.
        pairs = {(r, x, y): p for r, x, y in unsplit
                 if (p := _epidemic_pair(cost, grids[r], x, y, min_len)) is not None}
        cost.full([w for (r, x, y), (t, u) in pairs.items() for w in ((x, t), (t, u), (u, y))])
        for (r, x, y), (t, u) in pairs.items():
            if cost.full([(x, y)])[0] - sum(cost.full([(x, t), (t, u), (u, y)])) > 2 * betas[r]:
                cuts[r] += [t, u]
                nxt += [(r, x, t), (r, t, u), (r, u, y)]
        level = nxt
    chosen = _relocate([[a] + sorted(c) + [b] for (a, b), c in zip(runs, cuts)], grids, cost, min_len, betas)
    support: dict = {}
    if config.refine_step > 0:
        chosen, support = _refine(chosen, grids, cost, config, min_len)
    while True:  # merge boundaries that no longer pay for themselves
        triples = [(c[k - 1], c[k], c[k + 1]) for c in chosen for k in range(1, len(c) - 1)]
        cost.full([w for x, y, z in triples for w in ((x, z), (x, y), (y, z))])
        drops = [[cost.full([(c[k - 1], c[k + 1])])[0] - sum(cost.full([(c[k - 1], c[k]), (c[k], c[k + 1])]))
                  for k in range(1, len(c) - 1)] for c in chosen]
        weak = [(d[k] - betas[r], r, k) for r, d in enumerate(drops) for k in range(len(d)) if d[k] < betas[r]]
        if not weak:
            break
        _, r, k = min(weak)
        del chosen[r][k + 1]
    progress.done()
    def boundary(r, index, drop):
        lo, hi, clipped = support.get((r, index), (None, None, False))
        interval = None if lo is None else (float(demo.time[lo]), float(demo.time[hi]))
        return Boundary(int(index), float(demo.time[index]), float(drop), interval, bool(clipped))

    return [[boundary(r, c[k], d[k - 1]) for k in range(1, len(c) - 1)] for r, (c, d) in enumerate(zip(chosen, drops))]


# A boundary's support interval: the locations whose profile cost is within this of the
# least (Royall's 1/20 likelihood interval, with the Cauchy loss read as the negative
# log-likelihood).  A convention fixed before it was measured, not tuned.
SUPPORT_LOG_RATIO = float(np.log(20.0))


class CachedCosts:
    """Window costs computed once: :meth:`prefetch` fits the missing ones in one call;
    :meth:`full` evaluates fitted windows on all their samples (also once)."""

    def __init__(self, costs: WindowCosts):
        self.costs, self.values, self.fits, self.hypotheses, self.exact = costs, {}, {}, {}, {}

    def prefetch(self, windows):
        missing = sorted({(int(a), int(b)) for a, b in windows} - set(self.values))
        if not missing:
            return
        values = self.costs(missing)
        call = (self.costs.hypotheses, self.costs.carries)
        for i, (w, v, f) in enumerate(zip(missing, values, self.costs.last)):
            self.values[w], self.fits[w], self.hypotheses[w] = float(v), f, (call, i)

    def _hypotheses(self, window) -> list:
        """Every hypothesis fitted to ``window``: each candidate's fit, then its carry."""
        (fits, carries), i = self.hypotheses[window]
        return [(model, method, scales, jax.tree_util.tree_map(lambda x: x[i], params))
                for model, method, scales, params in fits] + [carries[i]]

    def full(self, windows) -> list[float]:
        """Each window's cost on all its samples (:meth:`WindowCosts.full_costs`)."""
        windows = [(int(a), int(b)) for a, b in windows]
        self.prefetch(windows)
        missing = sorted(set(windows) - set(self.exact))
        if missing:
            for w, v in zip(missing, self.costs.full_costs(missing, [self._hypotheses(w) for w in missing])):
                self.exact[w] = float(v)
        return [self.exact[w] for w in windows]

    def __getitem__(self, window):
        if window not in self.values:
            self.prefetch([window])
        return self.values[window]


def _epidemic_pair(cost, grid_points, x: int, y: int, min_len: int) -> tuple[int, int] | None:
    """The grid boundaries ``(t, u)`` of the stretch of ``[x, y)`` that the piece's own
    best fit explains worst, or None (no room for three pieces).

    The stretch is the interval of the largest sum of per-sample Cauchy losses less
    their mean, i.e. between the low and the high of their cumulative sum (the estimate
    of an epidemic change in a mean: a shift that starts and ends inside the piece; the
    median is no level here, the losses are skewed so that the samples the fit explains
    sum above it), found in one pass over the prefix sums, its ends moved
    to the nearest grid points that leave every piece ``min_len`` long.  Why: binary
    segmentation splits a piece once at a time, and a short stretch of another
    constraint between two of the same (a pen along a ruler's edge for a second, then on
    the paper again) leaves either half with the stretch's whole misfit: no single split
    pays for itself, so the stretch was masked (figures: docs/segmentation.md).  Whether
    the pair is taken is decided on all samples, like every split."""
    fit = cost.fits.get((x, y))
    if fit is None or y - x < 3 * min_len:
        return None
    rho = np.asarray(cost.costs.sample_losses(fit, x, y), dtype=float)
    finite = np.isfinite(rho)
    if not finite.any():
        return None
    rho = np.where(finite, rho, rho[finite].max())
    prefix = np.concatenate([[0.0], np.cumsum(rho - rho.mean())])
    end = int(np.argmax(prefix - np.minimum.accumulate(prefix)))
    start = int(np.argmin(prefix[: end + 1]))
    points = np.asarray(grid_points, dtype=int)

    def nearest(target, lo, hi):
        ok = points[(points >= lo) & (points <= hi)]
        return None if len(ok) == 0 else int(ok[np.argmin(np.abs(ok - target))])

    t = nearest(x + start, x + min_len, y - 2 * min_len)
    u = None if t is None else nearest(x + end, t + min_len, y - min_len)
    return None if u is None else (t, u)


def _relocate(chosen, grids, cost, min_len, betas, rounds: int = 8):
    """Local search on the grid for a lower penalised cost ``sum C + beta x pieces``:
    (a) move each inner boundary ``y`` (between ``x`` and ``z``) to the grid point ``t`` of
    ``(x, z)`` with the least ``C(x, t) + C(t, z)``, odd and even boundaries in turn (each
    half-sweep's moves are independent: one batched prefetch); (b) replace two neighbouring
    boundaries ``y < z`` (between ``x`` and ``w``) by the one ``t`` of ``(x, w)`` with the
    least ``C(x, t) + C(t, w)``, where that saves more than ``beta``; repeated until
    nothing moves.

    Why: binary segmentation places each boundary given only the ones above it, so a
    first split that is best for the whole run can fall beside a true change and mask it,
    and its neighbour then sits closer than a piece's minimum length to where the change
    is, so (a) alone cannot reach it (a slide, a carry lifting off it and a drawer: the
    splits landed 0.2 s inside the slide and 0.4 s inside the carry, where the slide's
    end belonged; figures: benchmarks/README.md, cinfer_jax.inference.changepoint).  Each
    move lowers the penalised cost, so this ends."""
    chosen = [list(c) for c in chosen]

    def options(r, x, z):
        return [int(t) for t in grids[r] if x + min_len <= t <= z - min_len]

    def best_split(r, x, z):
        ts = options(r, x, z)
        if not ts:
            return None, np.inf
        totals = [cost[(x, t)] + cost[(t, z)] for t in ts]
        return ts[int(np.argmin(totals))], float(min(totals))

    for _ in range(rounds):
        moved = False
        for parity in (1, 0):  # (a)
            slots = [(r, k) for r, c in enumerate(chosen) for k in range(1, len(c) - 1) if k % 2 == parity]
            cost.prefetch([w for r, k in slots for t in options(r, chosen[r][k - 1], chosen[r][k + 1])
                           for w in ((chosen[r][k - 1], t), (t, chosen[r][k + 1]))])
            for r, k in slots:
                c = chosen[r]
                t, total = best_split(r, c[k - 1], c[k + 1])
                if t is not None and t != c[k] and total < cost[(c[k - 1], c[k])] + cost[(c[k], c[k + 1])] - 1e-9:
                    c[k], moved = t, True
        pairs = [(r, k) for r, c in enumerate(chosen) for k in range(1, len(c) - 2)]  # (b)
        cost.prefetch([w for r, k in pairs for t in options(r, chosen[r][k - 1], chosen[r][k + 2])
                       for w in ((chosen[r][k - 1], t), (t, chosen[r][k + 2]))])
        gains = []
        for r, k in pairs:
            x, y, z, w = chosen[r][k - 1:k + 3]
            t, total = best_split(r, x, w)
            gain = cost[(x, y)] + cost[(y, z)] + cost[(z, w)] + betas[r] - total
            if t is not None and gain > 1e-9:
                gains.append((gain, r, k, t))
        used = set()
        for gain, r, k, t in sorted(gains, reverse=True):
            if {(r, k - 1), (r, k), (r, k + 1), (r, k + 2)} & used:
                continue
            used |= {(r, k - 1), (r, k), (r, k + 1), (r, k + 2)}
            chosen[r][k], chosen[r][k + 1] = t, None
            moved = True
        chosen = [[p for p in c if p is not None] for c in chosen]
        if not moved:
            break
    return chosen


def _refine(chosen, grids, cost, config, min_len):
    """Move each inner boundary ``y`` (between pieces ``[x, y)`` and ``[y, z)``) to the
    sample where the per-sample Cauchy losses under the two pieces' best fits cross
    best: ``argmin_t sum_{i<t} rho_left(i) + sum_{i>=t} rho_right(i)`` over ``t`` within
    two grid steps.  The fits are those already made for the pieces, so this costs one
    evaluation (no fit) per boundary and resolves single samples, where refitting
    windows on a subsample would be limited by the fits' own scatter.

    Also returns each refined boundary's **support interval** ``{(run, index): (first,
    last, clipped)}``: the samples ``t`` whose profile ``total(t)`` is within
    :data:`SUPPORT_LOG_RATIO` of the least, from the same profile (a CHAMP-like reading
    of the two fits' per-sample losses).  The Cauchy loss understates ``-log p`` for
    small residuals (module docstring), which widens it; samples' serial correlation
    narrows it; its coverage is measured, not assumed (benchmarks/boundary_intervals.py).
    ``clipped``: it reaches the search's edge (two grid steps)."""
    out = [list(c) for c in chosen]
    support = {}
    for r, c in enumerate(chosen):
        step = int(grids[r][1] - grids[r][0]) if len(grids[r]) > 1 else 1
        for k in range(1, len(c) - 1):
            x, y, z = c[k - 1], c[k], c[k + 1]
            lo, hi = max(y - 2 * step, x + min_len), min(y + 2 * step, z - min_len)
            left, right = cost.fits.get((x, y)), cost.fits.get((y, z))
            if hi <= lo or left is None or right is None:
                continue
            rho_l = cost.costs.sample_losses(left, lo, hi)
            rho_r = cost.costs.sample_losses(right, lo, hi)
            total = np.concatenate([[0.0], np.cumsum(rho_l)]) + np.concatenate([np.cumsum(rho_r[::-1])[::-1], [0.0]])
            out[r][k] = lo + int(np.argmin(total))
            inside = np.flatnonzero(total <= np.nanmin(total) + SUPPORT_LOG_RATIO) if np.isfinite(total).any() else []
            if len(inside) == 0:
                continue
            first, last = lo + int(inside[0]), lo + int(inside[-1])
            support[(r, out[r][k])] = (first, last, bool(inside[0] == 0 or inside[-1] == len(total) - 1))
    return out, support


def split_runs_at(runs, boundaries) -> list[tuple[int, int]]:
    """The pieces ``[a, b)`` of the runs cut at their boundaries."""
    pieces = []
    for (a, b), cuts in zip(runs, boundaries):
        edges = [a] + [c.index for c in cuts] + [b]
        pieces.extend(zip(edges[:-1], edges[1:]))
    return pieces

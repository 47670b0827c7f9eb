"""Model selection by error tallying (paper Section VI).

For each candidate model: fit, compute the per-sample metrics, count the samples whose
metrics exceed the thresholds (``r_SE, q_SE, f_SE, n_SE``: 2 mm, 2 deg, 0.06, 0.06),

    CE = sum_n [(D_r > r_SE) + (D_q > q_SE) + (E_F > f_SE) + (E_N > n_SE)] + 1,

and turn the CEs into likelihoods ``L_m = CE_m^-1 / sum_m CE_m^-1``.  Three selectors:

* ``"combined"``: kinematic + wrench tallies (the paper's method);
* ``"kinematic"``: D_r and D_q tallies only (the paper's baseline);
* ``"penalized"``: ``argmin_m beta DOF(m) + gamma chi(m) - ln L_kin(m)`` with the paper's
  ``beta = 1.69, gamma = 0.40``; :func:`fit_penalty` grid-searches them on labelled data.

Ties go to the model with fewer effective parameters, then to the one listed first.  All candidates are fitted in one go: one jitted,
vmapped program per model type over every segment and restart
(:func:`cinfer_jax.fitting.fit_many`).
"""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

import jax.numpy as jnp

from cinfer_jax import programs, progress
from cinfer_jax.data import Demonstration
from cinfer_jax.fitting import (FitConfig, FitResult, WithLimits, best_restarts, chosen_restarts, fit_lanes,
                                make_results, prepare_many, run_many)
from cinfer_jax.metrics import MetricConfig, SampleMetrics, batch_metrics
from cinfer_jax.models import BUILTIN_MODELS
from cinfer_jax.models.base import get_model
from cinfer_jax.noise import NoiseModel, derived, estimate_noise, has_wrench
from cinfer_jax.noise import report as noise_report
from cinfer_jax.objectives import ObjectiveScales, check_method

SELECTORS = ("combined", "kinematic", "penalized")


@dataclass(frozen=True)
class Thresholds:
    """Tally thresholds (paper Table: 2 mm, 2 deg, and 0.06 for E_F and E_N).

    The paper's table calls 0.06 "sin 2 deg", but sin 2 deg is 0.035 (0.06 is sin 3.4
    deg); we keep the 0.06 the paper's results were obtained with.  ``adaptive``: the
    position and orientation thresholds become ``max(constant, 5 x`` the recording's
    estimated noise ``)`` (:meth:`for_noise`); E_F and E_N are ratios and already
    floored by the noise in the metrics.
    """

    position: float = 2e-3  # m
    orientation_deg: float = 2.0
    force: float = 0.06
    moment: float = 0.06
    adaptive: bool = True

    def for_noise(self, noise: "NoiseModel | None") -> "Thresholds":
        """The thresholds actually used on a recording with this noise estimate."""
        if not self.adaptive or noise is None:
            return self
        used = derived(noise, thresholds=(self.position, self.orientation_deg))
        return replace(self, position=used["position_threshold"], orientation_deg=used["orientation_threshold_deg"],
                       adaptive=False)


@dataclass(frozen=True)
class SelectionConfig:
    """models: candidates (default: the eight built-in models).  methods: fitting method
    per model (default ``"wrench"`` for all; the paper fits 1-DOF models kinematically in
    the situated task).  beta, gamma: the penalised selector's weights."""

    models: tuple[str, ...] | None = None
    methods: Mapping[str, str] = field(default_factory=dict)
    default_method: str = "wrench"
    fit: FitConfig = field(default_factory=lambda: FitConfig(restarts=4, irls_iterations=5))
    metrics: MetricConfig = field(default_factory=MetricConfig)
    thresholds: Thresholds = field(default_factory=Thresholds)
    beta: float = 1.69
    gamma: float = 0.40

    @classmethod
    def paper(cls, **kwargs) -> "SelectionConfig":
        """The paper's constants everywhere (no noise model): for reproduction studies."""
        return cls(fit=FitConfig(restarts=4, irls_iterations=5, scales=ObjectiveScales.paper()),
                   metrics=MetricConfig.paper(), thresholds=Thresholds(adaptive=False), **kwargs)

    def candidates(self) -> tuple[str, ...]:
        names = tuple(self.models) if self.models else BUILTIN_MODELS
        for name in names:
            get_model(name)  # unknown names: a clear error now, not after fitting
        return names

    def method_for(self, model: str) -> str:
        return check_method(self.methods.get(model, self.default_method))


def tallies(metrics: SampleMetrics, thresholds: Thresholds) -> np.ndarray:
    """(n, 4) booleans: which of D_r, D_q, E_F, E_N exceed their threshold per sample."""
    return np.column_stack([metrics.d_r > thresholds.position, metrics.d_q > np.deg2rad(thresholds.orientation_deg),
                            metrics.e_f > thresholds.force, metrics.e_n > thresholds.moment])


def combined_error(metrics: SampleMetrics, thresholds: Thresholds, kinematic_only: bool = False) -> int:
    """The paper's CE (Eq. MS): tallies summed over samples, plus one."""
    t = tallies(metrics, thresholds)
    return int(t[:, :2].sum() if kinematic_only else t.sum()) + 1


def likelihoods(errors: Mapping[str, int]) -> dict[str, float]:
    """``L_m = CE_m^-1 / sum CE^-1``."""
    inv = {m: 1.0 / ce for m, ce in errors.items()}
    total = sum(inv.values())
    return {m: v / total for m, v in inv.items()}


def penalized_choice(kinematic_likelihoods: Mapping[str, float], beta: float, gamma: float) -> str:
    """``argmin_m beta DOF(m) + gamma chi(m) - ln L_kin(m)`` (chi: the paper's parameter count)."""
    def score(m):
        model = get_model(m)
        chi = model.paper_param_count if model.paper_param_count is not None else model.num_effective_params
        return beta * model.dof + gamma * chi - np.log(kinematic_likelihoods[m])

    return min(kinematic_likelihoods, key=score)


def _argmax(lik: Mapping[str, float]) -> str:
    """Most likely model; ties go to the simpler model (fewer effective parameters), then
    to the candidate listed first.  A line is a circle of infinite radius and a relaxed
    constraint contains its rigid version, so exact ties are common and Occam's choice
    is the one the data cannot refute."""
    order = {m: i for i, m in enumerate(lik)}
    return min(lik, key=lambda m: (-lik[m], get_model(m).num_effective_params, order[m]))


@dataclass(frozen=True)
class Selection:
    """Result of selecting among candidate models for one demonstration (segment).

    model: the choice of ``selector``.  likelihoods: per model, of that selector (for
    ``"penalized"``, the kinematic likelihoods it penalises).  fits: per model FitResult.
    combined_errors / kinematic_errors: per model CE.  choices: what each selector picks.
    metrics: per model SampleMetrics.
    """

    model: str
    selector: str
    likelihoods: dict
    fits: dict
    combined_errors: dict
    kinematic_errors: dict
    choices: dict
    metrics: dict
    noise: dict = field(default_factory=dict)
    notes: tuple = ()

    def to_dict(self) -> dict:
        return {"model": self.model, "selector": self.selector, "likelihoods": self.likelihoods,
                "noise": self.noise, "notes": list(self.notes),
                "fits": {m: {"geometry": f.to_dict()["geometry"], "objective": f.objective,
                             "quality": f.quality} for m, f in self.fits.items()}}


def _selection(fits: dict[str, FitResult], metrics: dict[str, SampleMetrics], selector: str,
               config: SelectionConfig, noise: NoiseModel | None = None, notes=()) -> Selection:
    thresholds = config.thresholds.for_noise(noise)
    combined = {m: combined_error(metrics[m], thresholds) for m in fits}
    kinematic = {m: combined_error(metrics[m], thresholds, kinematic_only=True) for m in fits}
    lik_c, lik_k = likelihoods(combined), likelihoods(kinematic)
    choices = {"combined": _argmax(lik_c), "kinematic": _argmax(lik_k),
               "penalized": penalized_choice(lik_k, config.beta, config.gamma)}
    lik = lik_c if selector == "combined" else lik_k
    report = {} if noise is None else noise_report(noise, adaptive=config.thresholds.adaptive)
    if report:
        report["thresholds"] = {"position": thresholds.position, "orientation_deg": thresholds.orientation_deg,
                                "force": thresholds.force, "moment": thresholds.moment}
    return Selection(choices[selector], selector, lik, fits, combined, kinematic, choices, metrics, report,
                     tuple(notes))


POSE_ONLY_NOTE = ("pose-only recording (no wrench, or an all-zero wrench): fitted kinematically and selected with "
                  "the penalized kinematic selector")


def _fit_and_score_lanes(model, fit_config: FitConfig, metric_config: MetricConfig, keys, batch, limits):
    """:func:`cinfer_jax.fitting.fit_lanes` and the per-sample metrics of each recording's
    chosen restart, in one program (one compiled program per candidate, not two)."""
    result = fit_lanes(model, fit_config, keys, batch, limits)
    alpha = chosen_restarts(result.params, best_restarts(result, xp=jnp), xp=jnp)
    return result, batch_metrics(model, metric_config, alpha, batch)


def fit_and_score(demos: Sequence[Demonstration], model: str, fit_config: FitConfig, metric_config: MetricConfig,
                  seed: int = 0) -> tuple[list[FitResult], list[SampleMetrics]]:
    """:func:`cinfer_jax.fitting.fit_many` of one candidate and its per-sample metrics
    (:mod:`cinfer_jax.metrics`) for every recording."""
    model, fit_config, batch, keys = prepare_many(demos, model, fit_config, seed=seed)
    static, limits = fit_config.program_config()
    program = WithLimits(programs.get(_fit_and_score_lanes, model, static, metric_config), limits)
    results, scored = run_many(model, fit_config, keys, batch, program=program)
    sizes = [len(d) for d in demos]
    fits = make_results(model, fit_config, batch, results, sizes)
    return fits, [SampleMetrics(*(np.asarray(x)[i, :n] for x in scored)) for i, n in enumerate(sizes)]


def select_many(demos: Sequence[Demonstration], models: Sequence[str] | None = None, selector: str = "combined",
                config: SelectionConfig | None = None, seed: int = 0) -> list[Selection]:
    """Select a model for each demonstration; each candidate model is fitted to all of
    them in one batched call."""
    if selector not in SELECTORS:
        raise ValueError(f"unknown selector {selector!r}; expected one of {', '.join(SELECTORS)}")
    config = config or SelectionConfig()
    if models is not None:
        config = replace(config, models=tuple(models))
    candidates = config.candidates()
    demos = list(demos)
    notes = ()
    if demos and not any(has_wrench(d) for d in demos):  # pose only: a wrench tally would be the kinematic one
        selector, notes = "penalized", (POSE_ONLY_NOTE,)
        config = replace(config, default_method="kinematic", methods={})
    done: list[str] = []

    def candidate(name):
        fitted, scored = fit_and_score(demos, name, replace(config.fit, method=config.method_for(name)),
                                       config.metrics, seed=seed)
        done.append(name)
        progress.step(f"select: fitted {name} ({len(done)}/{len(candidates)} models, {len(demos)} segments)")
        return fitted, scored

    progress.step(f"select: fitting {len(candidates)} models to {len(demos)} segments")
    # Two workers: while one traces (Python, holds the GIL) the other compiles or runs
    # (XLA, releases it).  Results do not depend on the order.
    with ThreadPoolExecutor(max_workers=min(2, len(candidates))) as pool:
        outcomes = dict(zip(candidates, pool.map(candidate, candidates)))
    progress.done()
    fits = {m: outcomes[m][0] for m in candidates}
    metrics = {m: outcomes[m][1] for m in candidates}
    return [_selection({m: fits[m][i] for m in candidates}, {m: metrics[m][i] for m in candidates}, selector, config,
                       estimate_noise(demos[i]), notes)
            for i in range(len(demos))]


def select(demo: Demonstration, models: Sequence[str] | None = None, selector: str = "combined",
           config: SelectionConfig | None = None, seed: int = 0) -> Selection:
    """Fit every candidate model to ``demo`` and select one (see module docstring)."""
    return select_many([demo], models, selector, config, seed)[0]


def fit_penalty(selections: Sequence[Selection], labels: Sequence[str],
                betas=np.linspace(0.0, 3.0, 31), gammas=np.linspace(0.0, 1.0, 21)) -> tuple[float, float, float]:
    """Grid-search ``(beta, gamma)`` maximising penalised-selector accuracy on labelled
    selections; returns ``(beta, gamma, accuracy)`` (first best in grid order)."""
    kinematic = [likelihoods(s.kinematic_errors) for s in selections]
    best = (0.0, 0.0, -1.0)
    for beta, gamma in itertools.product(betas, gammas):
        acc = float(np.mean([penalized_choice(lik, beta, gamma) == y for lik, y in zip(kinematic, labels)]))
        if acc > best[2]:
            best = (float(beta), float(gamma), acc)
    return best


def confusion_matrix(labels: Sequence[str], predictions: Sequence[str], classes: Sequence[str]) -> np.ndarray:
    """Counts (true class rows, predicted class columns)."""
    index = {c: i for i, c in enumerate(classes)}
    out = np.zeros((len(classes), len(classes)), dtype=int)
    for y, p in zip(labels, predictions):
        out[index[y], index[p]] += 1
    return out

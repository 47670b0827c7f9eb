"""Model selection (paper Section VI): every candidate fitted, scored by a selector, chosen.
The paper's tallies are in :mod:`cinfer_jax.inference.tallying`, the BIC in
:mod:`cinfer_jax.inference.bic`; this module runs them.

For each candidate model: fit, compute the per-sample metrics, count the samples whose
metrics exceed the thresholds (``r_SE, q_SE, f_SE, n_SE``: 2 mm, 2 deg, 0.06, 0.06),

    CE = sum_n [(D_r > r_SE) + (D_q > q_SE) + (E_F > f_SE) + (E_N > n_SE)] + 1,

and turn the CEs into likelihoods ``L_m = CE_m^-1 / sum_m CE_m^-1``.  Five selectors:

* ``"combined"``: kinematic + wrench tallies (the paper's method);
* ``"kinematic"``: D_r and D_q tallies only (the paper's baseline);
* ``"penalized"``: ``argmin_m beta DOF(m) + gamma chi(m) - ln L_kin(m)`` with the paper's
  ``beta = 1.69, gamma = 0.40``; :func:`fit_penalty` grid-searches them on labelled data.
  ``chi`` is the model's effective parameter count (free scalars after the unit and
  orthogonality conditions: 6 for axial_relaxed) or, with ``param_counts="paper"``, the
  paper's count (8 for axial_relaxed);
* ``"bic"``: a Bayesian information criterion on the kinematic *and* wrench residuals,
  with a robust (Gaussian + uniform outlier) likelihood and the per-sample latent
  coordinates integrated out (:func:`bic_scores`), turned into posterior model
  probabilities;
* ``"bic_kinematic"``: the same on the pose residuals alone (the selector for pose-only
  recordings).

The default is ``"bic"`` (:data:`DEFAULT_SELECTOR`); the paper's experiments name
``"combined"``.  Every candidate is scored under one noise model per recording: the
candidates are fitted, the wrench noise is taken from what the chosen one leaves
unexplained (:func:`cinfer_jax.data.noise.refine_wrench_noise`), and if that changes the
scales the fits used, all of them are fitted again under it.  The noise model they were
scored under is returned with the selection (``Selection.noise_model``); the
demonstrations given are not changed, so a selection depends on its arguments alone.

**Ties** (equal likelihoods, e.g. equal tallies) are reported (``Selection.ties``, and
``"tie"`` in :meth:`Selection.to_dict`) and broken, with ``tie_break="parsimony"``
(default), towards the more constrained model (fewer degrees of freedom: the one whose
extra constraints the data did not refute), then fewer effective parameters, then the
candidate listed first; ``tie_break="order"`` takes the first listed (the paper's
arbitrary order).  All candidates are fitted in one go: one jitted,
vmapped program per model type over every segment and restart
(:func:`cinfer_jax.fitting.api.fit_many`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from cinfer_jax.core import progress
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.data.noise import NoiseModel, estimate_noise, has_wrench, refine_wrench_noise
from cinfer_jax.data.noise import report as noise_report
from cinfer_jax.fitting.api import prepare_many, run_many, with_noise
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.objectives import ObjectiveScales, check_method
from cinfer_jax.fitting.results import (
    FitResult, best_restarts, chosen_restarts, make_results, summaries, summary_static)
from cinfer_jax.fitting.starts import starts_many_lanes
from cinfer_jax.inference.contact import wrench_at_noise_level
from cinfer_jax.inference.bic import bic_scores, bic_units, log_widths, moving_samples, posterior
from cinfer_jax.inference.metrics import MetricConfig, SampleMetrics, batch_metrics
from cinfer_jax.inference.tallying import (
    PARAM_COUNTS, TIE_BREAKS, Thresholds, combined_error, likelihoods, penalized_choice, penalized_scores, pick)
from cinfer_jax.jit import programs
from cinfer_jax.models.base import default_candidates, get_model

SELECTORS = ("combined", "kinematic", "penalized", "bic", "bic_kinematic")
# The default selector of select, infer, the CLI and the Hydra configs (the paper's
# experiments name theirs): the BIC, right on recordings from a generator written apart
# from this project where the paper's tallies were not (benchmarks/validation.py).
DEFAULT_SELECTOR = "bic"


def selection_fit() -> FitConfig:
    """The candidates' fitting settings (see :class:`SelectionConfig`), built when asked
    for, so the defaults they do not set stay :class:`FitConfig`'s own."""
    return FitConfig(restarts=4, irls_iterations=5, polish=1, uncertainty=False)


@dataclass(frozen=True)
class SelectionConfig:
    """models: candidates (default: the eight built-in models).  methods: fitting method
    per model (default ``"wrench"`` for all; the paper fits 1-DOF models kinematically in
    the situated task).  fit: the candidates' fitting settings (:func:`selection_fit`):
    without the fit uncertainty (``uncertainty=False``), which selection does not use and
    which costs compile time per candidate (figures: benchmarks/README.md,
    cinfer_jax.fitting.config; refit the chosen model with
    :func:`cinfer_jax.fit` for its standard errors), and polishing only the best
    explored restart (``polish=1``), which halves a candidate's lanes on a recording
    longer than 256 samples; it leaves every selector's choice and every true model's
    objective as with ``polish=2``, only some wrong models' fits differ, either way
    (figures: benchmarks/README.md, cinfer_jax.inference.selection).  beta,
    gamma: the penalised selector's weights.
    tie_break: ``"parsimony"`` (fewer DOF, then fewer effective parameters, then order)
    or ``"order"`` (the first listed, as the paper).  param_counts: the penalised
    selector's ``chi``, ``"effective"`` (:attr:`ConstraintModel.num_effective_params`) or
    ``"paper"`` (the paper's counts)."""

    models: tuple[str, ...] | None = None
    methods: Mapping[str, str] = field(default_factory=dict)
    default_method: str = "wrench"
    fit: FitConfig = field(default_factory=selection_fit)
    metrics: MetricConfig = field(default_factory=MetricConfig)
    thresholds: Thresholds = field(default_factory=Thresholds)
    beta: float = 1.69
    gamma: float = 0.40
    tie_break: str = "parsimony"
    param_counts: str = "effective"

    def __post_init__(self):
        if self.tie_break not in TIE_BREAKS:
            raise ValueError(f"unknown tie_break {self.tie_break!r}; expected one of {', '.join(TIE_BREAKS)}")
        if self.param_counts not in PARAM_COUNTS:
            raise ValueError(f"unknown param_counts {self.param_counts!r}; expected one of {', '.join(PARAM_COUNTS)}")

    @classmethod
    def paper(cls, **kwargs) -> "SelectionConfig":
        """The paper's constants everywhere (no noise model, the paper's parameter counts,
        ties to the first listed): for reproduction studies."""
        kwargs = {"tie_break": "order", "param_counts": "paper"} | kwargs
        return cls(fit=replace(selection_fit(), scales=ObjectiveScales.constant()),
                   metrics=MetricConfig.paper(), thresholds=Thresholds(adaptive=False), **kwargs)

    def candidates(self) -> tuple[str, ...]:
        names = tuple(self.models) if self.models else default_candidates()
        for name in names:
            get_model(name)  # unknown names: a clear error now, not after fitting
        return names

    def method_for(self, model: str) -> str:
        return check_method(self.methods.get(model, self.default_method))


@dataclass(frozen=True)
class Selection:
    """Result of selecting among candidate models for one demonstration (segment).

    model: the choice of ``selector``.  likelihoods: per model, of that selector (for
    ``"penalized"``, the kinematic likelihoods it penalises; for the BIC selectors the
    posterior model probabilities).  fits: per model FitResult.
    combined_errors / kinematic_errors: per model CE.  choices: what each selector picks.
    metrics: per model SampleMetrics.  ties: per selector, the models tied for its
    choice (absent when there was no tie); :attr:`tie` is the one of ``selector``.
    bic, bic_kinematic: per model BIC log-evidence (:func:`bic_scores`).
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
    ties: dict = field(default_factory=dict)
    bic: dict = field(default_factory=dict)
    bic_kinematic: dict = field(default_factory=dict)
    # The noise model every candidate was scored under (the recording's, with the wrench
    # noise the chosen fit's residual found): a value, so a later call starts afresh.
    noise_model: NoiseModel | None = field(default=None, repr=False)

    def as_selector(self, selector: str) -> "Selection":
        """The same fits and scores, chosen by another selector."""
        if selector not in SELECTORS:
            raise ValueError(f"unknown selector {selector!r}; expected one of {', '.join(SELECTORS)}")
        lik = {"bic": lambda: posterior(self.bic), "bic_kinematic": lambda: posterior(self.bic_kinematic),
               "combined": lambda: likelihoods(self.combined_errors)}.get(
            selector, lambda: likelihoods(self.kinematic_errors))()
        return replace(self, selector=selector, model=self.choices[selector], likelihoods=lik)

    @property
    def tie(self) -> list:
        """Models tied for this selection's choice (``[]``: no tie)."""
        return list(self.ties.get(self.selector, []))

    @property
    def explained(self) -> bool:
        """Whether the chosen model explains the recording: :attr:`FitResult.poor` of its
        fit (most samples' residuals over 5x the noise scales), the rule of ``fit``'s
        warning.  Why: a selection always names the best candidate, also when none holds
        (a wrench in sensor axes read as world, scalar-last quaternions, a constraint
        outside the candidates): the name alone is then a confident wrong answer."""
        fit = self.fits.get(self.model)
        return fit is None or not fit.poor  # no fit to judge (a selection built by hand): not refuted

    def verdict(self) -> dict:
        """The chosen fit's quality and whether it explains the recording; when not, the
        message and the usual causes (:data:`UNEXPLAINED_CAUSES`)."""
        fit = self.fits.get(self.model)
        quality = dict(fit.quality) if fit is not None else {}
        out = {"explained": self.explained, "best": self.model, "quality": quality}
        if not self.explained:
            out |= {"message": unexplained_message(self.model, quality.get("poor_fraction", float("nan"))),
                    "likely_causes": list(UNEXPLAINED_CAUSES)}
        return out

    def to_dict(self) -> dict:
        return {"model": self.model, "selector": self.selector, "verdict": self.verdict(),
                "likelihood_kind": LIKELIHOOD_KINDS[self.selector], "tie": self.tie, "likelihoods": self.likelihoods,
                "choices": self.choices, "ties": {k: list(v) for k, v in self.ties.items()},
                "bic": self.bic, "bic_kinematic": self.bic_kinematic,
                "noise": self.noise, "notes": list(self.notes),
                "fits": {m: {"geometry": f.to_dict()["geometry"], "objective": f.objective,
                             "quality": f.quality} for m, f in self.fits.items()}}


# What ``Selection.likelihoods`` are, per selector (the JSON's ``likelihood_kind``).
LIKELIHOOD_KINDS = {
    "bic": "posterior probability of each candidate (BIC evidence, equal priors)",
    "bic_kinematic": "posterior probability of each candidate (kinematic BIC evidence, equal priors)",
    "combined": "the paper's likelihood: 1 / combined error (tallies), normalised; not a probability",
    "kinematic": "the paper's likelihood: 1 / kinematic error (tallies), normalised; not a probability",
    "penalized": "the paper's kinematic likelihoods before the parameter penalty; not a probability",
}
UNEXPLAINED_CAUSES = (
    "the wrench in other axes than stated (--wrench-frame world|body|auto; a sensor reports its own, body axes)",
    "the quaternion order (--quat-order wxyz|xyzw|auto; the columns' names do not fix their order in every exporter)",
    "the units of the positions (--units m|mm)",
    "a constraint outside the candidates (--models, --models-from)",
)


def unexplained_message(best: str, poor_fraction: float, what: str = "recording") -> str:
    """The one line said when no candidate explains a recording (or a piece of one)."""
    return (f"no candidate explains this {what}: the best, {best}, leaves {poor_fraction:.0%} of samples above "
            "5x the noise scales")


def _selection(fits: dict[str, FitResult], metrics: dict[str, SampleMetrics], selector: str,
               config: SelectionConfig, noise: NoiseModel | None = None, notes=(), demo: Demonstration | None = None,
               wrench: bool = True) -> Selection:
    thresholds = config.thresholds.for_noise(noise)
    combined = {m: combined_error(metrics[m], thresholds) for m in fits}
    kinematic = {m: combined_error(metrics[m], thresholds, kinematic_only=True) for m in fits}
    lik_c, lik_k = likelihoods(combined), likelihoods(kinematic)
    units = bic_units(config.fit.scales, noise)
    widths = log_widths(demo, units) if demo is not None else (0.5 * np.log(2 * np.pi),) * 2
    moving = moving_samples(demo, config.fit.scales, noise) if demo is not None else None
    stats = {m: f.residual_stats for m, f in fits.items()}
    bic_w, bic_k = bic_scores(metrics, units, widths, wrench=wrench, moving=moving, stats=stats)
    post = {"bic": posterior(bic_w), "bic_kinematic": posterior(bic_k)}
    tb = config.tie_break
    picked = {"combined": pick(lik_c, tb), "kinematic": pick(lik_k, tb),
              "penalized": pick({m: -v for m, v in penalized_scores(lik_k, config.beta, config.gamma,
                                                                    config.param_counts).items()}, tb),
              "bic": pick(bic_w, tb), "bic_kinematic": pick(bic_k, tb)}
    choices = {k: v[0] for k, v in picked.items()}
    ties = {k: v[1] for k, v in picked.items() if v[1]}
    lik = post.get(selector) or (lik_c if selector == "combined" else lik_k)
    report = {} if noise is None else noise_report(noise, adaptive=config.thresholds.adaptive)
    if report:
        report["thresholds"] = {"position": thresholds.position, "orientation_deg": thresholds.orientation_deg,
                                "force": thresholds.force, "moment": thresholds.moment}
    return Selection(choices[selector], selector, lik, fits, combined, kinematic, choices, metrics, report,
                     tuple(notes), ties, bic_w, bic_k)


def evidence(selection: Selection, demo: Demonstration, widths: tuple[float, float], config: SelectionConfig) -> float:
    """The chosen model's BIC log-evidence on ``demo`` (the samples ``selection`` was made
    on) with the given log prior widths: evidences of different sample sets add only
    when their widths are the same (:func:`log_widths` spans the data given), e.g. two
    neighbouring pieces scored against the two joined."""
    noise = estimate_noise(demo)
    units = bic_units(config.fit.scales, noise)
    model = selection.model
    kinematic = selection.selector == "bic_kinematic"
    with_wrench, kinematic_only = bic_scores(
        {model: selection.metrics[model]}, units, widths, wrench=not kinematic and has_wrench(demo),
        moving=moving_samples(demo, config.fit.scales, noise), stats={model: selection.fits[model].residual_stats})
    return float((kinematic_only if kinematic else with_wrench)[model])


def widths_of(demo: Demonstration, config: SelectionConfig) -> tuple[float, float]:
    """:func:`log_widths` of ``demo`` in the BIC's units under its noise model."""
    return log_widths(demo, bic_units(config.fit.scales, estimate_noise(demo)))


POSE_ONLY_NOTE = ("pose-only recording (no wrench, or an all-zero wrench): fitted kinematically and selected with "
                  "the penalized kinematic selector")
QUIET_WRENCH_NOTE = ("the force stays at the sensor's noise level throughout (no run above twice its noise): "
                     "nothing pushed, so the wrench cannot tell the candidates apart and the choice rests on the "
                     "poses alone")
POSE_ONLY_BIC_NOTE = ("pose-only recording (no wrench, or an all-zero wrench): fitted kinematically and selected with "
                      "the kinematic-only BIC")


@programs.one_shot
def _summaries_and_metrics(model, scales, method, exponent, uncertain, metric_config: MetricConfig, alpha, batch,
                           weights):
    """The summaries (:func:`cinfer_jax.fitting.api.chosen_summaries`) and per-sample metrics of
    each recording's chosen fit ``alpha (D, ...)``, in one loop-free program."""
    return (summaries(model, scales, method, exponent, uncertain, alpha, batch, weights),
            batch_metrics(model, metric_config, alpha, batch))


def fit_and_score(demos: Sequence[Demonstration], model: str, fit_config: FitConfig, metric_config: MetricConfig,
                  seed: int = 0, guesses: dict | None = None) -> tuple[list[FitResult], list[SampleMetrics]]:
    """:func:`cinfer_jax.fitting.api.fit_many` of one candidate and its per-sample metrics
    (:mod:`cinfer_jax.inference.metrics`) for every recording: the fit and
    (:func:`_summaries_and_metrics`) what is reported of it, two programs per candidate
    after the guesses (``guesses``: computed already for every candidate at once, see
    :func:`cinfer_jax.fitting.api.starts_many_lanes`; else a program of this candidate's)."""
    model, fit_config, batch, keys = prepare_many(demos, model, fit_config, seed=seed)
    results = run_many(model, fit_config, keys, batch, guesses=guesses)
    chosen = chosen_restarts(results, best_restarts(results))
    summary, scored = programs.call_padded(programs.get(_summaries_and_metrics, model, *summary_static(fit_config),
                                                        metric_config), chosen.params, batch, chosen.weights)
    sizes = [len(d) for d in demos]
    fits = make_results(model, fit_config, batch, results, sizes, summary=summary)
    return fits, [SampleMetrics(*(x[i, :n] for x in scored)) for i, n in enumerate(sizes)]


def _all_guesses(demos, fit_configs: Mapping[str, FitConfig], seed: int) -> dict:
    """``{candidate: raw initial guesses (D, restarts, ...)}`` of every candidate in one
    program (:func:`cinfer_jax.fitting.api.starts_many_lanes`): one program to build and
    load for a ``select``, not one per candidate; the guesses are those each candidate's
    own fit would draw.  The configs differ only in their method (``select_many``), so
    they share one restart count."""
    first = next(iter(fit_configs))
    _, _, batch, keys = prepare_many(demos, first, fit_configs[first], seed=seed)  # the same for every candidate
    models = tuple(get_model(name) for name in fit_configs)
    wrench = tuple(fc.method.uses_wrench for fc in fit_configs.values())
    # On the host (call_padded's outputs): run_many slices them per chunk, and slicing
    # device arrays would compile small eager programs.
    drawn = programs.call_padded(programs.get(starts_many_lanes, models, fit_configs[first].restarts, wrench),
                                 keys, batch)
    return dict(zip(fit_configs, drawn))


def select_many(demos: Sequence[Demonstration], models: Sequence[str] | None = None, selector: str = DEFAULT_SELECTOR,
                config: SelectionConfig | None = None, seed: int = 0) -> list[Selection]:
    """Select a model for each demonstration; each candidate model is fitted to all of
    them in one batched call.  ``seed``: an int (the restart keys split from it), or
    one per demonstration (each then gets the restarts its own :func:`select` with that
    seed draws, so a recording's answer does not depend on what it is batched with).
    Demonstrations of different recordings keep their own noise models."""
    if selector not in SELECTORS:
        raise ValueError(f"unknown selector {selector!r}; expected one of {', '.join(SELECTORS)}")
    config = config or SelectionConfig()
    if models is not None:
        config = replace(config, models=tuple(models))
    candidates = config.candidates()
    demos = list(demos)
    notes = ()
    wrench = bool(demos) and any(has_wrench(d) for d in demos)
    if demos and not wrench:  # pose only: a wrench tally would be the kinematic one
        if selector in ("bic", "bic_kinematic"):
            selector, notes = "bic_kinematic", (POSE_ONLY_BIC_NOTE,)
        else:
            selector, notes = "penalized", (POSE_ONLY_NOTE,)
        config = replace(config, default_method="kinematic", methods={})
    fit_configs = {name: replace(config.fit, method=config.method_for(name)) for name in candidates}

    quiet = [wrench and has_wrench(d) and wrench_at_noise_level(d) for d in demos]

    def score(outcomes):
        fits = {m: with_noise(outcomes[m][0], demos, fit_configs[m].scales) for m in candidates}
        return [replace(_selection({m: fits[m][i] for m in candidates}, {m: outcomes[m][1][i] for m in candidates},
                                   selector, config, demos[i].noise, notes + ((QUIET_WRENCH_NOTE,) if quiet[i] else ()),
                                   demos[i], wrench and has_wrench(demos[i])),
                        noise_model=demos[i].noise)
                for i in range(len(demos))]

    outcomes = _fit_candidates(demos, candidates, fit_configs, config.metrics, seed, "select")
    selections = score(outcomes)
    if config.fit.scales.adaptive and wrench:
        # One noise model per recording for every candidate: the wrench noise is what the
        # chosen constraint leaves unexplained (cinfer_jax.data.noise; a wrong candidate's
        # residual holds reaction it does not model).  If that changes the scales the fits
        # used, every candidate is fitted again under it (the same programs: the noise is
        # an array in the batch); either way the scores are taken under it.
        demos, changed = refine_wrench_noise(demos, [[sel.fits[sel.model].residual_noise] for sel in selections])
        if changed:
            outcomes = _fit_candidates(demos, candidates, fit_configs, config.metrics, seed,
                                       "select (refit under the residual noise)")
        selections = score(outcomes)
    return selections


def _fit_candidates(demos, candidates, fit_configs, metric_config, seed, what) -> dict:
    """``{candidate: (fits, metrics)}`` of every candidate on every demonstration."""
    done: list[str] = []
    guesses = _all_guesses(demos, fit_configs, seed) if demos else {}

    def candidate(name):
        fitted, scored = fit_and_score(demos, name, fit_configs[name], metric_config, seed=seed,
                                       guesses=guesses.get(name))
        done.append(name)
        progress.step(f"{what}: fitted {name} ({len(done)}/{len(candidates)} models, {_count(len(demos), 'segment')})")
        return fitted, scored

    progress.step(f"{what}: fitting {_count(len(candidates), 'model')} to {_count(len(demos), 'segment')}")
    # Threads: one compiles or runs while the others trace (programs.map_threads).
    outcomes = dict(zip(candidates, programs.map_threads(candidate, candidates)))
    progress.done()
    return outcomes


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' * (n != 1)}"


def select(demo: Demonstration, models: Sequence[str] | None = None, selector: str = DEFAULT_SELECTOR,
           config: SelectionConfig | None = None, seed: int = 0) -> Selection:
    """Fit every candidate model to ``demo`` and select one (see module docstring)."""
    return select_many([demo], models, selector, config, seed)[0]


def fit_penalty(selections: Sequence[Selection], labels: Sequence[str],
                betas=np.linspace(0.0, 3.0, 31), gammas=np.linspace(0.0, 1.0, 21),
                counts: str = "effective", tie_break: str = "parsimony") -> tuple[float, float, float]:
    """Grid-search ``(beta, gamma)`` maximising penalised-selector accuracy on labelled
    selections; returns ``(beta, gamma, accuracy)`` (first best in grid order)."""
    kinematic = [likelihoods(s.kinematic_errors) for s in selections]
    best = (0.0, 0.0, -1.0)
    for beta, gamma in itertools.product(betas, gammas):
        acc = float(np.mean([penalized_choice(lik, beta, gamma, counts, tie_break) == y
                             for lik, y in zip(kinematic, labels)]))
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

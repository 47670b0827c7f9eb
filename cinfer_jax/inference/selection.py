"""Model selection by error tallying (paper Section VI).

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
unexplained (:func:`cinfer_jax.data.noise.update_wrench_noise`), and if that changes the
scales the fits used, all of them are fitted again under it.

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

import jax
import numpy as np

from cinfer_jax.core import progress
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.data.noise import (
    PAPER, WRENCH_SOURCES, NoiseModel, derived, estimate_noise, has_wrench, update_wrench_noise)
from cinfer_jax.data.noise import report as noise_report
from cinfer_jax.fitting.api import prepare_many, run_many, with_noise
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.objectives import ObjectiveScales, check_method, pose_sigmas
from cinfer_jax.fitting.results import (
    FitResult, best_restarts, chosen_restarts, make_results, summaries, summary_static)
from cinfer_jax.fitting.starts import starts_many_lanes
from cinfer_jax.inference.metrics import MetricConfig, SampleMetrics, batch_metrics
from cinfer_jax.jit import programs
from cinfer_jax.models.base import default_candidates, get_model

SELECTORS = ("combined", "kinematic", "penalized", "bic", "bic_kinematic")
# The default selector of select, infer, the CLI and the Hydra configs (the paper's
# experiments name theirs): the BIC, right on recordings from a generator written apart
# from this project where the paper's tallies were not (benchmarks/validation.py).
DEFAULT_SELECTOR = "bic"
TIE_BREAKS = ("parsimony", "order")
PARAM_COUNTS = ("effective", "paper")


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


def param_count(model: str, counts: str = "effective") -> int:
    """``chi(m)``: effective parameters, or the paper's count where it has one."""
    m = get_model(model)
    if counts == "paper" and m.paper_param_count is not None:
        return m.paper_param_count
    return m.num_effective_params


def penalized_scores(kinematic_likelihoods: Mapping[str, float], beta: float, gamma: float,
                     counts: str = "effective") -> dict[str, float]:
    """``beta DOF(m) + gamma chi(m) - ln L_kin(m)`` per model (lower is better)."""
    return {m: beta * get_model(m).dof + gamma * param_count(m, counts) - np.log(lik)
            for m, lik in kinematic_likelihoods.items()}


def penalized_choice(kinematic_likelihoods: Mapping[str, float], beta: float, gamma: float,
                     counts: str = "effective", tie_break: str = "parsimony") -> str:
    """``argmin_m beta DOF(m) + gamma chi(m) - ln L_kin(m)`` (ties: see :func:`pick`)."""
    scores = penalized_scores(kinematic_likelihoods, beta, gamma, counts)
    return pick({m: -v for m, v in scores.items()}, tie_break)[0]


def pick(scores: Mapping[str, float], tie_break: str = "parsimony") -> tuple[str, list[str]]:
    """``(best, tied)``: the highest score and the models tied with it (``[]`` if none).

    Equal to 1e-12 relative counts as a tie.  ``"parsimony"``: the tie goes to the model
    with fewer degrees of freedom (the most constrained model that explains the data as
    well: a relaxed constraint contains its rigid version, so on rigid data they tie,
    and the rigid one is the claim the data support), then fewer effective parameters,
    then the one listed first.  ``"order"``: the one listed first (the paper)."""
    if tie_break not in TIE_BREAKS:
        raise ValueError(f"unknown tie_break {tie_break!r}; expected one of {', '.join(TIE_BREAKS)}")
    names = list(scores)
    top = max(scores.values())
    tied = [m for m in names if scores[m] >= top - 1e-12 * max(1.0, abs(top))]
    if tie_break == "parsimony":
        tied.sort(key=lambda m: (get_model(m).dof, get_model(m).num_effective_params, names.index(m)))
    return tied[0], (tied if len(tied) > 1 else [])


def _argmax(lik: Mapping[str, float], tie_break: str = "parsimony") -> str:
    """Most likely model (ties: :func:`pick`)."""
    return pick(lik, tie_break)[0]


# -- BIC ----------------------------------------------------------------------------------

def residual_scales(scales: ObjectiveScales, noise: NoiseModel | None) -> tuple[float, float, float, float]:
    """``(length m, angle rad, force N, moment N m)``: the fit's effective noise scales on
    a recording with this noise estimate (:func:`cinfer_jax.fitting.objectives.effective_scales`
    on the host), the units the BIC residuals are measured in."""
    used = derived(noise if (scales.adaptive and noise is not None) else PAPER, scales)
    return used["length_scale"], used["angle_scale"], used["force_scale"], used["moment_scale"]


def bic_units(scales: ObjectiveScales, noise: NoiseModel | None) -> tuple[float, float, float, float]:
    """``(length m, angle rad, force N, moment N m)``: the per-axis standard deviations
    the BIC's Gaussian assumes.

    Pose: the recording's estimated per-axis noise (:func:`cinfer_jax.data.noise.estimate_noise`;
    :func:`cinfer_jax.fitting.objectives.pose_sigmas`, the same figures the pose residual's
    Mahalanobis distance is computed with).  Wrench: the sensor noise as the fits' residuals
    found it (:func:`cinfer_jax.data.noise.update_wrench_noise`: what the best-explaining
    candidate leaves, friction-direction error included) or as given; where no fit could
    tell (``"not estimated"``), the fit's effective scales (:func:`residual_scales`,
    0.3 N and 0.03 N m: the sensor noise plus the error of removing friction along an
    estimated direction of motion, see :mod:`cinfer_jax.fitting.objectives`)."""

    n = noise if noise is not None else NoiseModel()
    length, angle = (float(x) for x in pose_sigmas(scales, np.array([n.position, n.orientation])))
    force, moment = residual_scales(scales, noise)[2:]
    if scales.adaptive and n.force > 0.0 and n.moment > 0.0 and n.wrench_source in (
            WRENCH_SOURCES["residual"], WRENCH_SOURCES["given"]):
        force, moment = n.force, n.moment
    elif scales.adaptive and n.force > 0.0 and n.wrench_source != WRENCH_SOURCES["unknown"]:
        force = n.force  # one figure found (the moment's residual had no rank), the other the fit's scale
    return length, angle, force, moment


def standardized_errors(metrics: SampleMetrics, units) -> tuple[np.ndarray, np.ndarray]:
    """Per sample ``(z_kin, z_wrench)``: ``(D_r / length)^2 + (D_q / angle)^2`` and
    ``(|F_res| / force)^2 + (|N_res| / moment)^2`` (squared standardized residuals)."""
    length, angle, force, moment = units
    z_k = (np.asarray(metrics.d_r) / length) ** 2 + (np.asarray(metrics.d_q) / angle) ** 2
    if metrics.f_res is None:
        return z_k, np.zeros_like(z_k)
    z_w = (np.asarray(metrics.f_res) / force) ** 2 + (np.asarray(metrics.n_res) / moment) ** 2
    return z_k, z_w


def _spread_log_width(values: np.ndarray, unit: float) -> float:
    spread = float(np.sqrt(np.mean(np.var(values, axis=0)))) if len(values) > 1 else 0.0
    return np.log(max(np.sqrt(12.0) * spread / unit, 1e-300))


def log_widths(demo: Demonstration, units) -> tuple[float, float]:
    """``(ln W_pose, ln W_wrench)``: log prior widths, in noise-scale units, of one latent
    coordinate of the pose and of the wrench, and of the outlier box per dimension.

    A latent coordinate's uniform prior spans the recording: ``sqrt(12)`` x the spread
    (the width of a uniform with that standard deviation) of the positions (RMS over
    axes) over the length scale and of the orientations (RMS angle from the mean) over
    the angle scale; a coordinate may be either, so ``ln W_pose`` is the mean of the two
    logs.  Likewise forces and moments for ``ln W_wrench``.  Each log is floored at
    ``ln sqrt(2 pi)``, where a Gaussian inlier is no more likely than the uniform."""
    length, angle, force, moment = units
    floor = 0.5 * np.log(2.0 * np.pi)
    q = np.asarray(demo.quat, dtype=float)
    q = q * np.where(q @ q[0] < 0.0, -1.0, 1.0)[:, None]
    mean = q.mean(axis=0)
    mean = mean / max(np.linalg.norm(mean), 1e-300)
    angles = 2.0 * np.arccos(np.clip(np.abs(q @ mean), 0.0, 1.0))
    rot = np.log(max(np.sqrt(12.0) * float(np.sqrt(np.mean(angles**2))) / angle, 1e-300))
    pose = [_spread_log_width(np.asarray(demo.position, dtype=float), length), rot]
    wrench = [_spread_log_width(np.asarray(demo.force, dtype=float), force),
              _spread_log_width(np.asarray(demo.moment, dtype=float), moment)]
    return float(np.mean([max(floor, x) for x in pose])), float(np.mean([max(floor, x) for x in wrench]))


OUTLIER_FRACTION = 0.05


def moving_samples(demo: Demonstration, scales: ObjectiveScales, noise: NoiseModel | None) -> np.ndarray:
    """(n,) booleans: the samples whose wrench enters the BIC, those whose linear *or*
    angular speed is above the friction rest gate's threshold (``|v| > c_v`` or
    ``|omega| > c_w``, :func:`cinfer_jax.core.friction.rest_gate`: ``max(floor, 6 x`` the
    estimated velocity noise ``)``), where the gate passes more than half the velocity.
    (Both, as the first version asked, left a drawer or any pure translation without
    wrench evidence, exactly where the paper says the wrench tells rigid from relaxed.)

    Why: Coulomb friction is set-valued at rest.  Every candidate's friction law removes
    kinetic friction along the measured direction of motion (``(F . v^) v^``,
    ``(N . w^) w^``, the work about ``omega``); below the gate that direction is noise,
    the law removes nothing, and a static friction force of any direction up to the
    cone's bound is left in the residual of the models whose free directions it acts
    along.  A model with *fewer* free directions has that force in its reaction span
    instead and explains it with a multiplier, so at rest the wrench likelihood is not
    a comparison of like with like: it rewards the rigid model for the friction that no
    candidate models (a creeping axial_relaxed segment, most of its samples near rest,
    was chosen as axial, its wrench evidence outweighing the pose evidence; figures:
    benchmarks/README.md, cinfer_jax.inference.selection).  The subset depends on the
    measured velocities only, so it is the same data for every candidate and the scores
    stay comparable; the poses of every sample are always used."""
    used = derived(noise if (scales.adaptive and noise is not None) else PAPER)  # the objective's rest gate
    c_v, c_w = used["rest_linear_speed"], used["rest_angular_speed"]
    v = np.linalg.norm(np.asarray(demo.velocity, dtype=float), axis=-1)
    w = np.linalg.norm(np.asarray(demo.angular_velocity, dtype=float), axis=-1)
    return (v > c_v) | (w > c_w)


def _stats_terms(stats: np.ndarray, units) -> tuple[np.ndarray, np.ndarray]:
    """``(z_pose, z_wrench)`` per sample from a fit's residual statistics
    (:func:`cinfer_jax.fitting.objectives.residual_stats`) in the BIC's units: the pose's squared
    Mahalanobis distance from the constraint (every row's correlation and lever arm
    kept) and the wrench residual's squared norm in per-axis standard deviations."""
    _, _, force, moment = units
    return stats[:, 6], stats[:, 0] / force**2 + stats[:, 1] / moment**2


def bic_scores(metrics: Mapping[str, SampleMetrics], units, widths: tuple[float, float],
               wrench: bool = True, outlier_fraction: float = OUTLIER_FRACTION,
               moving: np.ndarray | None = None, stats: Mapping[str, np.ndarray] | None = None) -> tuple[dict, dict]:
    """``(with wrench, kinematic only)`` BIC log-evidence per model (higher is better).

    **Data and residuals.**  Per sample ``i`` the data are a pose (6-D) and, with a
    sensor, a wrench (6-D).  Model ``m`` explains the pose by its closest pose on the
    constraint (``D_r, D_q``, :mod:`cinfer_jax.inference.metrics`) and the wrench by the best
    constraint force ``Phi^T lam`` plus friction (residual norms ``|F_res|, |N_res|``),
    all at the fitted geometry.  Residuals are measured in per-axis standard deviations
    ``s`` (:func:`bic_units`: the recording's estimated noise for the pose, the residual
    noise of the chosen fit for the wrench), giving ``z = |r|^2 / s^2``.  With the fits'
    residual statistics (``stats``: ``{model: (n, 7)}``, ``FitResult.residual_stats``) the
    pose term is the Mahalanobis distance from the constraint in the pose noise's metric
    (:func:`cinfer_jax.fitting.objectives.residual_stats`: position and orientation noise each in
    its own units, the k x k covariance of the equations kept, so a contact point's lever
    arm costs what its noise predicts), not the closest pose's distance with metres and
    radians taken 1:1 (:func:`standardized_errors`, used without ``stats``).

    **Not adopted:** counting the friction rule's ``f`` fitted magnitudes per
    moving sample as latent coordinates (``(k + f) ln W``, a residual of ``6 - k - f``
    dimensions, from the rank of each sample's residual map) lowered selection accuracy
    on the outside recordings of 3.33 s: relaxed grips lost to the rigid point contact
    whose rule has no spin term (figures: benchmarks/README.md,
    cinfer_jax.inference.selection), as if the spin friction's magnitude were
    worth a latent coordinate's ``ln W - ln sqrt(2 pi)`` on every sample
    whether the body spins or not.  The wrench residual stays ``6 - k_eq`` dimensional.

    **Likelihood (robust).**  Each sample is, with probability ``1 - eps``, Gaussian
    about the model (per-axis standard deviation ``s``) and otherwise an outlier, uniform
    over the recording's extent (``eps`` = ``outlier_fraction``, 5 %).  This is the
    robust likelihood used; the fit's Cauchy M-estimator (``rho = ln(1 + z)``) was
    tried first and found unusable for selection: its tail is so light a penalty
    that a 1-DOF model "explained" every pose-only demonstration at the cost of
    ``ln z`` per sample (figures: benchmarks/README.md, cinfer_jax.inference.selection).
    The mixture's per-sample cost of an outlier is bounded, and the
    same for every model, so a slip or a free-space stretch cannot decide a selection.

    **Latent coordinates** (the statistics of geometric fitting: Kanatani's geometric
    AIC / MDL).  The closest pose has ``DOF(m)`` free coordinates per sample and the
    constraint force ``k_eq(m)`` multipliers, each fitted to one sample.  Profile
    likelihood over them always favours more of them (a relaxed constraint is never
    further from the data than its rigid version) and the BIC's ``ln n`` is wrong for a
    parameter of one observation, so each is integrated out under a uniform prior of
    width ``W`` (:func:`log_widths`).  Per sample, in units of ``s``::

        ln p_in  = -z_pose / 2 - (6 - DOF) ln sqrt(2 pi) - DOF ln W_pose
                   [- z_wrench / 2 - (6 - k_eq) ln sqrt(2 pi) - k_eq ln W_wrench]
        ln p_out = -6 ln W_pose [- 6 ln W_wrench]
        ln L_i   = ln((1 - eps) p_in + eps p_out)

    (the bracketed wrench terms with wrench, on the samples in motion only: ``moving``,
    (n,) booleans, :func:`moving_samples`; the other samples contribute their pose term,
    as without wrench; ``None``: all samples).  **Penalty**: ``-(k_m / 2) ln n``, ``k_m``
    the model's *effective* parameter count (:attr:`ConstraintModel.num_effective_params`),
    ``n`` the number of samples: each sample is one observation of the parameters (the
    rows of one sample are not independent observations of them).  The score is
    ``sum_i ln L_i - (k_m / 2) ln n``; :func:`posterior` turns scores into posterior model
    probabilities (equal priors).
    """
    c = 0.5 * np.log(2.0 * np.pi)
    w_pose, w_wrench = widths
    log_in_weight, log_out_weight = np.log1p(-outlier_fraction), np.log(outlier_fraction)
    with_wrench, kinematic = {}, {}
    for m, sample in metrics.items():
        model = get_model(m)
        z_k, z_w = standardized_errors(sample, units)
        dof, k_eq = model.dof, model.num_equations
        if stats is not None and stats.get(m) is not None:
            z_k, z_w = _stats_terms(np.asarray(stats[m], dtype=float)[:len(z_k)], units)
        n = max(len(z_k), 1)
        penalty = 0.5 * model.num_effective_params * np.log(n)
        kin_in = -0.5 * z_k - (6 - dof) * c - dof * w_pose
        kin_out = -6.0 * w_pose
        kinematic[m] = float(np.sum(np.logaddexp(log_in_weight + kin_in, log_out_weight + kin_out))) - penalty
        if wrench:
            both_in = kin_in - 0.5 * z_w - (6 - k_eq) * c - k_eq * w_wrench
            both_out = kin_out - 6.0 * w_wrench
            both = np.logaddexp(log_in_weight + both_in, log_out_weight + both_out)
            if moving is not None:
                pose = np.logaddexp(log_in_weight + kin_in, log_out_weight + kin_out)
                both = np.where(np.asarray(moving, dtype=bool)[:len(both)], both, pose)
            with_wrench[m] = float(np.sum(both)) - penalty
        else:
            with_wrench[m] = kinematic[m]
    return with_wrench, kinematic


def posterior(scores: Mapping[str, float]) -> dict[str, float]:
    """Posterior model probabilities from log-evidences (equal priors): a softmax."""
    names = list(scores)
    v = np.array([scores[m] for m in names], dtype=float)
    v = np.exp(v - np.max(v))
    v = v / v.sum()
    return {m: float(x) for m, x in zip(names, v)}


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
    summary, scored = (jax.tree_util.tree_map(np.asarray, out) for out in programs.get(
        _summaries_and_metrics, model, *summary_static(fit_config), metric_config)(chosen.params, batch, chosen.weights))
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
    drawn = programs.get(starts_many_lanes, models, fit_configs[first].restarts, wrench)(keys, batch)
    # On the host: run_many slices them per chunk, and slicing device arrays would
    # compile small eager programs.
    return dict(zip(fit_configs, jax.tree_util.tree_map(np.asarray, drawn)))


def select_many(demos: Sequence[Demonstration], models: Sequence[str] | None = None, selector: str = DEFAULT_SELECTOR,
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
    wrench = bool(demos) and any(has_wrench(d) for d in demos)
    if demos and not wrench:  # pose only: a wrench tally would be the kinematic one
        if selector in ("bic", "bic_kinematic"):
            selector, notes = "bic_kinematic", (POSE_ONLY_BIC_NOTE,)
        else:
            selector, notes = "penalized", (POSE_ONLY_NOTE,)
        config = replace(config, default_method="kinematic", methods={})
    fit_configs = {name: replace(config.fit, method=config.method_for(name)) for name in candidates}

    def score(outcomes):
        fits = {m: with_noise(outcomes[m][0], demos, fit_configs[m].scales) for m in candidates}
        return [_selection({m: fits[m][i] for m in candidates}, {m: outcomes[m][1][i] for m in candidates},
                           selector, config, estimate_noise(demos[i]), notes, demos[i], wrench and has_wrench(demos[i]))
                for i in range(len(demos))]

    outcomes = _fit_candidates(demos, candidates, fit_configs, config.metrics, seed, "select")
    selections = score(outcomes)
    if config.fit.scales.adaptive and wrench:
        # One noise model per recording for every candidate: the wrench noise is what the
        # chosen constraint leaves unexplained (cinfer_jax.data.noise; a wrong candidate's
        # residual holds reaction it does not model).  If that changes the scales the fits
        # used, every candidate is fitted again under it (the same programs: the noise is
        # an array in the batch); either way the scores are taken under it.
        if update_wrench_noise(demos, [[sel.fits[sel.model].residual_noise] for sel in selections]):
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
        progress.step(f"{what}: fitted {name} ({len(done)}/{len(candidates)} models, {len(demos)} segments)")
        return fitted, scored

    progress.step(f"{what}: fitting {len(candidates)} models to {len(demos)} segments")
    # Threads: one compiles or runs while the others trace (programs.map_threads).
    outcomes = dict(zip(candidates, programs.map_threads(candidate, candidates)))
    progress.done()
    return outcomes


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

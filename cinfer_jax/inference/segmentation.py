"""Segmentation by force thresholding (and, by default, changepoints inside force runs),
the constraint null hypothesis, and end-to-end inference (paper Section VII).

1. **Threshold.**  ``|F|`` smoothed over 5 samples is compared with a threshold; by
   default twice the noise magnitude of the recording itself, ``2 sqrt(3) sigma_F``, with
   ``sigma_F`` estimated robustly from second differences of the force (1.4826 MAD / sqrt 6;
   a smooth contact force barely changes in 1/60 s, white noise does).  Contiguous runs
   above it are candidate segments; runs of five samples or fewer are discarded, and a
   drop below it as short does not end a run.  Where the force's own variation inflates
   that noise figure (no run, or fragments), a fit of the doubtful span gives the
   sensor's instead (:func:`contact_runs`).
   With ``segmentation="changepoint"`` (the default) each run is further cut where the
   constraint changes while the force stays on (:mod:`cinfer_jax.inference.changepoint`: a
   grid search by the best candidate's robust fit cost, a loaded carry among the
   hypotheses, plus a BIC-like penalty per piece); ``"force"`` keeps the paper's runs as
   they are (the paper's experiments keep it: :class:`cinfer_jax.studies.paper.SituatedStudyConfig`).
   Why the default: on contiguous constraints, the outside composites and the long
   recording only changepoints find the constraints, and on the espresso study it is now
   as good as ``"force"`` (48/48 with no extraneous piece kept either way; before the
   carry hypothesis, fragments of a lifted cup's carry were kept as axial-relaxed;
   figures: docs/segmentation.md).
2. **Selection** of every candidate model for every segment (:mod:`cinfer_jax.inference.selection`).
3. **Null hypothesis.**  For the selected model, each metric's per-sample tallies
   ``V_r, V_q, V_f, V_n`` (the selection thresholds, which sit above the noise); if any
   metric's share of tallied samples exceeds 75 %, the segment is rejected as a false
   positive (e.g. carrying an object while accelerating).  Adjacent rejected pieces
   of one run are reported as one rejected span (a carry is no constraint at all, so
   the changepoint search may cut it where different models fit its parts least badly).
4. **A kept piece earns its constraint**: explained by its best model
   (:attr:`cinfer_jax.inference.selection.Selection.explained`, else ``"unexplained"``), every
   item identified within :data:`PIECE_LIMITS` (else ``"unidentified"``), and, with
   changepoints, its boundaries supported by the BIC evidence
   (:func:`merge_unearned_boundaries`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from cinfer_jax.core import progress
from cinfer_jax.data.batch import stack_batches
from cinfer_jax.data.demonstration import Demonstration, RecordingWarning, find_gaps, split_runs
from cinfer_jax.data.noise import MULTIPLES, SCALES, WRENCH_SOURCES, has_wrench, with_noise_model
from cinfer_jax.data.noise import report as noise_report
from cinfer_jax.fitting.objectives import Method
from cinfer_jax.fitting.results import FitResult, with_uncertainty
from cinfer_jax.inference.changepoint import Boundary, ChangepointConfig, run_changepoints, split_runs_at
from cinfer_jax.inference.contact import _second_difference_sigma, estimate_force_noise, force_segments  # noqa: F401
from cinfer_jax.inference.grouping import group_constraints
from cinfer_jax.inference.metrics import SampleMetrics
from cinfer_jax.inference.selection import DEFAULT_SELECTOR, LIKELIHOOD_KINDS, SELECTORS, Selection, SelectionConfig, evidence, select_many, unexplained_message, widths_of
from cinfer_jax.inference.tallying import tallies
from cinfer_jax.models.base import get_model

METRIC_NAMES = ("position", "orientation", "force", "moment")
SEGMENTATIONS = ("force", "changepoint")


@dataclass(frozen=True)
class InferenceConfig:
    """force_threshold: N (None: twice the recording's noise magnitude).
    min_segment_samples: shorter segments are discarded (paper: five or fewer).
    null_share: reject when any metric's tallied share exceeds this (paper: 75 %).
    segmentation: ``"changepoint"`` (default: force runs also cut where the constraint
    changes, see :mod:`cinfer_jax.inference.changepoint`) or ``"force"`` (the force runs
    only, the paper's).
    changepoint: its grid, penalty and window fits."""

    force_threshold: float | None = None
    min_segment_samples: int = 6
    null_share: float = 0.75
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    selector: str = DEFAULT_SELECTOR
    segmentation: str = "changepoint"
    changepoint: ChangepointConfig = field(default_factory=ChangepointConfig)

    def __post_init__(self):
        if self.segmentation not in SEGMENTATIONS:
            raise ValueError(f"unknown segmentation {self.segmentation!r}; expected one of {', '.join(SEGMENTATIONS)}")


@dataclass(frozen=True)
class Segment:
    start_index: int
    end_index: int  # exclusive
    start_time: float
    end_time: float
    model: str
    likelihoods: dict
    geometry: dict
    selection: Selection
    # The chosen fit with its standard errors and covariance (at the selection's
    # parameters, :func:`piece_identification`); None where they were not computed.
    fit: FitResult | None = field(default=None, repr=False)

    @property
    def uncertainty(self) -> dict:
        """The chosen fit's standard errors (``normal_deg``, ``offset_mm``, ...)."""
        return dict(self.fit.uncertainty) if self.fit is not None else {}

    def to_dict(self) -> dict:
        return {"start_index": self.start_index, "end_index": self.end_index, "start_time": self.start_time,
                "end_time": self.end_time, "model": self.model, "tie": self.selection.tie,
                "selector": self.selection.selector, "likelihoods": self.likelihoods,
                "likelihood_kind": LIKELIHOOD_KINDS[self.selection.selector],
                "quality": dict(self.selection.fits[self.model].quality),
                "geometry": {k: np.asarray(v).tolist() for k, v in self.geometry.items()},
                "uncertainty": self.uncertainty}


@dataclass(frozen=True)
class Rejected:
    start_index: int
    end_index: int
    reason: str
    model: str | None = None
    kind: str = "null_hypothesis"  # or "unexplained": the best candidate explains it poorly

    def to_dict(self) -> dict:
        return {"start_index": self.start_index, "end_index": self.end_index, "reason": self.reason,
                "kind": self.kind, "best": self.model}


@dataclass(frozen=True)
class Inference:
    segments: list
    rejected: list
    force_threshold: float
    noise: dict = field(default_factory=dict)
    boundaries: list = field(default_factory=list)  # changepoint Boundary s between the final pieces
    segmentation: str = "changepoint"
    force_threshold_source: str = "differences"  # a key of THRESHOLD_SOURCES
    # the search's boundaries that merge_unearned_boundaries joined away
    joined_boundaries: list = field(default_factory=list)
    # The segments' constraints with repeats recognised (cinfer_jax.inference.grouping):
    # one Constraint per distinct constraint, its occurrences and pooled geometry.
    constraints: list = field(default_factory=list)

    @property
    def explained(self) -> bool:
        """False when no constraint was kept and some contact piece was rejected because
        no candidate explains it (not merely by the null hypothesis, which rejects carries
        by design): the recording's answer is then "nothing explains this"."""
        return bool(self.segments) or not any(r.kind == "unexplained" for r in self.rejected)

    @property
    def unexplained_fraction(self) -> float:
        """The share of the contact pieces' samples in pieces no candidate explains."""
        spans = [(p.start_index, p.end_index) for p in (*self.segments, *self.rejected)]
        total = sum(b - a for a, b in spans)
        bad = sum(r.end_index - r.start_index for r in self.rejected if r.kind == "unexplained")
        return bad / total if total else 0.0

    def to_dict(self) -> dict:
        return {"explained": self.explained,
                "segments": [s.to_dict() for s in self.segments], "rejected": [r.to_dict() for r in self.rejected],
                "boundaries": [b.to_dict() for b in self.boundaries],
                "joined_boundaries": [b.to_dict() for b in self.joined_boundaries],
                "constraints": [c.to_dict() for c in self.constraints], "segmentation": self.segmentation,
                "force_threshold": self.force_threshold,
                "force_threshold_source": THRESHOLD_SOURCES[self.force_threshold_source], "noise": self.noise}


def _tally_shares(selection: Selection, config: InferenceConfig, model: str | None = None,
                  part: slice = slice(None)) -> np.ndarray:
    """(4,) shares of the samples of ``part`` whose metric exceeds its threshold under
    ``model``'s fit (default: the chosen one), with the selection's own thresholds."""
    thresholds = config.selection.thresholds
    if selection.noise.get("thresholds"):
        thresholds = replace(thresholds, adaptive=False, **{k: v for k, v in selection.noise["thresholds"].items()})
    metrics = selection.metrics[model or selection.model]
    return tallies(SampleMetrics(*(None if x is None else np.asarray(x)[part] for x in metrics)), thresholds).mean(axis=0)


def null_hypothesis(selection: Selection, config: InferenceConfig) -> str | None:
    """The rejection reason, or None if the selected model explains the segment."""
    shares = _tally_shares(selection, config)
    worst = int(np.argmax(shares))
    if shares[worst] > config.null_share:
        return (f"null hypothesis: {shares[worst]:.0%} of samples exceed the {METRIC_NAMES[worst]} threshold "
                f"for the best model ({selection.model})")
    return None


# What a kept piece's fit must determine to count as a constraint, per unit of its items'
# standard errors (:mod:`cinfer_jax.fitting.uncertainty`): a direction to 5 deg, a point, offset or
# length to 10 mm, a pitch to 1 mm/rad.  Chosen as the level at which "where" is answered
# at all for a hand-held tool, before any evaluation; the structural test (an item the
# data do not determine) is the fit's own ``unidentified`` list.
PIECE_LIMITS = {"deg": 5.0, "mm": 10.0, "": 1e-3}


def _selector_choosing(selection: Selection, model: str, selectors) -> str:
    """A selector (of ``selectors``, else the selection's own) that chose ``model``."""
    return next((k for k in selectors if selection.choices.get(k) == model), selection.selector)


def piece_identification(demo: Demonstration, pieces, selections, config: InferenceConfig,
                         selectors=(DEFAULT_SELECTOR,)) -> dict:
    """``{(start, end, model): reason}`` of :func:`_identification`."""
    return _identification(demo, pieces, selections, config, selectors)[0]


def _identification(demo: Demonstration, pieces, selections, config: InferenceConfig,
                    selectors=(DEFAULT_SELECTOR,)) -> tuple[dict, dict]:
    """``{(start, end, model): reason}`` for the pieces whose chosen fit does not identify
    its constraint: an item the data do not determine (the fit's ``unidentified``), or a
    standard error over :data:`PIECE_LIMITS`.  The standard errors are those of the
    selection's own fits (which skip them), computed at their parameters for all pieces
    that chose a model in one summary program (:func:`cinfer_jax.fitting.results.with_uncertainty`).
    Also returns ``{(start, end, model): the fit with its uncertainty}``."""

    groups: dict = {}
    for (a, b), sel in zip(pieces, selections):
        for name in {sel.choices.get(k, sel.model) for k in selectors} | {sel.model}:
            # Only pieces that would otherwise be kept (past the null hypothesis, explained).
            if null_hypothesis(sel.as_selector(_selector_choosing(sel, name, selectors)), config) is None \
                    and not sel.fits[name].poor:
                groups.setdefault(name, []).append(((a, b), sel.fits[name]))
    out, fitted = {}, {}
    for name, entries in groups.items():
        spans, chosen = [s for s, _ in entries], [f for _, f in entries]
        fit_config = replace(config.selection.fit, method=Method.parse(chosen[0].method))
        fits = with_uncertainty(get_model(name), fit_config, stack_batches([demo[a:b] for a, b in spans]), chosen)
        for (a, b), fit in zip(spans, fits):
            fitted[(a, b, name)] = fit
            unc = fit.uncertainty
            over = [f"{k} {v:.3g}" for k, v in unc.items() if k != "unidentified" and np.isfinite(v)
                    and v > PIECE_LIMITS[k.rsplit("_", 1)[-1] if k.rsplit("_", 1)[-1] in PIECE_LIMITS else ""]]
            if unc.get("unidentified"):
                out[(a, b, name)] = (f"not identified: the data do not determine {', '.join(unc['unidentified'])} "
                                     f"of the best model ({name})")
            elif over:
                limits = ", ".join(f"{v:g} {u or 'm/rad'}" for u, v in PIECE_LIMITS.items())
                out[(a, b, name)] = (f"not identified: standard errors {', '.join(over)} over the limits ({limits}) "
                                     f"for the best model ({name})")
    return out, fitted


def _one_explains_both(joined: Selection, models, split: int, config: InferenceConfig, lapse: int = 0) -> str | None:
    """The first of ``models`` (the joined span's choice, the two pieces' own) whose fit
    to the joined span explains it (not poor) and passes the null hypothesis on *each*
    piece alone (no metric's tallied share over ``config.null_share`` left of ``split``
    or right of ``split + lapse``), else None.  ``lapse``: samples between the pieces
    where the force fell below the threshold; their poses must pass too (the position
    and orientation tallies: a tool lifted off and put back leaves the constraint there,
    while a contact force passing near zero does not move it)."""
    for name in dict.fromkeys(models):
        fit = joined.fits.get(name)
        if fit is None or fit.poor or name not in joined.metrics:
            continue
        shares = [_tally_shares(joined, config, name, part) for part in (slice(0, split), slice(split + lapse, None))]
        if lapse:  # the lapse's poses only: its force is below the threshold by definition
            shares.append(_tally_shares(joined, config, name, slice(split, split + lapse))[:2])
        if all(np.max(s) <= config.null_share for s in shares):
            return name
    return None


def merge_unearned_boundaries(demo: Demonstration, pieces, selections, config: InferenceConfig, seed: int = 0,
                              lapse_samples: int = 0):
    """``(pieces, selections)`` with the unearned boundaries joined (:func:`_merge_unearned`)."""
    return _merge_unearned(demo, pieces, selections, config, seed, lapse_samples)[:2]


def under_noise_of(demo: Demonstration, selections) -> Demonstration:
    """``demo`` under the noise model its pieces' latest selection was scored under (one
    :func:`select_many` over slices of one recording pools them into one model); ``demo``
    itself where there is none.  How an inference carries the wrench noise its fits
    found from one stage to the next, as a value."""
    selections = [s for s in selections if s is not None and s.noise_model is not None]
    return with_noise_model(demo, selections[0].noise_model) if selections else demo


def _merge_unearned(demo: Demonstration, pieces, selections, config: InferenceConfig, seed: int = 0,
                    lapse_samples: int = 0):
    """Join neighbouring pieces whose boundary the selection's own likelihood does not
    support: where the best model of the two joined has at least the BIC evidence of the
    two apart, less a changepoint's own cost (half a log sample count: one parameter),
    all three scored with the joined samples' prior widths (:func:`cinfer_jax.inference.selection.evidence`),
    or where the joined span's own choice or one of the two pieces' models, fitted to the
    joined span, passes the paper's null hypothesis on each piece alone
    (:func:`_one_explains_both`, the joined span's choice tried first): the boundary then
    has no evidence in the paper's own test.  Why the second: over a short piece a smooth path
    satisfies a *nested* constraint within the noise (any smooth curve is locally a
    circle), and the BIC scores that coincidence as a constraint, since it takes samples
    as independent (on the espresso study the end of a planar-relaxed slide was kept as
    axial-relaxed, the circle's axis along the plane's normal; figures:
    benchmarks/README.md, cinfer_jax.inference.segmentation).  At ten times the outside
    recordings' noise the same holds for the more constrained models: a point sliding on
    a plane for 10 s was cut into pieces each straight within 3 mm and kept as prismatic
    and point-on-line pieces, their lines differing, and a planar-relaxed slide into nine
    pieces joined as axial-relaxed (the first piece's model, a circle of large radius,
    passed on both), though the joined span's own selection was the plane: hence the
    joined span's choice is tried first and is itself a candidate.  A true change
    fails it: a ruler's side force is no point-on-plane reaction, a drawer's turn no
    prismatic motion and its side force no planar reaction.
    Only pieces that would each be kept (past the null hypothesis, explained) are joined:
    a carry joined to a constraint would stretch it.  Why: the changepoint search scores
    windows on subsamples with its own penalty, and pieces it cut at a constraint's end
    were kept as constraints of their own (on an outside long recording; figures:
    benchmarks/README.md, cinfer_jax.inference.segmentation).  Repeated until no
    neighbours join; every pair of a round in one :func:`select_many`.  Returns
    ``(pieces, selections, demo)``, ``demo`` under the noise model the last round's
    fits found (:func:`under_noise_of`).

    Pieces of two force runs separated by a **lapse** shorter than ``lapse_samples`` (a
    drop of the force below the threshold, no gap in the recording) are joined by the
    second rule only, the lapse's poses tested too (:func:`_one_explains_both`): their
    BIC evidences are of different samples.  Why: a steady hand's contact force passes
    near zero now and then (an outside smooth cylindrical recording in contact for 10 s
    had a 9-sample dip and was reported in three pieces); a tool lifted off its
    constraint and put back leaves the constraint's poses, and a drop as long as a piece
    the changepoint search resolves is left to the paper's reading (two contacts)."""
    pieces, selections = list(pieces), list(selections)

    def kept(sel):  # a piece that would be kept as a constraint (a carry is never joined to one)
        return null_hypothesis(sel, config) is None and sel.explained

    gaps = find_gaps(demo.time)

    def lapse(k):  # samples of force below the threshold between pieces k and k + 1 (0: touching; -1: apart)
        b, b2 = pieces[k][1], pieces[k + 1][0]
        if np.any((gaps >= b) & (gaps <= b2)):  # a gap in the recording: a segment never spans one
            return -1
        return b2 - b if b2 == b or b2 - b < lapse_samples else -1

    for _ in range(8):
        pairs = [k for k in range(len(pieces) - 1)
                 if lapse(k) >= 0 and kept(selections[k]) and kept(selections[k + 1])]
        if not pairs:
            break
        joined = select_many([demo[pieces[k][0]:pieces[k + 1][1]] for k in pairs], selector=selections[0].selector,
                             config=config.selection, seed=seed)
        demo = under_noise_of(demo, joined)
        gains = []
        for k, sel in zip(pairs, joined):
            (a, b), (b2, c) = pieces[k], pieces[k + 1]
            if b2 == b:
                widths = widths_of(demo[a:c], config.selection)  # one prior for both: evidences then add
                apart = (evidence(selections[k], demo[a:b], widths, config.selection)
                         + evidence(selections[k + 1], demo[b:c], widths, config.selection) - 0.5 * np.log(c - a))
                gain = evidence(sel, demo[a:c], widths, config.selection) - apart
            else:  # across a lapse the evidences are of different samples: the paper's test alone
                gain = -np.inf
            one = _one_explains_both(sel, (sel.model, selections[k].model, selections[k + 1].model), b - a, config,
                                     b2 - b)
            if one is not None:  # no evidence of a change in the paper's own test: join under that model
                sel, gain = replace(sel, model=one), max(gain, 0.0)
            gains.append((gain, k, sel))
        merged, used = False, set()
        for gain, k, sel in sorted(gains, key=lambda g: -g[0]):  # the best-supported joins first
            if gain < 0.0 or k in used or k + 1 in used:
                continue
            used |= {k, k + 1}
            pieces[k] = (pieces[k][0], pieces[k + 1][1])
            selections[k] = sel
            pieces[k + 1] = selections[k + 1] = None
            merged = True
        pieces = [p for p in pieces if p is not None]
        selections = [s for s in selections if s is not None]
        if not merged:
            break
    return pieces, selections, demo


def infer(demo: Demonstration, models=None, config: InferenceConfig | None = None, seed: int = 0,
          segmentation: str | None = None) -> Inference:
    """Which constraints occur in a recording, when, and where.

    ``segmentation`` (``"changepoint"`` or ``"force"``) overrides ``config.segmentation``."""
    config = config or InferenceConfig()
    return infer_selectors(demo, models, config, seed, (config.selector,), segmentation)[config.selector]


def infer_many(demos, models=None, config: InferenceConfig | None = None, seed: int = 0,
               segmentation: str | None = None) -> list[Inference]:
    """:func:`infer` of each recording, in one process: the programs are built or loaded
    by the first and reused by the others, which pay run time only."""
    return [infer(d, models, config, seed, segmentation) for d in demos]


def infer_selectors(demo: Demonstration, models=None, config: InferenceConfig | None = None, seed: int = 0,
                    selectors=SELECTORS, segmentation: str | None = None) -> dict[str, Inference]:
    """:func:`infer` under several selectors from one fit of every candidate to every
    segment (the selector changes the chosen model, and with it the null hypothesis,
    not the fits): ``{selector: Inference}``."""
    config = config or InferenceConfig()
    for name in selectors:
        if name not in SELECTORS:
            raise ValueError(f"unknown selector {name!r}; expected one of {', '.join(SELECTORS)}")
    if models is not None:
        config = replace(config, selection=replace(config.selection, models=tuple(models)))
    if segmentation is not None:
        config = replace(config, segmentation=segmentation)
    candidates = config.selection.candidates()  # unknown model names fail before any work
    runs, threshold, source, provisional, demo = _contact_runs(demo, config, selectors[0], seed)
    whole = demo.noise
    noise = noise_report(whole, adaptive=config.selection.thresholds.adaptive)
    if not runs:
        _warn_no_contact(demo, threshold, source, config)
        return {name: Inference([], [], threshold, noise, segmentation=config.segmentation,
                                force_threshold_source=source) for name in selectors}
    progress.step(f"infer: {len(runs)} force-contact segment{'s' * (len(runs) != 1)} in {demo.duration:.1f} s")
    boundaries: list[Boundary] = []
    joined: list[Boundary] = []
    pieces = runs
    if config.segmentation == "changepoint":
        cuts = run_changepoints(demo, runs, whole, candidates, lambda m: "wrench", config.changepoint, seed=seed)
        boundaries = [b for run in cuts for b in run]
        pieces = split_runs_at(runs, cuts)
    # Slices: the whole recording's noise model.  A piece the provisional fit already
    # selected (the whole recording, found as one run) is not selected again.
    todo = [p for p in pieces if p not in provisional]
    fresh = dict(zip(todo, select_many([demo[a:b] for a, b in todo], selector=selectors[0],
                                       config=config.selection, seed=seed))) if todo else {}
    selections = [fresh[p] if p in fresh else provisional[p] for p in pieces]
    demo = under_noise_of(demo, list(fresh.values()))
    if config.segmentation == "changepoint":
        lapse = int(round(config.changepoint.min_piece_s * demo.sample_rate))
        pieces, selections, demo = _merge_unearned(demo, pieces, selections, config, seed, lapse)
        starts = {a for a, _ in pieces}
        joined = [b for b in boundaries if b.index not in starts]
        boundaries = [b for b in boundaries if b.index in starts]
    identified, fitted = _identification(demo, pieces, selections, config, selectors)
    # The wrench noise as the segments' fits found it (cinfer_jax.data.noise).
    noise = noise_report(demo.noise, adaptive=config.selection.thresholds.adaptive)
    out = {}
    for name in selectors:
        segments, rejected = [], []
        for (a, b), sel in zip(pieces, selections):
            if sel.selector != name and name in sel.choices and selectors[0] == sel.selector:
                sel = sel.as_selector(name)
            # The null hypothesis (a tallied metric over its share: a carry), else the
            # selection's own verdict (the best candidate explains the piece poorly).
            reason, kind = null_hypothesis(sel, config), "null_hypothesis"
            if reason is None and not sel.explained:
                poor = sel.fits[sel.model].quality.get("poor_fraction", float("nan"))
                reason, kind = unexplained_message(sel.model, poor, "piece"), "unexplained"
            if reason is None and identified.get((a, b, sel.model)):
                reason, kind = identified[(a, b, sel.model)], "unidentified"
            if reason:
                if rejected and rejected[-1].end_index == a and rejected[-1].kind == kind:  # one span, not its pieces
                    rejected[-1] = replace(rejected[-1], end_index=b)
                else:
                    rejected.append(Rejected(a, b, reason, sel.model, kind))
            else:
                segments.append(Segment(a, b, float(demo.time[a]), float(demo.time[b - 1]), sel.model,
                                        sel.likelihoods, sel.fits[sel.model].geometry, sel,
                                        fitted.get((a, b, sel.model))))
        constraints = group_constraints([s.model for s in segments], [s.geometry for s in segments],
                                        [s.fit.covariance.get("geometry") if s.fit else None for s in segments])
        out[name] = Inference(segments, rejected, threshold, noise, boundaries, config.segmentation, source, joined,
                              constraints)
    return out


THRESHOLD_SOURCES = {
    "given": "given (force_threshold)",
    "sensor": "twice the given sensor noise",
    "differences": "twice the noise of the force's second differences",
    "residual": "twice the sensor noise a fit of the whole recording leaves (its force's second differences "
                "held the contact force's own variation)",
    "outside": "twice the noise of the force's second differences outside the contact spans (a fit of those "
               "cannot estimate it: the chosen model explains every force component; within them the second "
               "differences held the contact force's own variation)",
    "assumed": "twice the objective's assumed sensor noise (the chosen model explains every force component, "
               "so the fit cannot estimate it; the force's second differences held the contact force's own variation)",
}
# The per-axis sensor noise the objective's constant force scale stands for (0.075 N):
# what the fits assume where the wrench noise is not estimated (cinfer_jax.data.noise).
ASSUMED_FORCE_NOISE = SCALES["force"] / MULTIPLES["force_scale"]


def contact_runs(demo: Demonstration, config: InferenceConfig, selector: str = DEFAULT_SELECTOR, seed: int = 0):
    """``(runs, threshold, source, provisional)`` of :func:`_contact_runs`."""
    return _contact_runs(demo, config, selector, seed)[:4]


def _contact_runs(demo: Demonstration, config: InferenceConfig, selector: str = DEFAULT_SELECTOR, seed: int = 0):
    """``(runs, threshold, source, provisional, demo)``: the force runs, the threshold (N), where
    it came from (a key of :data:`THRESHOLD_SOURCES`) and ``{(a, b): Selection}`` of the
    provisional fits whose span is a run (not selected again).

    The paper's threshold is "twice the measurement noise of the system": the sensor's.
    Given (``force_threshold``, or a force figure by :func:`cinfer_jax.data.noise.with_given_noise`)
    it is used.  Otherwise the force's second differences estimate it, which is right
    only where the contact force is smooth.  A contact force that varies from sample to
    sample (chatter, stick-slip, a joint with play) inflates them: on the outside
    recordings in contact throughout with such forces the threshold was 7.3-8.6 N against
    a median force of 4.3 N, and no run was found (32 of 63 recordings); on the project's
    own generator the run broke into fragments.  From the force alone that cannot be told
    from no contact and a noisier sensor.  So where the threshold leaves **no run**, or
    **fragments** (a crossing shorter than ``min_segment_samples``, or a gap as short,
    which the smoothed noise of a smooth force never makes), the candidates are fitted to
    the spans in question (:func:`_doubtful_spans`: the whole recording; or the hull of
    the crossings, then the stretch that holds it), and the sensor noise is what the chosen constraint leaves unexplained (:func:`cinfer_jax.data.noise.residual_noise`,
    the fits' own estimate; a wrong or unexplained model's residual holds reaction it does
    not model, so it errs high).  The threshold is lowered only where the second
    differences' figure is over twice that (over 3/4 of its variance is then not the
    sensor's): without contact the two are the same figure, the force being the noise.
    Where the chosen model explains every force component (prismatic, axial: no residual
    rank), the second differences of the force outside the spans (free motion, where the
    force is the noise) give the figure; where the spans leave too little outside, the
    figure the fits assume, :data:`ASSUMED_FORCE_NOISE`, if the chosen model explains the
    recording (:attr:`Selection.explained`: a hand moving freely is explained by none).
    ``demo``: the recording under the noise model those fits found (the input's where
    none ran)."""
    if config.force_threshold is not None:
        runs, threshold = force_segments(demo, config.force_threshold, config.min_segment_samples)
        return runs, threshold, "given", {}, demo
    noise = demo.noise
    if noise.wrench_source == WRENCH_SOURCES["given"] and noise.force > 0.0:
        runs, threshold = force_segments(demo, 2.0 * np.sqrt(3.0) * noise.force, config.min_segment_samples)
        return runs, threshold, "sensor", {}, demo
    runs, threshold = force_segments(demo, None, config.min_segment_samples)
    if not has_wrench(demo):
        return runs, threshold, "differences", {}, demo
    for spans in _doubtful_spans(demo, runs, threshold, config.min_segment_samples):
        found, demo = _sensor_noise(demo, spans, bool(runs), config, selector, seed)
        if found is None:
            continue
        sigma, source, selections = found
        lowered = 2.0 * np.sqrt(3.0) * sigma
        if 0.0 < lowered < 0.5 * threshold:
            lowered_runs, lowered = force_segments(demo, lowered, config.min_segment_samples)
            return lowered_runs, lowered, source, dict(zip(spans, selections)), demo
    return runs, threshold, "differences", {}, demo


def _sensor_noise(demo: Demonstration, spans, fragments: bool, config: InferenceConfig, selector: str, seed: int):
    """``((sigma N per axis, source, selections) or None where nothing tells, demo)``
    from a fit of the candidates to ``spans`` (:func:`_contact_runs`); ``demo`` under the
    noise model the fits found."""
    what = "force runs in fragments" if fragments else "no force run"
    progress.step(f"infer: {what}; fitting {len(spans)} span(s) for the sensor noise")
    selections = select_many([demo[a:b] for a, b in spans], selector=selector, config=config.selection, seed=seed)
    demo = under_noise_of(demo, selections)
    residual = [sel.fits[sel.model].residual_noise.get("force", float("nan")) for sel in selections]
    outside = _noise_outside(demo.force, spans, config.min_segment_samples)
    if any(np.isfinite(r) for r in residual):
        return (demo.noise.force, "residual", selections), demo  # pooled over the spans that tell
    if outside is not None:
        return (outside, "outside", selections), demo
    if all(sel.explained for sel in selections):
        return (ASSUMED_FORCE_NOISE, "assumed", selections), demo
    return None, demo


def _noise_outside(force: np.ndarray, spans, min_samples: int) -> float | None:
    """The force noise (N per axis) from the second differences of the samples outside
    ``spans`` (free motion: the force there is the sensor's noise, or a carried load,
    which is smooth), or None where fewer than ``4 min_samples`` second differences lie
    wholly outside."""
    outside = np.ones(len(force), dtype=bool)
    for a, b in spans:
        outside[a:b] = False
    whole = outside[2:] & outside[1:-1] & outside[:-2]
    if whole.sum() < 4 * min_samples:
        return None
    return _second_difference_sigma((force[2:] - 2.0 * force[1:-1] + force[:-2])[whole])


def _doubtful_spans(demo: Demonstration, runs, threshold: float, min_samples: int) -> list[list[tuple[int, int]]]:
    """The span sets whose threshold :func:`contact_runs` checks, in turn: with no run,
    every stretch between gaps; else the hull of the crossings of each stretch with a
    crossing or a gap between crossings shorter than ``min_samples``, then those
    stretches whole (a hull can leave contact outside it, whose second differences are
    the contact's too); none where the runs are clean."""
    stretches = [(a, b) for a, b in split_runs(0, len(demo), find_gaps(demo.time)) if b - a >= min_samples]
    if not runs:
        return [stretches] if stretches else []
    crossings, _ = force_segments(demo, threshold, 1)
    hulls, whole = [], []
    for a, b in stretches:
        inside = [(c, d) for c, d in crossings if a <= c and d <= b]
        short_gap = any(c1 - d0 < min_samples for (_, d0), (c1, _) in zip(inside, inside[1:]))
        if short_gap or any(d - c < min_samples for c, d in inside):
            hull = (inside[0][0], inside[-1][1])
            if hull[1] - hull[0] >= min_samples:
                hulls.append(hull)
                whole.append((a, b))
    if not hulls:
        return []
    return [hulls] if whole == hulls else [hulls, whole]


def _warn_no_contact(demo: Demonstration, threshold: float, source: str, config: InferenceConfig) -> None:
    """Say why no segment was found when the threshold was derived from the noise, and
    what to give if the tool was in contact all the same.

    Why: the threshold's noise figure comes from the force's second differences, which
    measure the sensor noise only where the contact force is smooth; :func:`contact_runs`
    lowers it where a fit of the whole recording finds a smaller sensor noise.  Where no
    fit does (no candidate explains the motion, or the wrench is the noise), the
    recording either had no contact or was in contact with a constraint outside the
    candidates; the force alone cannot tell which, so the message says both."""
    median = float(np.median(np.linalg.norm(demo.force, axis=1))) if len(demo) else 0.0
    if source == "differences" and median > 0.0:
        warnings.warn(RecordingWarning(
            f"no force-contact segment: the smoothed force stays above {threshold:.3g} N for no run of "
            f"{config.min_segment_samples} samples (the threshold is twice the noise its own second differences "
            f"suggest, and no fit of the whole recording leaves a smaller sensor noise; the median force is "
            f"{median:.3g} N); if the tool was in contact, a contact force that varies from sample to sample "
            f"inflates that figure: give a threshold above the sensor's noise "
            f"(force_threshold, CLI --force-threshold N)"), stacklevel=3)


def span_iou(a: tuple[int, int], b: tuple[int, int]) -> float:
    """Intersection over union of two ``[start, end)`` index spans."""
    inter = max(0, min(a[1], b[1]) - max(a[0], b[0]))
    union = max(a[1], b[1]) - min(a[0], b[0])
    return inter / union if union > 0 else 0.0

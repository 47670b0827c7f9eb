"""The paper's evaluation (Section VIII) on synthetic demonstrator populations.

No recording of the paper's user study is public, so its three experiments run on the
project's generator, set up like the study: 120 Hz, 10 s demonstrations, two trials per
constraint for each of nine demonstrators (a demonstrator is a seed), noise and friction
from :class:`~cinfer_jax.synthetic.generator.SyntheticConfig`.  Any directory of CSV recordings can
stand in (see ``experiments/``).  Hydra-free: the experiment scripts are thin wrappers.

* :func:`sweep_recordings` feeds :func:`cinfer_jax.studies.sweep.fit_vs_samples` (experiment 1).
* :func:`selection_study` is experiment 2 (model selection, Fig. 9).
* :func:`situated_study` is experiment 3 (the espresso task, Fig. 10).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Mapping, Sequence

import numpy as np

from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.inference.segmentation import InferenceConfig, Rejected, infer, infer_selectors, span_iou
from cinfer_jax.inference.selection import SelectionConfig, confusion_matrix, fit_penalty, select_many, selection_fit
from cinfer_jax.inference.tallying import likelihoods, penalized_choice
from cinfer_jax.models import PAPER_MODELS
from cinfer_jax.studies.sweep import Recording, independent_reference
from cinfer_jax.synthetic.composite import (
    CONTIGUOUS_TASKS, ESPRESSO_METHODS, ESPRESSO_MODELS, contiguous_composite, espresso_task)
from cinfer_jax.synthetic.generator import SyntheticConfig, generate

Progress = Callable[[str], None] | None


@dataclass(frozen=True)
class Population:
    """Who demonstrates: ``demonstrators`` people (seeds) x ``trials`` each, per constraint."""

    demonstrators: int = 9
    trials: int = 2
    seed: int = 0
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)

    def seeds(self, model: str) -> list[int]:
        """One integer seed per (demonstrator, trial) of ``model``; stable across runs."""
        tag = sum(ord(c) * 31**i for i, c in enumerate(model)) % 2**31
        return [int(np.random.SeedSequence([self.seed, tag, d, t]).generate_state(1)[0])
                for d in range(self.demonstrators) for t in range(self.trials)]


def sweep_recordings(model: str, population: Population | None = None) -> list[Recording]:
    """Recordings for the fit-vs-samples sweep, with their scoring references.

    Each trial is generated for twice the configured duration; the first half is the
    demonstration, the second an independent recording of the *same* constraint (same
    geometry, new motion), which scores point-on-plane and point-on-line fits as in the
    paper.  Other models are scored on the demonstration itself.
    """
    population = population or Population()
    cfg = population.synthetic
    long = dataclasses.replace(cfg, duration=2 * cfg.duration)
    half = int(round(cfg.duration * cfg.rate))
    out = []
    for seed in population.seeds(model):
        demo, truth = generate(model, seed=seed, config=long)
        first, second = demo[:half], demo[half:]
        out.append(Recording(first, second if independent_reference(model) else first, truth.geometry))
    return out


def split_segments(demo: Demonstration, seconds: float) -> list[Demonstration]:
    """Consecutive segments of ``seconds`` (the remainder, if shorter, is dropped)."""
    n = max(1, int(round(seconds * demo.sample_rate)))
    return [demo[i:i + n] for i in range(0, len(demo) - n + 1, n)]


@dataclass(frozen=True)
class SelectionStudyConfig:
    """Experiment 2.  segment_seconds: the paper's 3.33 s.  training_per_model: segments
    per true model used to grid-search (beta, gamma) over ``betas`` x ``gammas`` (paper:
    10 per model, 80 in all), unless ``selection.beta`` or ``gamma`` is given (not the
    library default): then that value is used (:func:`penalty_grid`); the rest are the
    test split.  selection: fitting and tally settings (the paper fits
    every candidate kinematically)."""

    population: Population = field(default_factory=Population)
    models: tuple[str, ...] = PAPER_MODELS
    segment_seconds: float = 3.33
    training_per_model: int = 10
    selection: SelectionConfig = field(default_factory=lambda: SelectionConfig(default_method="kinematic"))
    betas: tuple[float, ...] = tuple(np.round(np.linspace(0.0, 3.0, 31), 3))
    gammas: tuple[float, ...] = tuple(np.round(np.linspace(0.0, 1.0, 21), 3))


def penalty_grid(config: SelectionStudyConfig) -> tuple[tuple, tuple, bool]:
    """``(betas, gammas, searched)``: the penalised selector's grid, or, where the study's
    ``selection.beta`` / ``gamma`` differ from :class:`SelectionConfig`'s defaults (a user
    gave them, e.g. the Hydra override ``selection.beta=1.2``), those values alone.  Why:
    the grid search replaced a given value silently (the log said beta 0.00)."""
    default = SelectionConfig()
    given = (config.selection.beta, config.selection.gamma) != (default.beta, default.gamma)
    if given:
        return (float(config.selection.beta),), (float(config.selection.gamma),), False
    return tuple(config.betas), tuple(config.gammas), True


def selection_recordings(models: Sequence[str], population: Population | None = None) -> dict[str, list]:
    """Synthetic demonstrations per true model: ``{model: [Demonstration, ...]}``."""
    population = population or Population()
    return {m: [generate(m, seed=s, config=population.synthetic)[0] for s in population.seeds(m)] for m in models}


def selection_study(recordings: Mapping[str, Sequence[Demonstration]] | None = None,
                    config: SelectionStudyConfig | None = None, progress: Progress = None) -> dict:
    """Model selection by kinematic tallies, penalised kinematic likelihood, combined
    tallies, BIC (kinematic + wrench) and BIC (kinematic only), on ``recordings`` (``{true model: demonstrations}``; default: the synthetic
    population of ``config``).  Every candidate in ``config.models`` is fitted to every
    segment.  Returns labels, per-segment choices, the split, (beta, gamma), accuracies on
    the test split and its confusion matrices (rows: true model, columns: selected, in
    ``classes`` order)."""
    config = config or SelectionStudyConfig()
    if recordings is None:
        recordings = selection_recordings(config.models, config.population)
    segments, labels, split = [], [], []
    for model, demos in recordings.items():
        count = 0
        for demo in demos:
            for seg in split_segments(demo, config.segment_seconds):
                segments.append(seg)
                labels.append(model)
                split.append("train" if count < config.training_per_model else "test")
                count += 1
    if progress:
        progress(f"selection study: {len(segments)} segments of {config.segment_seconds} s, "
                 f"{split.count('train')} for training")
    selection = dataclasses.replace(config.selection, models=tuple(config.models))
    selections = []
    for i, model in enumerate(recordings):  # one true model at a time keeps memory small
        idx = [j for j, y in enumerate(labels) if y == model]
        selections += select_many([segments[j] for j in idx], config=selection, seed=i)
        if progress:
            progress(f"selection study: {model} done ({len(idx)} segments)")
    train = [j for j, s in enumerate(split) if s == "train"]
    test = [j for j, s in enumerate(split) if s == "test"] or train
    counts, tie_break = selection.param_counts, selection.tie_break
    betas, gammas, searched = penalty_grid(config)
    if progress and not searched:
        progress(f"selection study: beta {selection.beta:g}, gamma {selection.gamma:g} as given (not grid-searched)")
    beta, gamma, train_acc = fit_penalty([selections[j] for j in train], [labels[j] for j in train],
                                         np.asarray(betas), np.asarray(gammas), counts, tie_break)
    choices = {"kinematic": [s.choices["kinematic"] for s in selections],
               "penalized": [penalized_choice(likelihoods(s.kinematic_errors), beta, gamma, counts, tie_break)
                             for s in selections],
               "combined": [s.choices["combined"] for s in selections],
               "bic": [s.choices["bic"] for s in selections],
               "bic_kinematic": [s.choices["bic_kinematic"] for s in selections]}
    ties = {name: sum(1 for j in test if selections[j].ties.get(name)) for name in ("kinematic", "combined", "bic",
                                                                                      "bic_kinematic")}
    classes = list(dict.fromkeys(list(config.models) + list(recordings)))
    result = {"classes": classes, "labels": labels, "split": split, "choices": choices,
              "beta": beta, "gamma": gamma, "penalty_searched": searched,
              "penalty_training_accuracy": train_acc, "accuracy": {}, "confusion": {},
              "test_segments_with_ties": ties}
    for name, picks in choices.items():
        result["accuracy"][name] = float(np.mean([picks[j] == labels[j] for j in test]))
        result["confusion"][name] = confusion_matrix([labels[j] for j in test], [picks[j] for j in test],
                                                     classes).tolist()
    return result


@dataclass(frozen=True)
class SituatedStudyConfig:
    """Experiment 3.  lift_cup_probability: chance the cup is carried instead of slid
    (the paper: 6 of 18).  min_iou: overlap for a found segment to count as a true
    constraint.  inference: the paper's three relaxed candidates, 1-DOF ones kinematic,
    its selector and its segmentation (force runs only, not the library's default)."""

    population: Population = field(default_factory=Population)
    lift_cup_probability: float = 1.0 / 3.0
    piece_seconds: float = 3.0
    min_iou: float = 0.5
    inference: InferenceConfig = field(default_factory=lambda: espresso_inference(
        selector="combined", segmentation="force", fit=selection_fit()))  # the paper's selector and segmentation


MISSED, REJECTED, EXTRANEOUS = "missed", "rejected", "extraneous"


def espresso_inference(selector: str | None = None, segmentation: str | None = None, **selection) -> InferenceConfig:
    """The espresso task's inference, the one place it is spelled: the paper's three
    relaxed candidates, the 1-DOF ones fitted kinematically (the cup's plane by the
    wrench).  ``selection``: further :class:`SelectionConfig` fields (e.g. ``fit``);
    ``None`` arguments keep :class:`InferenceConfig`'s defaults."""
    base = InferenceConfig()
    return replace(base, selector=selector or base.selector, segmentation=segmentation or base.segmentation,
                   selection=SelectionConfig(models=ESPRESSO_MODELS, methods=ESPRESSO_METHODS, **selection))


STUDY_SELECTORS = ("combined", "penalized", "bic", "bic_kinematic")


def situated_study(config: SituatedStudyConfig | None = None, progress: Progress = None,
                   selectors: Sequence[str] | None = None, pose_only: bool = False) -> dict:
    """End-to-end inference on espresso-like composites.

    Each true constraint is matched to the found or rejected segment that overlaps it
    most (IoU >= ``min_iou``): its column is the selected model, ``"rejected"`` if the null
    hypothesis discarded that segment, or ``"missed"`` if nothing overlaps enough.
    Segments overlapping no true constraint are extraneous: the matrix's last row,
    ``"extraneous"``, counts them under ``"rejected"`` (correct) or under the model
    wrongly kept for them (false positives).

    ``selectors``: also score these selectors on the same fits (one fit per segment,
    :func:`cinfer_jax.inference.segmentation.infer_selectors`); their results are under
    ``"by_selector"``.  ``pose_only``: also select, with the pose-only selectors
    (penalized kinematic and kinematic-only BIC), on each true constraint span stripped
    of its wrench (segmentation needs the wrench, so the spans are given), under
    ``"pose_only"``.
    """

    config = config or SituatedStudyConfig()
    main = config.inference.selector
    names = list(dict.fromkeys([main] + list(selectors or ())))
    classes = list(config.inference.selection.models or ESPRESSO_MODELS)
    columns = classes + [MISSED, REJECTED]
    rows = classes + [EXTRANEOUS]
    tally = {n: {"matrix": np.zeros((len(rows), len(columns)), dtype=int), "correct": 0, "total": 0,
                 "extraneous_rejected": 0, "false_positives": 0, "ties": 0} for n in names}
    per_demo = []
    pose_pieces, pose_labels = [], []
    seeds = config.population.seeds("espresso")
    for k, seed in enumerate(seeds):
        demo, spans = espresso_task(seed, config.lift_cup_probability, config.population.synthetic,
                                    duration=config.piece_seconds)
        inferences = infer_selectors(demo, config=config.inference, seed=k, selectors=tuple(names))
        truths = [s for s in spans if s.kind == "constraint"]
        true_spans = [(s.start_index, s.end_index) for s in truths]
        for name, inference in inferences.items():
            t = tally[name]
            found = [((s.start_index, s.end_index), s.model) for s in inference.segments]
            dropped = [((r.start_index, r.end_index), REJECTED) for r in inference.rejected]
            t["ties"] += sum(1 for s in inference.segments if s.selection.tie)
            for span in truths:
                best, best_iou = (None, MISSED), 0.0
                for seg in found + dropped:
                    iou = span_iou(seg[0], (span.start_index, span.end_index))
                    if iou > best_iou:
                        best, best_iou = seg, iou
                label = best[1] if best_iou >= config.min_iou else MISSED
                t["matrix"][classes.index(span.model), columns.index(label)] += 1
                t["total"] += 1
                t["correct"] += label == span.model
            for seg in found + dropped:
                if all(span_iou(seg[0], s) < config.min_iou for s in true_spans):
                    t["matrix"][-1, columns.index(seg[1])] += 1
                    if seg[1] == REJECTED:
                        t["extraneous_rejected"] += 1
                    else:
                        t["false_positives"] += 1
            if name == main:
                per_demo.append({"seed": seed, "constraints": [s.model for s in truths],
                                 "segments": [m for _, m in found], "rejected": len(dropped)})
                if progress:
                    progress(f"situated study: demonstration {k + 1}/{len(seeds)}: true {[s.model for s in truths]}, "
                             f"found {[m for _, m in found]}, {len(dropped)} rejected")
        if pose_only:
            for span in truths:
                piece = demo[span.start_index:span.end_index]
                zero = np.zeros((len(piece), 3))
                pose_pieces.append(Demonstration.from_arrays(piece.time, piece.position, piece.quat, zero, zero))
                pose_labels.append(span.model)

    def summary(t):
        return {"confusion": t["matrix"].tolist(), "correct": t["correct"], "constraints": t["total"],
                "extraneous_rejected": t["extraneous_rejected"], "false_positives": t["false_positives"],
                "segments_with_ties": t["ties"]}

    result = {"classes": classes, "rows": rows, "columns": columns, **summary(tally[main]), "selector": main,
              "demonstrations": per_demo}
    if selectors:
        result["by_selector"] = {n: summary(tally[n]) for n in names}
    if pose_only and pose_pieces:
        selection = dataclasses.replace(config.inference.selection, models=tuple(classes))
        sels = select_many(pose_pieces, selector="bic_kinematic", config=selection)
        result["pose_only"] = {
            "spans": len(pose_pieces),
            "correct": {n: int(sum(s.choices[n] == y for s, y in zip(sels, pose_labels)))
                        for n in ("penalized", "bic_kinematic")},
            "ties": {n: int(sum(1 for s in sels if s.ties.get(n))) for n in ("penalized", "bic_kinematic")}}
    return result


@dataclass(frozen=True)
class ContiguousStudyConfig:
    """Changepoint evaluation on composites whose constraints follow each other without
    free space (:func:`cinfer_jax.synthetic.composite.contiguous_composite`).  tasks: names of
    :data:`cinfer_jax.synthetic.composite.CONTIGUOUS_TASKS`; seeds: one recording per task and
    seed.  models: candidates per task (None: the inference config's).  match_s: a
    found boundary farther than this from every true one is spurious, a true one with no
    found one this close is missed.  min_iou: overlap for a piece to count as found."""

    tasks: tuple = ("pen_ruler", "slide_carry_drawer", "drawer_turn")
    seeds: tuple = (0, 1, 2)
    models: dict | None = None
    match_s: float = 0.5
    min_iou: float = 0.5
    segmentation: str = "changepoint"
    inference: InferenceConfig = field(default_factory=InferenceConfig)  # its segmentation is overridden


def contiguous_study(config: ContiguousStudyConfig | None = None, progress: Progress = None) -> dict:
    """Boundary errors and per-piece accuracy on contiguous composites.

    True boundaries are the joints between consecutive non-free pieces.  A found edge is
    any changepoint or any edge of a found or rejected segment; each true boundary's
    error is the distance to the nearest found edge (missed beyond ``match_s``).  A
    constraint piece is right when the segment overlapping it most (IoU >= ``min_iou``)
    has its model; a carry piece when a rejected span overlaps it that well (or no
    segment does: nothing was claimed).  Reports the median and largest boundary error
    (s, over matched boundaries), missed and spurious boundary counts, accuracy, and the
    inference time per recording; and how often the support interval of the changepoint
    nearest a true boundary (within ``match_s``) holds it (``interval_coverage``, with the
    intervals' median width)."""


    config = config or ContiguousStudyConfig()
    errors, rows, intervals = [], [], []
    missed = spurious = right = pieces = 0
    for task in config.tasks:
        inference_config = config.inference
        if config.models and task in config.models:
            inference_config = replace(inference_config, selection=replace(inference_config.selection,
                                                                           models=tuple(config.models[task])))
        for seed in config.seeds:
            demo, spans = contiguous_composite(CONTIGUOUS_TASKS[task], seed=seed)
            start = time.perf_counter()
            inference = infer(demo, config=inference_config, seed=seed, segmentation=config.segmentation)
            seconds = time.perf_counter() - start
            edges = sorted({b.index for b in inference.boundaries}
                           | {i for s in inference.segments + inference.rejected for i in (s.start_index, s.end_index)})
            body = [s for s in spans if s.kind != "free"]
            truth = [s.start_index for s in body[1:]]
            t_edges = demo.time[np.minimum(edges, len(demo) - 1)] if edges else np.zeros(0)
            errs = []
            for index in truth:
                err = float(np.min(np.abs(t_edges - demo.time[index]))) if len(t_edges) else np.inf
                if err <= config.match_s:
                    errs.append(err)
                else:
                    missed += 1
                # The nearest changepoint's support interval: does it hold the true time?
                near = min(inference.boundaries, key=lambda b: abs(b.time - demo.time[index]), default=None)
                if near is not None and near.interval is not None and abs(near.time - demo.time[index]) <= config.match_s:
                    lo, hi = near.interval
                    intervals.append({"covered": bool(lo - 0.5 / demo.sample_rate <= demo.time[index]
                                                      <= hi + 0.5 / demo.sample_rate),
                                      "width_s": hi - lo, "clipped": near.clipped})
            errors += errs
            t_true = demo.time[truth]
            spurious_here = sum(1 for b in inference.boundaries
                                if not len(t_true) or np.min(np.abs(t_true - b.time)) > config.match_s)
            spurious += spurious_here
            labels = []
            for span in body:
                best, best_iou = None, 0.0
                for seg in inference.segments + inference.rejected:
                    iou = span_iou((seg.start_index, seg.end_index), (span.start_index, span.end_index))
                    if iou > best_iou:
                        best, best_iou = seg, iou
                if best_iou < config.min_iou:
                    label = REJECTED if span.kind == "carry" and best is None else MISSED
                else:
                    label = REJECTED if isinstance(best, Rejected) else best.model
                want = REJECTED if span.kind == "carry" else span.model
                labels.append((want, label))
                right += label == want
                pieces += 1
            rows.append({"task": task, "seed": seed, "seconds": seconds, "duration": demo.duration,
                         "boundary_errors": errs, "spurious": spurious_here, "pieces": labels,
                         "found_boundaries": [b.to_dict() for b in inference.boundaries]})
            if progress:
                progress(f"contiguous study: {task} seed {seed}: errors {[round(e, 3) for e in errs]}, "
                         f"pieces {labels}, {seconds:.1f} s")
    return {"segmentation": config.segmentation,
            "median_boundary_error_s": float(np.median(errors)) if errors else None,
            "max_boundary_error_s": float(np.max(errors)) if errors else None,
            "boundaries": len(errors) + missed, "missed": missed, "spurious": spurious,
            "accuracy": right / pieces if pieces else None, "pieces": pieces,
            "interval_coverage": float(np.mean([i["covered"] for i in intervals])) if intervals else None,
            "interval_median_width_s": float(np.median([i["width_s"] for i in intervals])) if intervals else None,
            "intervals": intervals, "recordings": rows}

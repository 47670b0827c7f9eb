"""The outside validation set: fits, selection (every selector), few-sample windows,
composites and noise estimates on recordings made by a generator written apart from
cinfer_jax (``../shared/validation/``, its README gives the format and the truth).

    PYTHONPATH=. python benchmarks/validation.py [--root ../shared/validation] [--parts noise,fits,...]
                                                  [--out benchmarks/results/validation.json]

It is a *validation* set: read where the method fails and why, never fit constants to it
(a hidden test set from the same generator, other seeds, grades the work).  Parts:

* ``noise``: the noise estimate of every recording against the generator's figures
  (0.3 mm, 0.3 deg, 0.05 N, 0.003 N m times ``noise_scale``), as ratios; the share of
  white-contact-force figures within 30 % counts the figures a fit identifies (a
  prismatic joint's wrench residual has no rank: "not estimated");
* ``fits``: every recording of ``fit_10s/`` fitted with its true model, wrench and
  kinematic, worst direction (deg) and point/length (mm) error; pass: 1 deg and 2 mm;
* ``select``: ``select_3s/``, ``noise10x_10s/``, ``pauses_10s/`` among the eight default
  candidates and ``fit_10s/``'s ball_joint, screw and cylindrical among all eleven,
  accuracy of every selector;
* ``windows``: 10 evenly spaced 12-sample windows of each ``fit_10s/point_on_plane-*`` and
  ``planar_relaxed-*`` recording (slices: the whole recording's velocities and noise
  model), median normal error by both methods;
* ``whole``: every recording in contact throughout (``select_3s/``, ``fit_10s/``,
  ``noise10x_10s/``, ``pauses_10s/``) inferred as a user would (``cj.infer``, the default
  candidates; all eleven for ball_joint, screw and cylindrical): found when a kept segment
  of the true model covers the recording with IoU >= 0.8, with any other kept segment
  extraneous; per contact-force kind (white forces inflate the noise-derived threshold);
* ``composites``: ``composites/`` inferred with the espresso candidates under both
  segmentations: true constraints found (a kept segment of the same model, IoU >= 0.8)
  and extraneous kept segments (overlapping no true constraint by IoU >= 0.5);
* ``long``: the same on ``long_recording/`` (5 minutes, 60 constraints, 20 loaded carries);
* ``coverage``: windows of 40, 120 and 360 samples (as many disjoint ones as a recording
  holds, at least 6: 30, 10 and 6 of a 10 s recording) and the whole of every
  ``fit_10s/`` recording fitted with its model: how often each item's nominal 95 % region
  covers the truth, per item and window length, each cell with its Wilson interval
  (asked: 85-99 % in every cell); also over the identified items only (``identified``).

The last line is ``RESULT key=value ...``; the JSON holds every per-recording figure.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import cinfer_jax as cj
from cinfer_jax.synthetic import composite
from cinfer_jax.inference import evaluation
from cinfer_jax.fitting.api import fit_many
from cinfer_jax.models import PAPER_MODELS, list_models
from cinfer_jax.data.noise import estimate_noise
from cinfer_jax.inference.selection import SELECTORS, SelectionConfig, select_many

PARTS = ("noise", "fits", "select", "windows", "whole", "composites", "long", "coverage")
DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "validation"
NOISE = {"position": 0.3e-3, "orientation": np.deg2rad(0.3), "force": 0.05, "moment": 0.003}


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def load(root: Path, entry: dict):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cj.load_csv(root / entry["file"])


def worst(truth: dict, geometry: dict, model: str) -> dict:
    err = evaluation.summarize_errors(truth, geometry, model)
    return {"deg": float(err["angle_deg"]), "mm": 1e3 * float(err["distance_m"]),
            **({"relative": float(err["relative"])} if "relative" in err else {})}


def part_noise(root, truth):
    rows = []
    for e in truth:
        if "noise_scale" not in e or e["file"].startswith("long"):
            continue
        demo = load(root, e)
        for method in ("wrench",):
            fitted = cj.fit(demo, e["model"], method=method) if "model" in e else None
        n = fitted.noise_model if fitted is not None else estimate_noise(demo)  # the fit's, as it reports it
        s = e["noise_scale"]
        rows.append({"file": e["file"], "contact_force": e.get("contact_force"),
                     **{k: getattr(n, k) / (NOISE[k] * s) for k in NOISE},
                     "source": getattr(n, "source", {}), "fit_noise": None if fitted is None else fitted.noise})
    white = [r for r in rows if r["contact_force"] == "white"]
    # Per figure the fit identifies (a prismatic joint's residual has no rank: its wrench
    # noise stays "not estimated", the paper's scales, and is not counted).
    figures = [r[k] for r in white for k in ("force", "moment") if r[k] > 0.0]
    within = [abs(x - 1) <= 0.3 for x in figures]
    unidentified = sum(1 for r in white for k in ("force", "moment") if r[k] == 0.0)
    return {"rows": rows, "white_within_30pct": float(np.mean(within)) if within else None,
            "white_identified": len(figures), "white_unidentified": unidentified,
            "white_worst_ratio": float(max(figures, key=lambda x: abs(np.log(x)))) if figures else None}


def part_fits(root, truth):
    rows = []
    for e in truth:
        if not e["file"].startswith("fit_10s/"):
            continue
        demo = load(root, e)
        row = {"file": e["file"], "model": e["model"], "contact_force": e["contact_force"]}
        for method in ("wrench", "kinematic"):
            f = cj.fit(demo, e["model"], method=method)
            row[method] = worst(e["geometry"], f.geometry, e["model"]) | {"poor": f.poor}
        row["pass"] = bool(row["wrench"]["deg"] <= 1.0 and row["wrench"]["mm"] <= 2.0)
        log(f"fits: {e['file']}: wrench {row['wrench']['deg']:.2f} deg {row['wrench']['mm']:.2f} mm, "
            f"kinematic {row['kinematic']['deg']:.2f} deg {row['kinematic']['mm']:.2f} mm")
        rows.append(row)
    return {"rows": rows, "pass_fraction": float(np.mean([r["pass"] for r in rows]))}


def _select_folder(root, entries, models, config):
    demos = [load(root, e) for e in entries]
    sels = select_many(demos, models=models, selector="bic", config=config)
    rows = [{"file": e["file"], "truth": e["model"], "choices": s.choices} for e, s in zip(entries, sels)]
    acc = {name: float(np.mean([r["choices"][name] == r["truth"] for r in rows])) for name in SELECTORS}
    return {"rows": rows, "accuracy": acc}


def part_select(root, truth):
    config = SelectionConfig()
    out = {}
    for folder in ("select_3s", "noise10x_10s", "pauses_10s"):
        entries = [e for e in truth if e["file"].startswith(folder + "/")]
        out[folder] = _select_folder(root, entries, list(PAPER_MODELS), config)
        log(f"select: {folder}: {out[folder]['accuracy']}")
    entries = [e for e in truth if e["file"].startswith("fit_10s/") and e["model"] not in PAPER_MODELS]
    out["extra_among_all"] = _select_folder(root, entries, list(list_models()), config)
    log(f"select: ball_joint/screw/cylindrical among all: {out['extra_among_all']['accuracy']}")
    return out


def part_windows(root, truth, size=12, count=10):
    out = {}
    for model in ("point_on_plane", "planar_relaxed"):
        errs = {"wrench": [], "kinematic": []}
        for e in truth:
            if not (e["file"].startswith("fit_10s/") and e["model"] == model):
                continue
            demo = load(root, e)
            starts = np.linspace(0, len(demo) - size, count).astype(int)
            windows = [demo[s:s + size] for s in starts]
            for method in errs:
                fits = fit_many(windows, model, cj.FitConfig(method=method))
                errs[method] += [evaluation.geometry_errors(e["geometry"], f.geometry, model)["normal"] for f in fits]
        out[model] = {m: {"median_normal_deg": float(np.median(v)), "errors": [float(x) for x in v]}
                      for m, v in errs.items()}
        log(f"windows: {model}: wrench {out[model]['wrench']['median_normal_deg']:.2f} deg, "
            f"kinematic {out[model]['kinematic']['median_normal_deg']:.2f} deg")
    return out


def _iou(a, b):
    inter = max(0, min(a[1], b[1]) - max(a[0], b[0]))
    return inter / max(max(a[1], b[1]) - min(a[0], b[0]), 1)


FOUND_IOU = 0.8  # a true constraint is found by a kept segment of its model overlapping it this much
EXTRA_IOU = 0.5  # a kept segment overlapping no true constraint this much is extraneous


def _score_inference(entry, inference) -> dict:
    segs = [(s.start_index, s.end_index, s.model) for s in inference.segments]
    ious = [max([_iou((a, b), (t["start_index"], t["end_index"])) for a, b, m in segs if m == t["model"]], default=0.0)
            for t in entry["segments"]]
    extra = [s for s in segs if not any(_iou(s[:2], (t["start_index"], t["end_index"])) >= EXTRA_IOU
                                        for t in entry["segments"])]
    return {"file": entry["file"], "segments": segs, "iou": ious, "found": [i >= FOUND_IOU for i in ious],
            "extraneous": len(extra), "rejected": [r.to_dict() for r in inference.rejected]}


def _infer_part(root, entries, label):
    out = {}
    for segmentation in ("force", "changepoint"):
        rows = []
        t0 = time.perf_counter()
        for e in entries:
            inference = cj.infer(load(root, e), models=composite.ESPRESSO_MODELS, segmentation=segmentation)
            rows.append(_score_inference(e, inference))
        found, total = sum(sum(r["found"]) for r in rows), sum(len(r["found"]) for r in rows)
        extra = sum(r["extraneous"] for r in rows)
        out[segmentation] = {"found": found, "total": total, "extraneous": extra, "rows": rows,
                             "seconds": time.perf_counter() - t0}
        log(f"{label}: {segmentation}: {found}/{total} found (model, IoU >= {FOUND_IOU}), {extra} extraneous, "
            f"{out[segmentation]['seconds']:.0f} s")
    return out


WHOLE_FOLDERS = ("select_3s/", "fit_10s/", "noise10x_10s/", "pauses_10s/")


def part_whole(root, truth):
    rows = []
    for e in truth:
        if not e["file"].startswith(WHOLE_FOLDERS):
            continue
        demo = load(root, e)
        models = None if e["model"] in PAPER_MODELS else list(list_models())
        t0 = time.perf_counter()
        inference = cj.infer(demo, models=models)
        entry = {"file": e["file"], "segments": [{"model": e["model"], "start_index": 0, "end_index": len(demo)}]}
        row = _score_inference(entry, inference) | {
            "contact_force": e["contact_force"], "force_threshold": inference.force_threshold,
            "force_threshold_source": inference.force_threshold_source, "seconds": time.perf_counter() - t0}
        row["extraneous"] = len(row["segments"]) - int(row["found"][0])
        log(f"whole: {e['file']}: {'found' if row['found'][0] else 'MISSED'} ({row['segments']}, threshold "
            f"{inference.force_threshold:.3g} N from {inference.force_threshold_source})")
        rows.append(row)
    out = {"rows": rows}
    for force in ("white", "smooth"):
        sub = [r for r in rows if r["contact_force"] == force]
        out[force] = {"found": sum(r["found"][0] for r in sub), "total": len(sub),
                      "extraneous": sum(r["extraneous"] for r in sub)}
    return out


def part_composites(root, truth):
    return _infer_part(root, [e for e in truth if e["file"].startswith("composites/")], "composites")


def part_long(root, truth):
    return _infer_part(root, [e for e in truth if e["file"].startswith("long_recording/")], "long_recording")


def part_coverage(root, truth):
    """How often the nominal 95 % region of each geometry item covers the truth, per item
    and window length (:data:`cinfer_jax.studies.calibration.WINDOWS`), on ``fit_10s/``
    (every model, both contact-force kinds); each cell with its Wilson interval
    (:func:`cinfer_jax.studies.calibration.coverage_table`)."""
    from cinfer_jax.studies import calibration  # noqa: PLC0415

    rows = []
    for e in truth:
        if not e["file"].startswith("fit_10s/"):
            continue
        file_rows = calibration.window_coverage(load(root, e), e["model"], e["geometry"],
                                                label={"file": e["file"], "contact_force": e["contact_force"]})
        rows += file_rows
        log(f"coverage: {e['file']}: {np.mean([r['covered'] for r in file_rows]):.2f}")
    table = calibration.coverage_table(rows)
    return {"rows": rows, **table, "cells_within_85_99": table["cells_within"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "validation.json")
    args = ap.parse_args(argv)
    parts = [p for p in args.parts.split(",") if p]
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        ap.error(f"unknown parts {unknown}; expected some of {','.join(PARTS)}")
    if not (args.root / "truth.json").exists():
        ap.error(f"{args.root}: no truth.json (the outside validation set)")
    truth = json.loads((args.root / "truth.json").read_text())
    results, timing = {}, {}
    for part in parts:
        t0 = time.perf_counter()
        results[part] = globals()[f"part_{part}"](args.root, truth)
        timing[part] = time.perf_counter() - t0
    results["seconds"] = timing
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, default=float))
    summary = []
    if "noise" in results:
        n = results["noise"]
        summary.append(f"noise_white_within_30pct={n['white_within_30pct']:.2f} "
                       f"noise_white_identified={n['white_identified']} noise_white_worst={n['white_worst_ratio']:.2f}")
    if "fits" in results:
        summary.append(f"fits_pass={results['fits']['pass_fraction']:.2f}")
    if "select" in results:
        for folder, res in results["select"].items():
            summary += [f"{folder}_{name}={res['accuracy'][name]:.3f}" for name in ("bic", "combined")]
    if "windows" in results:
        summary += [f"window12_{m}_{meth}_deg={res[meth]['median_normal_deg']:.2f}"
                    for m, res in results["windows"].items() for meth in ("wrench", "kinematic")]
    if "whole" in results:
        summary += [f"whole_{force}={results['whole'][force]['found']}/{results['whole'][force]['total']}"
                    f"+{results['whole'][force]['extraneous']}" for force in ("white", "smooth")]
    if "coverage" in results:
        c = results["coverage"]
        summary.append(f"coverage_overall={c['overall']:.3f} coverage_worst_cell={c['worst_cell']:.2f} "
                       f"coverage_cells_in_85_99={c['cells_within_85_99']:.2f} "
                       f"coverage_cells_in_85_99_if_exact={c['cells_within_expected']:.2f} "
                       f"coverage_cells_consistent={c['cells_consistent']:.2f} "
                       f"coverage_identified_overall={c['identified']['overall']:.3f} "
                       f"coverage_identified_worst_cell={c['identified']['worst_cell']:.2f} "
                       f"coverage_identified_cells_in_85_99={c['identified']['cells_within']:.2f} "
                       f"coverage_unidentified_items={c['unidentified_items']}")
    for part in ("composites", "long"):
        if part in results:
            summary += [f"{part}_{s}={r['found']}/{r['total']}+{r['extraneous']}" for s, r in results[part].items()]
    print("RESULT " + " ".join(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Repeated constraints recognised (cinfer_jax.inference.grouping), measured.

1. Recordings of the project's generator where the espresso task's three constraints
   (planar_relaxed, prismatic_relaxed, axial_relaxed) recur five times each, with the
   same geometry and other motions (:func:`cinfer_jax.synthetic.composite.recurring_composite`),
   seeds 2001-2003 (held out: nothing in the method was chosen on them; the grouping's
   99 % level is a convention fixed before this was run).  Per recording: the segments
   found (right model, IoU >= 0.8), the groups and their sizes, and per pooled item its
   standard error against the median of its occurrences' (asked: <= 0.6) and its actual
   error in units of the pooled standard error (asked: within it, i.e. <= 1 for a
   one-sigma statement; the 95 % statement is <= ~2).
2. The shared outside long recording (20 different tasks, no repeats): how many groups
   hold segments of more than one task (asked: none).

    PYTHONPATH=. python benchmarks/recurring_constraints.py [--seeds 2001,2002,2003] [--no-long]

Writes ``benchmarks/results/recurring_constraints.json``; the last line is ``RESULT ...``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import cinfer_jax as cj
from cinfer_jax.inference import evaluation
from cinfer_jax.inference.segmentation import span_iou
from cinfer_jax.models.base import get_model
from cinfer_jax.synthetic.composite import ESPRESSO_MODELS, recurring_composite

FOUND_IOU = 0.8
DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "shared" / "validation"


def _match(segments, truth):
    """Per inferred segment, the index of the truth span it overlaps most (IoU), or None."""
    out = []
    for s in segments:
        ious = [span_iou((s.start_index, s.end_index), (t["start_index"], t["end_index"])) for t in truth]
        k = int(np.argmax(ious)) if ious else None
        out.append(k if k is not None and ious[k] > 0.0 else None)
    return out


def _item_error(model: str, key: str, truth: dict, fitted: dict) -> float:
    """The item's error in the unit of its standard error (deg, mm)."""
    kind = get_model(model).geometry_types[key]
    err = evaluation.geometry_errors({key: truth[key], **truth}, fitted, model)[key]
    return err * (1e3 if kind.unit == "m" else 1.0)


def recurring(seed: int) -> dict:
    demo, spans = recurring_composite(seed=seed)
    truth = [{"start_index": s.start_index, "end_index": s.end_index, "model": s.model, "geometry": s.geometry}
             for s in spans if s.kind == "constraint"]
    t0 = time.perf_counter()
    inference = cj.infer(demo, models=list(ESPRESSO_MODELS))
    seconds = time.perf_counter() - t0
    match = _match(inference.segments, truth)
    found = sum(1 for s, k in zip(inference.segments, match) if k is not None and s.model == truth[k]["model"]
                and span_iou((s.start_index, s.end_index), (truth[k]["start_index"], truth[k]["end_index"])) >= FOUND_IOU)
    groups = []
    for c in inference.constraints:
        members = [inference.segments[i] for i in c.occurrences]
        geometry_truth = truth[match[c.occurrences[0]]]["geometry"] if match[c.occurrences[0]] is not None else None
        items = {}
        for name, se in c.uncertainty.items():
            key = name.rsplit("_", 1)[0] if name.rsplit("_", 1)[-1] in ("deg", "mm") else name
            singles = [m.uncertainty.get(name, np.nan) for m in members]
            items[name] = {"pooled_se": se, "median_single_se": float(np.median(singles)),
                           "ratio": se / float(np.median(singles)) if np.median(singles) > 0 else np.nan}
            if geometry_truth is not None:
                items[name]["error"] = _item_error(c.model, key, geometry_truth, c.geometry)
                items[name]["error_in_se"] = items[name]["error"] / se if se > 0 else np.inf
        groups.append({"model": c.model, "size": len(c.occurrences), "occurrences": list(c.occurrences),
                       "tasks": sorted({match[i] for i in c.occurrences if match[i] is not None}), "items": items})
    return {"seed": seed, "samples": len(demo), "duration_s": demo.duration, "infer_s": seconds,
            "found": found, "total": len(truth), "segments": len(inference.segments), "groups": groups}


def long_recording(root: Path) -> dict:
    entry = next(e for e in json.loads((root / "truth.json").read_text()) if e["file"].startswith("long_recording/"))
    demo = cj.load_csv(root / entry["file"])
    t0 = time.perf_counter()
    inference = cj.infer(demo, models=list(ESPRESSO_MODELS))
    seconds = time.perf_counter() - t0
    # One task = three consecutive constraints of the truth (20 tasks x 3).
    match = _match(inference.segments, entry["segments"])
    task = [None if k is None else k // 3 for k in match]
    across = [c.to_dict() | {"tasks": sorted({task[i] for i in c.occurrences if task[i] is not None})}
              for c in inference.constraints if len({task[i] for i in c.occurrences}) > 1]
    return {"file": entry["file"], "infer_s": seconds, "segments": len(inference.segments),
            "constraints": len(inference.constraints), "groups_across_tasks": len(across), "across": across}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="2001,2002,2003")
    ap.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    ap.add_argument("--no-long", action="store_true")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "recurring_constraints.json")
    args = ap.parse_args(argv)
    rows = []
    for seed in (int(s) for s in args.seeds.split(",") if s):
        rows.append(recurring(seed))
        print(f"seed {seed}: {rows[-1]['found']}/{rows[-1]['total']} found, groups "
              f"{[g['size'] for g in rows[-1]['groups']]}, {rows[-1]['infer_s']:.0f} s", file=sys.stderr)
    long = None if args.no_long else long_recording(args.root)
    ratios = [i["ratio"] for r in rows for g in r["groups"] for i in g["items"].values()]
    errors = [i["error_in_se"] for r in rows for g in r["groups"] for i in g["items"].values() if "error_in_se" in i]
    out = {"machine": {"python": platform.python_version(), "machine": platform.machine(), "jax": __import__("jax").__version__},
           "recurring": rows, "long_recording": long,
           "summary": {"groups_of_five": sum(1 for r in rows for g in r["groups"] if g["size"] == 5),
                       "groups": sum(len(r["groups"]) for r in rows), "max_se_ratio": float(np.max(ratios)),
                       "median_error_in_se": float(np.median(errors)), "max_error_in_se": float(np.max(errors)),
                       "share_errors_within_2se": float(np.mean(np.asarray(errors) <= 2.0)),
                       "long_groups_across_tasks": None if long is None else long["groups_across_tasks"]}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    s = out["summary"]
    print(f"RESULT groups_of_five={s['groups_of_five']}/{s['groups']} max_se_ratio={s['max_se_ratio']:.2f} "
          f"median_error_in_se={s['median_error_in_se']:.2f} max_error_in_se={s['max_error_in_se']:.2f} "
          f"within_2se={s['share_errors_within_2se']:.2f} long_groups_across_tasks={s['long_groups_across_tasks']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

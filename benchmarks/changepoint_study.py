"""Issue 13: changepoint segmentation inside force runs, evaluated.

1. Contiguous composites (no free space between constraints, the force never drops):
   pen_ruler (point_on_plane -> point_on_line, the line in the plane), slide_carry_drawer
   (planar_relaxed -> loaded carry -> prismatic_relaxed), drawer_turn (prismatic ->
   axial), with ``--segmentation changepoint`` and ``force``: median / max boundary
   error, missed and spurious boundaries, per-piece accuracy (carries: rejected).
2. Espresso (situated) study, both segmentations.
3. Run time of ``infer`` on a 30 s contiguous recording (five constraints and a carry),
   default candidates (all eight built-in models), cold (compiling) and warm.
4. A figure of one contiguous recording (docs/changepoint.png).

    python benchmarks/changepoint_study.py [--seeds 0,1,2] [--espresso-trials 2] [--quick]

Writes ``benchmarks/results/changepoint.json``.  Seeds 101 and 102 were used while
developing the penalty; the defaults evaluate others.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cinfer_jax.synthetic import composite  # noqa: E402
from cinfer_jax.inference import segmentation  # noqa: E402
from cinfer_jax.inference import selection  # noqa: E402
from cinfer_jax.studies import paper as studies  # noqa: E402
from cinfer_jax.fitting.config import FitConfig  # noqa: E402
from cinfer_jax.fitting.solvers import LevenbergMarquardt  # noqa: E402

MODELS = {"pen_ruler": ["point_on_plane", "point_on_line", "planar_relaxed"],
          "slide_carry_drawer": list(composite.ESPRESSO_MODELS),
          "drawer_turn": ["prismatic", "axial", "prismatic_relaxed"]}
LONG = (("point_on_plane", 7.0), ("point_on_line", 6.0), ("carry", 3.0), ("prismatic", 6.0), ("axial", 7.0))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--espresso-trials", type=int, default=2, help="situated study: 9 demonstrators x this")
    parser.add_argument("--quick", action="store_true", help="selection fits with fewer restarts (2, 3 IRLS)")
    parser.add_argument("--contiguous-segmentations", default="changepoint,force")
    parser.add_argument("--skip", default="", help="comma list of parts to skip: contiguous,espresso,long,figure")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "changepoint.json"))
    args = parser.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    seeds = tuple(int(s) for s in args.seeds.split(","))
    # --quick: the test suite's reduced selection fits
    fit = FitConfig(restarts=2, irls_iterations=3, solver=LevenbergMarquardt(maxiter=15)) if args.quick else None
    base = segmentation.InferenceConfig() if fit is None else segmentation.InferenceConfig(
        selection=selection.SelectionConfig(fit=fit))
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    out = {"seeds": seeds, "quick": args.quick}
    if "contiguous" not in skip:
        for seg in args.contiguous_segmentations.split(","):
            result = studies.contiguous_study(studies.ContiguousStudyConfig(
                seeds=seeds, models=MODELS, segmentation=seg, inference=base), progress=log)
            out[f"contiguous_{seg}"] = result
            log(json.dumps({k: v for k, v in result.items() if k != "recordings"}))
    if "espresso" not in skip:
        situated = studies.SituatedStudyConfig(population=studies.Population(trials=args.espresso_trials))
        if fit is not None:
            situated = studies.SituatedStudyConfig(population=situated.population,
                                                   inference=studies.espresso_inference(fit=fit))
        for seg in ("changepoint", "force"):
            cfg = studies.SituatedStudyConfig(population=situated.population, inference=segmentation.InferenceConfig(
                selection=situated.inference.selection, segmentation=seg))
            start = time.perf_counter()
            result = studies.situated_study(cfg, progress=log)
            result["seconds"] = time.perf_counter() - start
            out[f"espresso_{seg}"] = {k: v for k, v in result.items() if k != "demonstrations"}
            log(json.dumps(out[f"espresso_{seg}"]))
    if "long" not in skip:
        demo, spans = composite.contiguous_composite(LONG, seed=7)
        timing = {"duration_s": demo.duration, "samples": len(demo)}
        for seg, label in (("changepoint", "cold"), ("changepoint", "warm"), ("force", "warm")):
            start = time.perf_counter()
            inference = segmentation.infer(demo, config=base, segmentation=seg)
            timing[f"{seg}_{label}_s"] = time.perf_counter() - start
            if seg == "changepoint" and label == "warm":
                body = [s for s in spans if s.kind != "free"]
                timing["true_boundaries_s"] = [float(demo.time[s.start_index]) for s in body[1:]]
                timing["found_boundaries"] = [b.to_dict() for b in inference.boundaries]
                timing["segments"] = [(s.start_time, s.end_time, s.model) for s in inference.segments]
                timing["rejected"] = [(float(demo.time[r.start_index]), float(demo.time[r.end_index - 1]))
                                      for r in inference.rejected]
        out["long_recording"] = timing
        log(json.dumps(timing))
    if "figure" not in skip:
        from cinfer_jax.plotting import plot_inference  # noqa: PLC0415

        demo, _ = composite.contiguous_composite(composite.CONTIGUOUS_TASKS["slide_carry_drawer"], seed=seeds[0])
        cfg = studies.espresso_inference(**({} if fit is None else {"fit": fit}))
        inference = segmentation.infer(demo, config=cfg)
        plot_inference(demo, inference, ROOT / "docs" / "changepoint.png",
                       title="slide, loaded carry, drawer: one force run, cut at changepoints")
        out["figure"] = {"path": "docs/changepoint.png", "inference": inference.to_dict()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

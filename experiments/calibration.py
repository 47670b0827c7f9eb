"""Calibration of the fit uncertainty (:mod:`cinfer_jax.fitting.uncertainty`): over many synthetic
fits across models and sample counts, how often the nominal 95 % confidence region of
each geometry item covers the truth (target 95 %; accepted 85-99 %).

    python experiments/calibration.py --models planar ball_joint --durations 1.5 4 8 --seeds 9 --out calib.json

Writes per (model, item) and overall coverage for the sandwich covariance (what
``FitResult.uncertainty`` reports) and the classical ``s^2 (J^T J)^+`` one, plus the rows
(predicted standard error and actual error of every item of every fit) for the
predicted-vs-actual figure.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict

import numpy as np

from cinfer_jax import fitting
from cinfer_jax.data.batch import bucket_size
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.fitting import uncertainty
from cinfer_jax.models.base import get_model
from cinfer_jax.studies.calibration import item_errors

DEFAULT_MODELS = ("planar", "point_on_plane", "prismatic", "point_on_line", "axial_relaxed", "ball_joint",
                  "cylindrical", "screw")


def run(models, durations, seeds, method="wrench", noise_scale=1.0, pad_to=None, first_seed=1000) -> dict:
    rows, timings = [], {}
    for name in models:
        model = get_model(name)
        demos, truths, meta = [], [], []
        for duration in durations:
            for s in range(seeds):
                seed = first_seed + s
                demo, truth = synthetic.generate(name, seed=seed, config=synthetic.SyntheticConfig(
                    duration=duration, noise_scale=noise_scale))
                demos.append(demo)
                truths.append(truth)
                meta.append((duration, seed))
        pad = pad_to or bucket_size(max(len(d) for d in demos))
        t0 = time.perf_counter()
        results = fitting.fit_many(demos, model, fitting.FitConfig(method=method), pad_to=pad)
        timings[name] = time.perf_counter() - t0
        for res, truth, (duration, seed) in zip(results, truths, meta):
            actual_errors = item_errors(model, truth.geometry, res.geometry)
            cov_s = uncertainty.covers(model, truth.geometry, res.geometry, res.covariance["geometry"])
            cov_c = uncertainty.covers(model, truth.geometry, res.geometry, res.covariance["classical"])
            for key, kind in model.geometry_types.items():
                rows.append({"model": name, "item": key, "unit": kind.report_unit, "duration": duration, "seed": seed,
                             "samples": res.num_samples, "predicted": res.uncertainty[uncertainty.key_name(key, kind)],
                             "actual": actual_errors[key], "covered": cov_s[key], "covered_classical": cov_c[key],
                             "unidentified": key in res.uncertainty["unidentified"]})
    return {"rows": rows, "timings_s": timings, **coverage(rows)}


def coverage(rows) -> dict:
    """Coverage overall, per model and per (model, item), of the identified items."""
    by_model, by_item = defaultdict(list), defaultdict(list)
    by_model_c = defaultdict(list)
    for r in rows:
        if r["unidentified"]:
            continue
        by_model[r["model"]].append(r["covered"])
        by_model_c[r["model"]].append(r["covered_classical"])
        by_item[f'{r["model"]}.{r["item"]}'].append(r["covered"])
    ok = [r["covered"] for r in rows if not r["unidentified"]]
    okc = [r["covered_classical"] for r in rows if not r["unidentified"]]
    fits = len({(r["model"], r["duration"], r["seed"]) for r in rows})
    return {"fits": fits, "items": len(ok), "flagged_items": sum(r["unidentified"] for r in rows),
            "coverage": float(np.mean(ok)) if ok else float("nan"),
            "coverage_classical": float(np.mean(okc)) if okc else float("nan"),
            "per_model": {k: float(np.mean(v)) for k, v in by_model.items()},
            "per_model_classical": {k: float(np.mean(v)) for k, v in by_model_c.items()},
            "per_item": {k: float(np.mean(v)) for k, v in by_item.items()}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS))
    ap.add_argument("--durations", nargs="+", type=float, default=[1.5, 4.0, 8.0])
    ap.add_argument("--seeds", type=int, default=9)
    ap.add_argument("--method", default="wrench")
    ap.add_argument("--out", default=None)
    ap.add_argument("--figure", default=None, help="predicted-vs-actual error figure (PNG)")
    ap.add_argument("--from-json", default=None, help="re-plot / re-summarise a previous --out instead of fitting")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.from_json:
        with open(args.from_json) as f:
            out = json.load(f)
        out.update(coverage(out["rows"]))
    else:
        out = run(args.models, args.durations, args.seeds, args.method)
        out["total_s"] = time.perf_counter() - t0
    summary = {k: v for k, v in out.items() if k != "rows"}
    print(json.dumps(summary, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    if args.figure:
        from cinfer_jax.plotting import plot_predicted_vs_actual  # noqa: PLC0415

        title = (f"{out['fits']} synthetic fits: nominal 95 % regions cover the truth "
                 f"{100 * out['coverage']:.1f} % of the time")
        print(plot_predicted_vs_actual(out["rows"], args.figure, title))


if __name__ == "__main__":
    main()

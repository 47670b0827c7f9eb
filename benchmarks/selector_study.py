"""Selectors side by side (issue 14): combined tallies, penalised kinematic, BIC
(kinematic + wrench) and BIC (kinematic only), on experiment 2 (model selection,
:func:`cinfer_jax.studies.paper.selection_study`) and experiment 3 (the situated task,
:func:`cinfer_jax.studies.paper.situated_study`), at the paper's noise and at 10x noise, with
pose-only demonstrations (the same recordings with the wrench zeroed) included.

    PYTHONPATH=. python benchmarks/selector_study.py [--demonstrators 2] [--trials 1] [--situated 3]

A reduced population (sized to finish in minutes on one core): experiment 2 with
``demonstrators x trials`` recordings of 10 s per true model (3 segments of 3.33 s each),
half of every model's segments for the penalised selector's (beta, gamma) grid search and
half for the test; experiment 3 with ``--situated`` espresso demonstrations.  Writes
``benchmarks/results/selector_study.json`` and ``docs/selector_study.png`` (``--figure``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import cinfer_jax as cj
from cinfer_jax.studies import paper as studies
from cinfer_jax.synthetic.generator import SyntheticConfig

COLUMNS = {"combined": "combined tallies", "penalized": "penalised kinematic",
           "bic": "BIC (kinematic + wrench)", "bic_kinematic": "BIC (kinematic only)"}


def pose_only(demo):
    zero = np.zeros((len(demo), 3))
    return cj.Demonstration.from_arrays(demo.time, demo.position, demo.quat, zero, zero)


def log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def experiment2(noise_scale, demonstrators, trials, training, seed=0):
    population = studies.Population(demonstrators=demonstrators, trials=trials, seed=seed,
                                     synthetic=SyntheticConfig(noise_scale=noise_scale))
    config = studies.SelectionStudyConfig(population=population, training_per_model=training)
    recordings = studies.selection_recordings(config.models, population)
    out = {}
    for tag, recs in (("with_wrench", recordings),
                      ("pose_only", {m: [pose_only(d) for d in ds] for m, ds in recordings.items()})):
        t0 = time.perf_counter()
        result = studies.selection_study(recs, config)
        out[tag] = {"accuracy": result["accuracy"], "test_segments": result["split"].count("test"),
                    "segments": len(result["labels"]), "beta": result["beta"], "gamma": result["gamma"],
                    "test_segments_with_ties": result["test_segments_with_ties"],
                    "confusion": result["confusion"], "classes": result["classes"],
                    "seconds": round(time.perf_counter() - t0, 1)}
        log(f"experiment 2, noise x{noise_scale:g}, {tag}: {result['accuracy']} ({out[tag]['seconds']} s)")
    return out


def experiment3(noise_scale, demonstrations):
    population = studies.Population(demonstrators=demonstrations, trials=1,
                                    synthetic=SyntheticConfig(noise_scale=noise_scale))
    config = studies.SituatedStudyConfig(population=population)
    t0 = time.perf_counter()
    result = studies.situated_study(config, selectors=tuple(COLUMNS), pose_only=True)
    out = {"by_selector": result["by_selector"], "pose_only": result.get("pose_only"),
           "demonstrations": demonstrations, "seconds": round(time.perf_counter() - t0, 1)}
    log(f"experiment 3, noise x{noise_scale:g}: "
        + ", ".join(f"{n} {v['correct']}/{v['constraints']}" for n, v in result["by_selector"].items())
        + f"; pose only {out['pose_only']} ({out['seconds']} s)")
    return out


def figure(results, path):
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, exp in zip(axes, ("experiment2", "experiment3")):
        labels, values = [], []
        for noise in results[exp]:
            r = results[exp][noise]
            if exp == "experiment2":
                acc = r["with_wrench"]["accuracy"]
                pose = r["pose_only"]["accuracy"]
                row = [acc["combined"], acc["penalized"], acc["bic"], acc["bic_kinematic"],
                       pose["penalized"], pose["bic_kinematic"]]
            else:
                b = r["by_selector"]
                row = [b[n]["correct"] / max(b[n]["constraints"], 1) for n in COLUMNS]
                p = r["pose_only"]
                row += [p["correct"][n] / max(p["spans"], 1) for n in ("penalized", "bic_kinematic")]
            labels.append(noise)
            values.append(row)
        names = list(COLUMNS.values()) + ["pose only: penalised", "pose only: BIC"]
        x = np.arange(len(labels))
        width = 0.8 / len(names)
        for i, name in enumerate(names):
            ax.bar(x + (i - len(names) / 2 + 0.5) * width, [v[i] for v in values], width, label=name)
        ax.set_xticks(x, [f"noise {n}" for n in labels])
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("accuracy" if exp == "experiment2" else "constraints identified")
        ax.set_title("experiment 2: model selection" if exp == "experiment2" else "experiment 3: situated task")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demonstrators", type=int, default=2)
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--training", type=int, default=3, help="segments per true model for the penalty grid search")
    p.add_argument("--situated", type=int, default=3, help="espresso demonstrations per noise level (0: skip)")
    p.add_argument("--noise", default="1,10")
    p.add_argument("--population-seed", type=int, default=0, help="experiment 2's population (0: the committed one)")
    p.add_argument("--skip-experiment2", action="store_true")
    p.add_argument("--out", default="benchmarks/results/selector_study.json")
    p.add_argument("--figure", default="docs/selector_study.png", help="PNG (docs/ is where figures are tracked)")
    args = p.parse_args(argv)
    from cinfer_jax.jit import programs  # noqa: PLC0415

    programs.enable_persistent_cache("/tmp/cinfer-selector-study-cache")
    results = {"population": {"experiment2": f"{args.demonstrators} demonstrators x {args.trials} trials x 10 s per "
                                             f"true model, 8 true models, segments of 3.33 s, {args.training} per model "
                                             f"for training, population seed {args.population_seed}", "experiment3": f"{args.situated} espresso demonstrations"},
               "experiment2": {}, "experiment3": {}}
    t0 = time.perf_counter()
    for noise in [float(x) for x in args.noise.split(",")]:
        key = f"x{noise:g}"
        if not args.skip_experiment2:
            results["experiment2"][key] = experiment2(noise, args.demonstrators, args.trials, args.training,
                                                      args.population_seed)
        if args.situated:
            try:
                results["experiment3"][key] = experiment3(noise, args.situated)
            except Exception:  # noqa: BLE001  keep experiment 2's numbers if experiment 3 fails
                import traceback  # noqa: PLC0415

                traceback.print_exc()
        Path(args.out).write_text(json.dumps(results, indent=1))
    results["seconds"] = round(time.perf_counter() - t0, 1)
    Path(args.out).write_text(json.dumps(results, indent=1))
    if args.situated:
        log(f"figure: {figure(results, Path(args.figure))}")
    log(f"done in {results['seconds']} s")


if __name__ == "__main__":
    main()

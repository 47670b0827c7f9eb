"""Calibration of the fit uncertainty per item type and window length (40, 120 and 360
samples and the whole recording) on the project's generator and on the outside
validation set's ``fit_10s/`` recordings, in one table and one figure
(:mod:`cinfer_jax.studies.calibration`).

    python experiments/window_calibration.py [--sources synthetic,outside] [--root ../shared/validation]
        [--models a b] [--seeds 2] [--first-seed 3000] [--per-length K] [--out calib.json] [--figure calib.png]
    python experiments/window_calibration.py --from-json calib.json [--outside-json benchmarks/results/validation.json]
        --figure calib.png        (re-plot, no fitting)

The synthetic recordings mirror ``fit_10s/``: every registered model, 10 s at 120 Hz, seed
``first_seed + 2 i`` with white contact forces and ``first_seed + 2 i + 1`` with smooth ones.
Seeds from 3000 were never used to tune the method.  ``--outside-json`` takes the
outside rows from a ``benchmarks/validation.py`` run (its ``coverage`` part, the same
windows) instead of fitting them again.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import cinfer_jax as cj
from cinfer_jax.models import list_models
from cinfer_jax.studies import calibration
from cinfer_jax.synthetic import generator as synthetic

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "validation"
SOURCES = ("synthetic", "outside")


def synthetic_rows(models, seeds: int, first_seed: int, per_length: int | None) -> list[dict]:
    rows = []
    for i, name in enumerate(models):
        for s in range(seeds):
            seed = first_seed + seeds * i + s
            force = ("white", "smooth")[s % 2]
            demo, truth = synthetic.generate(name, seed=seed, config=synthetic.SyntheticConfig(
                duration=10.0, contact_force=force))
            rows += calibration.window_coverage(demo, name, truth.geometry, per_length=per_length,
                                                label={"file": f"synthetic/{name}-{seed}", "contact_force": force})
            print(f"synthetic {name} seed {seed}: {len(rows)} rows", file=sys.stderr, flush=True)
    return rows


def outside_rows(root: Path, models, per_length: int | None) -> list[dict]:
    truth = json.loads((root / "truth.json").read_text())
    rows = []
    for e in truth:
        if not e["file"].startswith("fit_10s/") or (models and e["model"] not in models):
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            demo = cj.load_csv(root / e["file"])
        rows += calibration.window_coverage(demo, e["model"], e["geometry"], per_length=per_length,
                                            label={"file": e["file"], "contact_force": e["contact_force"]})
        print(f"outside {e['file']}: {len(rows)} rows", file=sys.stderr, flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sources", default=",".join(SOURCES))
    ap.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    ap.add_argument("--models", nargs="+", default=None, help="default: every registered model")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=3000)
    ap.add_argument("--per-length", type=int, default=None,
                    help="windows per recording and length (default: as many disjoint ones as fit, at least 6)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--from-json", type=Path, default=None, help="re-summarise a previous --out instead of fitting")
    ap.add_argument("--outside-json", type=Path, default=None,
                    help="outside rows from a benchmarks/validation.py JSON instead of fitting them")
    args = ap.parse_args(argv)
    sources = [s for s in args.sources.split(",") if s]
    if unknown := [s for s in sources if s not in SOURCES]:
        ap.error(f"unknown sources {unknown}; expected some of {','.join(SOURCES)}")
    if args.models and (unknown := [m for m in args.models if m not in list_models()]):
        ap.error(f"unknown models {unknown}; registered: {', '.join(list_models())}")
    if (args.per_length is not None and args.per_length < 1) or args.seeds < 1:
        ap.error("--per-length and --seeds must be at least 1")
    t0 = time.perf_counter()
    previous = json.loads(args.from_json.read_text()) if args.from_json else {}
    rows, runs = previous.get("rows", {}), previous.get("runs", {})
    if args.outside_json:
        outside = json.loads(args.outside_json.read_text())
        rows["outside"] = outside["coverage"]["rows"]
        runs["outside"] = {"command": f"benchmarks/validation.py --parts coverage (the rows of {args.outside_json.name}; "
                                      "its note says which run)"}
    if not args.from_json:
        for source in sources:
            if source in rows:
                continue
            runs[source] = {"command": "python experiments/window_calibration.py " + " ".join(sys.argv[1:]),
                            "machine": f"{os.cpu_count()}-core {platform.machine()} CPU",
                            "date": datetime.date.today().isoformat()}
            if source == "synthetic":
                rows[source] = synthetic_rows(args.models or list_models(), args.seeds, args.first_seed,
                                              args.per_length)
            else:
                if not (args.root / "truth.json").exists():
                    ap.error(f"{args.root}: no truth.json (the outside validation set)")
                rows[source] = outside_rows(args.root, args.models, args.per_length)
    tables = {source: calibration.coverage_table(r) for source, r in rows.items()}
    out = {"rows": rows, "tables": tables, "runs": runs,
           "seconds": previous.get("seconds", 0.0) + time.perf_counter() - t0}
    for source, table in tables.items():
        print(f"RESULT {source} overall={table['overall']:.3f} worst_cell={table['worst_cell']:.2f} "
              f"cells_within={table['cells_within']:.2f} cells_consistent={table['cells_consistent']:.2f} "
              f"inconsistent={','.join(table['inconsistent']) or '-'} "
              f"identified_overall={table['identified']['overall']:.3f} "
              f"unidentified_items={table['unidentified_items']}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1))
    if args.figure:
        from cinfer_jax.plotting import plot_coverage_grid  # noqa: PLC0415

        print(plot_coverage_grid(tables, args.figure))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Collect the CSVs of a fit_vs_samples multirun and draw its figures.

    python experiments/plot_fit_vs_samples.py multirun/fit_vs_samples/<date> [--rate 120]

Writes ``fit_vs_samples.csv``, ``summary.csv`` and the figures into that directory.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import common
from cinfer_jax.studies.sweep import summarize
from fit_vs_samples import figures


def collect(root: Path, rate: float = 120.0) -> dict:
    rows = []
    for path in sorted(root.glob("*/fit_vs_samples.csv")):
        rows += common.read_csv(path)
    if not rows:
        raise SystemExit(f"no */fit_vs_samples.csv under {root}")
    summary = summarize(rows)
    common.write_csv(rows, root / "fit_vs_samples.csv")
    common.write_csv(summary, root / "summary.csv")
    return {"rows": rows, "summary": summary, "figures": figures(summary, root, rate)}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path)
    parser.add_argument("--rate", type=float, default=120.0)
    args = parser.parse_args()
    out = collect(args.root, args.rate)
    print(f"{len(out['rows'])} rows; figures: {', '.join(str(p) for p in out['figures'])}")

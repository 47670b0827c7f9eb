"""Markdown table of a fitting_speed JSON result (for the README).

    python benchmarks/summarize.py [benchmarks/results/fitting_speed.json]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def table(report: dict) -> str:
    lines = ["| model | N | (a) scipy FD ms | (b) scipy + JAX grad ms | (c) loop ms | (d) batched ms "
             "| a/d | b/d | c/d | same fit |", "|---|---|---|---|---|---|---|---|---|---|"]
    for c in report["cases"]:
        t, r = c["per_fit_s"], c["ratios"]
        same = "yes" if c["same_accuracy"] else ("ours closer" if c["d_no_worse_than_scipy"] else "no")
        lines.append(f"| {c['model']} | {c['n_samples']} | {1e3 * t['a_scipy_fd']:.0f} | {1e3 * t['b_scipy_jaxgrad']:.0f} "
                     f"| {1e3 * t['c_loop']:.2f} | {1e3 * t['d_batched']:.2f} | {r['a/d']:.0f} | {r['b/d']:.0f} "
                     f"| {r['c/d']:.2f} | {same} |")
    s = report["summary"]
    lines.append(f"| **workload** | | | | | | **{s['speedup_vs_scipy_fd']:.0f}** | **{s['speedup_vs_scipy_jaxgrad']:.0f}** "
                 f"| **{s['batched_vs_loop']:.2f}** | {s['same_accuracy_cells']}/{s['cells']} |")
    return "\n".join(lines)


if __name__ == "__main__":
    path = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "results" / "fitting_speed.json")
    print(table(json.loads(path.read_text())))

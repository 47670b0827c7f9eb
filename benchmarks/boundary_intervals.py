"""Changepoint boundaries' support intervals (cinfer_jax.inference.changepoint._refine),
measured: on contiguous composites of the project's generator (the three tasks of
:data:`cinfer_jax.synthetic.composite.CONTIGUOUS_TASKS`), how often the interval of the
changepoint nearest a true boundary holds the true time, and how wide it is.

Seeds 3001-3004: held out (the interval's 1/20 support level is a convention fixed
before this was run; nothing was chosen on these seeds).

    PYTHONPATH=. python benchmarks/boundary_intervals.py [--seeds 3001,3002,3003,3004]

Writes ``benchmarks/results/boundary_intervals.json``; the last line is ``RESULT ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from changepoint_study import MODELS  # noqa: E402

from cinfer_jax.studies import paper as studies  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="3001,3002,3003,3004")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "boundary_intervals.json")
    args = ap.parse_args(argv)
    seeds = tuple(int(s) for s in args.seeds.split(",") if s)
    result = studies.contiguous_study(studies.ContiguousStudyConfig(seeds=seeds, models=MODELS),
                                      progress=lambda m: print(m, file=sys.stderr))
    out = {"seeds": list(seeds), **{k: v for k, v in result.items() if k != "recordings"},
           "recordings": [{k: r[k] for k in ("task", "seed", "boundary_errors", "found_boundaries")}
                          for r in result["recordings"]]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    print(f"RESULT boundaries={result['boundaries']} missed={result['missed']} spurious={result['spurious']} "
          f"intervals={len(result['intervals'])} interval_coverage={result['interval_coverage']} "
          f"interval_median_width_s={result['interval_median_width_s']} "
          f"clipped={sum(i['clipped'] for i in result['intervals'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

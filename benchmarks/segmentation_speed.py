"""Two steps of a changepoint ``infer``, each against the way it was done before, in one
process on the same data (the espresso composite of ``latency.py``, seed 0):

* the loaded-carry hypothesis of every changepoint window: one ``fit_carry`` per window
  (before) against ``fit_carry_windows`` (batched numpy), on the windows the search's
  first level scores;
* the standard errors of the kept pieces: refitting each chosen model to its pieces
  with the uncertainty (``fit_many``, before) against ``with_uncertainty`` at the
  selection's own fits.  Both warm (each timed on its second call).

    python benchmarks/segmentation_speed.py

Prints the times and ratios; writes ``benchmarks/results/segmentation_speed.json``.
Last line ``RESULT carry_speedup=.. identification_speedup=..``.
"""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import replace
from datetime import date
from pathlib import Path

import jax
import numpy as np

from cinfer_jax.data.batch import stack_batches
from cinfer_jax.data.noise import estimate_noise
from cinfer_jax.fitting.api import fit_many
from cinfer_jax.fitting.objectives import Method
from cinfer_jax.fitting.results import with_uncertainty
from cinfer_jax.inference import carry, changepoint, segmentation
from cinfer_jax.inference.selection import SelectionConfig, select_many
from cinfer_jax.models.base import get_model
from cinfer_jax.synthetic import composite

OUT = Path(__file__).resolve().parent / "results" / "segmentation_speed.json"


def best_of(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    demo, _ = composite.espresso_task(seed=0)
    models = composite.ESPRESSO_MODELS
    runs, _ = segmentation.force_segments(demo)
    cfg = changepoint.ChangepointConfig()
    rate, min_len = demo.sample_rate, int(round(cfg.min_piece_s * demo.sample_rate))
    windows = []
    for a, b in runs:
        points = [int(t) for t in changepoint.grid(a, b, rate, cfg) if a + min_len <= t <= b - min_len]
        windows += [(a, b)] + [w for t in points for w in ((a, t), (t, b))]
    costs = changepoint.WindowCosts(demo, estimate_noise(demo), models, lambda name: "wrench", cfg)
    data, scales = costs.carry_data, costs.carry_scales  # what the search scores windows with

    def loop():
        losses = []
        for a, b in windows:
            fit = carry.fit_carry(data[a:b], *scales)
            losses.append(float(np.mean(np.log1p(carry.carry_errors(fit, data[a:b], *scales)))))
        return losses

    looped = loop()
    _, batched = carry.fit_carry_windows(data, windows, *scales)
    carry_agree = float(np.max(np.abs(np.asarray(looped) - batched) / np.maximum(np.abs(looped), 1e-12)))
    t_loop, t_batched = best_of(loop), best_of(lambda: carry.fit_carry_windows(data, windows, *scales))

    # The pieces of a changepoint infer and the selection's fits of them.
    inference = segmentation.infer(demo, models=models)
    pieces = [(s.start_index, s.end_index) for s in inference.segments]
    config = SelectionConfig(models=tuple(models))
    selections = select_many([demo[a:b] for a, b in pieces], config=config)
    by_model: dict = {}
    for span, sel in zip(pieces, selections):
        by_model.setdefault(sel.model, []).append((span, sel.fits[sel.model]))

    def refit():
        for name, entries in by_model.items():
            fit_config = replace(config.fit, method=config.method_for(name), uncertainty=True)
            fit_many([demo[a:b] for (a, b), _ in entries], name, fit_config)

    def from_fits():
        for name, entries in by_model.items():
            fit_config = replace(config.fit, method=Method.parse(entries[0][1].method))
            with_uncertainty(get_model(name), fit_config, stack_batches([demo[a:b] for (a, b), _ in entries]),
                             [f for _, f in entries])

    refit(), from_fits()  # build or load the programs
    t_refit, t_from = best_of(refit), best_of(from_fits)
    ours = {name: with_uncertainty(get_model(name), replace(config.fit, method=Method.parse(e[0][1].method)),
                                   stack_batches([demo[a:b] for (a, b), _ in e]), [f for _, f in e])
            for name, e in by_model.items()}
    theirs = {name: fit_many([demo[a:b] for (a, b), _ in e], name,
                             replace(config.fit, method=config.method_for(name), uncertainty=True))
              for name, e in by_model.items()}
    worst = max(abs(a.uncertainty[k] - b.uncertainty[k]) / max(abs(b.uncertainty[k]), 1e-12)
                for name in ours for a, b in zip(ours[name], theirs[name])
                for k in b.uncertainty if k != "unidentified" and np.isfinite(b.uncertainty[k]))
    result = {
        "date": date.today().isoformat(), "machine": platform.machine(), "cpus": os.cpu_count(),
        "jax": jax.__version__, "recording": "espresso composite, seed 0",
        "carry": {"windows": len(windows), "loop_s": t_loop, "batched_s": t_batched, "speedup": t_loop / t_batched,
                  "max_relative_loss_difference": carry_agree},
        "identification": {"pieces": len(pieces), "models": sorted(by_model), "refit_s": t_refit,
                           "from_fits_s": t_from, "speedup": t_refit / t_from,
                           "max_relative_standard_error_difference_vs_refit": float(worst)},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    print(f"RESULT carry_speedup={t_loop / t_batched:.2f} identification_speedup={t_refit / t_from:.2f}")


if __name__ == "__main__":
    main()

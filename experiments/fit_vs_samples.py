"""Experiment 1: fit accuracy versus contiguous samples (paper Figs. 6 and 8).

    python experiments/fit_vs_samples.py                                   # one model, all N (fast path)
    python experiments/fit_vs_samples.py experiment=paper_fit_vs_samples   # all eight models, paper size
    python experiments/fit_vs_samples.py -m model=planar_relaxed,point_on_plane \\
        fit.method=kinematic,wrench 'n_samples=range(5,200,20)'            # one job per (model, method, N)
    python experiments/plot_fit_vs_samples.py multirun/fit_vs_samples/<date>   # figures of a multirun

Writes ``fit_vs_samples.csv`` (one row per window: model, method, n_samples, window,
recording, start, error_m, ...), ``summary.csv`` (mean and std per model, method, N) and
the figures (high-DOF and low-DOF models, and ``uncertainty_vs_samples_<method>.png``: the
fits' predicted standard errors against their actual errors, per item and N) in the Hydra
output directory.  Windows and
restarts depend only on (seed, N), so a multirun gives the same rows as the fast path.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

import common
from launch import launch
import schema
from cinfer_jax import plotting
from cinfer_jax.jit import programs
from cinfer_jax.studies.sweep import SweepConfig, fit_vs_samples, summarize

def dof_groups(models) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(high-DOF, low-DOF) models, by the models' own DOF (3 or more: high; cf. paper Figs. 6, 8)."""
    from cinfer_jax.models import get_model  # noqa: PLC0415

    models = list(dict.fromkeys(models))
    return (tuple(m for m in models if get_model(m).dof >= 3), tuple(m for m in models if get_model(m).dof < 3))


def figures(summary: list[dict], out_dir: Path, rate: float) -> list[Path]:
    paths = []
    high_dof, low_dof = dof_groups(r["model"] for r in summary)
    for name, group, title in (("fit_vs_samples_high_dof.png", high_dof, "high-DOF models"),
                               ("fit_vs_samples_low_dof.png", low_dof, "low-DOF models")):
        if any(r["model"] in group for r in summary):
            paths.append(plotting.plot_fit_vs_samples(summary, group, out_dir / name, title, rate))
    models = list(dict.fromkeys(r["model"] for r in summary))
    for method in dict.fromkeys(r["method"] for r in summary):
        if any(k.startswith("pred_") for r in summary if r["method"] == method for k in r):
            paths.append(plotting.plot_uncertainty_vs_samples(
                summary, models, out_dir / f"uncertainty_vs_samples_{method}.png",
                f"predicted vs actual error ({method})", method))
    return paths


def sweep_config(cfg: DictConfig) -> SweepConfig:
    """The library's SweepConfig: ``fit.method=both`` compares the two methods, ``n_samples`` one N."""
    methods = schema.BOTH_METHODS if cfg.fit.method == schema.BOTH else (cfg.fit.method,)
    counts = (cfg.n_samples,) if cfg.n_samples is not None else tuple(cfg.sample_counts)
    return schema.build(SweepConfig, cfg, sample_counts=counts, methods=methods,
                        fit=common.fit_config(cfg.fit, method="wrench"), metric=schema.make(cfg.metrics))


def run(cfg: DictConfig, out_dir: Path) -> dict:
    models = list(cfg.models) if cfg.models else [cfg.model.name]
    sweep = sweep_config(cfg)
    counts, methods = sweep.sample_counts, sweep.methods
    rows = []
    for model in models:
        recordings = common.sweep_recordings(cfg, model)
        common.progress(f"{model}: {len(recordings)} recordings, N in {list(counts)}, methods {list(methods)}")
        rows += fit_vs_samples(model, recordings, sweep, common.progress)
        programs.clear()  # bounded memory across models (see cinfer_jax.jit.programs)
    summary = summarize(rows)
    common.write_csv(rows, out_dir / "fit_vs_samples.csv")
    common.write_csv(summary, out_dir / "summary.csv")
    paths = figures(summary, out_dir, cfg.data.rate) if cfg.figures else []
    return {"rows": rows, "summary": summary, "figures": paths}


schema.register()


@hydra.main(config_path="../configs", config_name="fit_vs_samples", version_base="1.3")
def main(cfg: DictConfig) -> None:
    out = common.output_dir()
    result = run(cfg, out)
    for row in result["summary"]:
        common.progress(f"{row['model']:18s} {row['method']:9s} N={row['n_samples']:4d} "
                        f"error {1e3 * row['mean_error_m']:8.2f} +- {1e3 * row['std_error_m']:.2f} mm")
    common.progress(f"wrote {out / 'fit_vs_samples.csv'}")


if __name__ == "__main__":
    launch(main)

"""Shared glue of the experiment scripts: Hydra config -> library objects, output files.

Thin on purpose: everything that computes lives in ``cinfer_jax``.
"""

from __future__ import annotations

import csv
import logging
import sys
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import cinfer_jax as cj
import schema
from cinfer_jax.studies import paper as studies
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.cli import setup_compilation_cache
from cinfer_jax.inference.selection import SelectionConfig
from cinfer_jax.studies.sweep import Recording, independent_reference

log = logging.getLogger("cinfer_jax.experiments")


def progress(message: str) -> None:
    """Per-step log lines, so long runs show where they are (Hydra also files them)."""
    log.info(message)
    if not logging.getLogger().handlers:  # plain `run()` from a test or notebook
        print(message, file=sys.stderr, flush=True)


def output_dir() -> Path:
    """The Hydra job's output directory, with the persistent compilation cache switched
    on first, so reruns skip compilation (``CINFER_CACHE_DIR=off`` disables it)."""
    setup_compilation_cache()
    return Path(HydraConfig.get().runtime.output_dir)


def fit_config(fit: DictConfig, method: str | None = None) -> cj.FitConfig:
    """The FitConfig of a ``fit`` node (``method`` replaces ``fit.method``, e.g. ``both``)."""
    return schema.make(fit, **({"method": method} if method else {}))


def synthetic_config(data: DictConfig) -> synthetic.SyntheticConfig:
    return schema.build(synthetic.SyntheticConfig, data)


def population(cfg: DictConfig) -> studies.Population:
    return schema.make(cfg.population, seed=cfg.population.seed + cfg.data.seed, synthetic=synthetic_config(cfg.data))


def selection_config(cfg: DictConfig, models, methods=None) -> SelectionConfig:
    """Candidates ``models``, per-model ``methods`` (default: ``fit.method``), fitting
    ``fit``, metrics ``metrics``, thresholds and beta, gamma ``selection``."""
    return schema.make(cfg.selection, models=tuple(models), methods=dict(methods or {}), default_method=cfg.fit.method,
                       fit=fit_config(cfg.fit), metrics=schema.make(cfg.metrics))


def load_csv(data: DictConfig, path) -> cj.Demonstration:
    return cj.load_csv(path, **{k: data[k] for k in schema.CSV_OPTIONS})


def csv_recordings(data: DictConfig, model: str) -> list:
    """All ``<path>/<model>/*.csv`` recordings (sorted by name); a clear error if none."""
    folder = Path(data.path or "") / model
    files = sorted(folder.glob("*.csv"))
    if not files:
        raise FileNotFoundError(f"no recordings for {model!r}: expected CSV files in {folder}")
    return [load_csv(data, f) for f in files]


def sweep_recordings(cfg: DictConfig, model: str) -> list[Recording]:
    """Synthetic population, or CSV recordings.  With CSV data, point-on-plane and
    point-on-line fits are scored on the *next* recording of the same model (all of a
    model's recordings must then show the same physical constraint, as on a test bed)."""
    if cfg.data.kind == "synthetic":
        return studies.sweep_recordings(model, population(cfg))
    if cfg.data.kind != "csv":
        raise ValueError(f"unknown data.kind {cfg.data.kind!r} (synthetic or csv)")
    demos = csv_recordings(cfg.data, model)
    if independent_reference(model) and len(demos) > 1:
        return [Recording(d, demos[(i + 1) % len(demos)]) for i, d in enumerate(demos)]
    return [Recording(d, d) for d in demos]


def write_csv(rows: list[dict], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        # The union of the rows' columns: models differ in their uncertainty columns.
        names = list(dict.fromkeys(k for row in rows for k in row)) if rows else ["empty"]
        writer = csv.DictWriter(handle, fieldnames=names, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return path


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as handle:
        return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def _number(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text

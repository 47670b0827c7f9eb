"""Experiment 2: model selection (paper Fig. 9).

    python experiments/model_selection.py                              # paper size (9 x 2 per model)
    python experiments/model_selection.py population.demonstrators=3   # smaller
    python experiments/model_selection.py data=csv_dir data.path=recordings/   # <path>/<model>/*.csv

Segments of 3.33 s from demonstrations of every model, every candidate fitted
kinematically (as in the paper), then selected by kinematic tallies, by the penalised
kinematic likelihood (beta, gamma grid-searched on a training split of 10 segments per
model), by combined kinematic + wrench tallies and by the robust BIC on kinematic + wrench
and on kinematic residuals (:mod:`cinfer_jax.inference.selection`).  Writes ``results.json`` (accuracies,
beta, gamma, confusion matrices on the test split), ``choices.csv`` and
``model_selection.png`` in the Hydra output directory.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig

import common
from launch import launch
import schema
from cinfer_jax import plotting
from cinfer_jax.studies import paper as studies

TITLES = {"kinematic": "kinematic", "penalized": "penalised kinematic", "combined": "kinematic + wrench",
          "bic": "BIC (kinematic + wrench)", "bic_kinematic": "BIC (kinematic only)"}


def study_config(cfg: DictConfig) -> studies.SelectionStudyConfig:
    return schema.build(studies.SelectionStudyConfig, cfg, population=common.population(cfg),
                        selection=common.selection_config(cfg, cfg.models))


def run(cfg: DictConfig, out_dir: Path) -> dict:
    config = study_config(cfg)
    models, population = config.models, config.population
    if cfg.data.kind == "csv":
        recordings = {m: common.csv_recordings(cfg.data, m) for m in models}
    else:
        recordings = studies.selection_recordings(models, population)
    result = studies.selection_study(recordings, config, common.progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(result, indent=2))
    rows = [{"label": y, "split": s, **{k: v[i] for k, v in result["choices"].items()}}
            for i, (y, s) in enumerate(zip(result["labels"], result["split"]))]
    common.write_csv(rows, out_dir / "choices.csv")
    if cfg.figures:
        classes = result["classes"]
        panels = [(result["confusion"][k], classes, classes,
                   f"{TITLES[k]}: {result['accuracy'][k]:.2f}"
                   + (f"\n(beta {result['beta']:.2f}, gamma {result['gamma']:.2f})" if k == "penalized" else ""))
                  for k in TITLES]
        result["figure"] = plotting.plot_confusions(panels, out_dir / "model_selection.png",
                                                    "model selection accuracy (test split)")
    return result


schema.register()


@hydra.main(config_path="../configs", config_name="model_selection", version_base="1.3")
def main(cfg: DictConfig) -> None:
    out = common.output_dir()
    result = run(cfg, out)
    common.progress(f"accuracy {result['accuracy']}, beta {result['beta']:.2f}, gamma {result['gamma']:.2f}")


if __name__ == "__main__":
    launch(main)

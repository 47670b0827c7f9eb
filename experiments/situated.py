"""Experiment 3: the situated (espresso) task, end to end (paper Fig. 10).

    python experiments/situated.py                         # 9 demonstrators x 2 trials
    python experiments/situated.py lift_cup_probability=0  # always slide the cup

Each synthetic demonstration slides a cup (planar-relaxed; with some probability the cup
is lifted instead, so there is no planar constraint), pulls a drawer (prismatic-relaxed),
carries a pod (loaded free motion) and closes a lever (axial-relaxed).  Inferred with
the three relaxed models, the 1-DOF ones fitted kinematically as in the paper.  Writes
``results.json`` (confusion matrix with "missed" and "rejected", correct count, rejected
extraneous segments) and ``situated.png``.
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


def study_config(cfg: DictConfig) -> studies.SituatedStudyConfig:
    selection = common.selection_config(cfg, cfg.models, {m: "kinematic" for m in cfg.kinematic_models})
    return schema.build(studies.SituatedStudyConfig, cfg, population=common.population(cfg),
                        inference=schema.make(cfg.inference, selection=selection))


def run(cfg: DictConfig, out_dir: Path) -> dict:
    if cfg.data.kind != "synthetic":
        raise ValueError("the situated study needs ground-truth spans: data.kind must be synthetic")
    result = studies.situated_study(study_config(cfg), common.progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(result, indent=2))
    if cfg.figures:
        title = (f"situated task: {result['correct']} of {result['constraints']} constraints identified,\n"
                 f"{result['extraneous_rejected']} extraneous segments rejected, "
                 f"{result['false_positives']} false positives")
        result["figure"] = plotting.plot_confusions(
            [(result["confusion"], result["rows"], result["columns"], "")], out_dir / "situated.png", title)
    return result


schema.register()


@hydra.main(config_path="../configs", config_name="situated", version_base="1.3")
def main(cfg: DictConfig) -> None:
    out = common.output_dir()
    result = run(cfg, out)
    common.progress(f"{result['correct']}/{result['constraints']} correct, "
                    f"{result['extraneous_rejected']} extraneous rejected, {result['false_positives']} false positives")


if __name__ == "__main__":
    launch(main)

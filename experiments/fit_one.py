"""Fit one model to one demonstration (synthetic or CSV), configured by Hydra.

    python experiments/fit_one.py model=point_on_plane fit=kinematic data.seed=3
    python experiments/fit_one.py -m model=planar,planar_relaxed fit=wrench,kinematic

Writes ``result.json`` (fit and, for synthetic data, the geometry errors) in the Hydra
output directory.  A thin script: all logic lives in the library, which never imports Hydra.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig

import cinfer_jax as cj
import common
from launch import launch
import schema
from cinfer_jax.inference import evaluation
from cinfer_jax.synthetic import generator as synthetic


def run(cfg: DictConfig, out_dir: Path) -> dict:
    config = common.fit_config(cfg.fit)  # a bad option fails before any data is made or read
    truth = None
    if cfg.data.kind == "synthetic":
        demo, truth = synthetic.generate(cfg.model.name, seed=cfg.data.seed, config=common.synthetic_config(cfg.data))
    elif cfg.data.kind == "csv":
        demo = common.load_csv(cfg.data, cfg.data.path)
    else:
        raise ValueError(f"unknown data.kind {cfg.data.kind!r} (synthetic or csv)")
    result = cj.fit(demo, cfg.model.name, config=config).to_dict()
    if truth is not None:
        result["errors"] = evaluation.geometry_errors(truth.geometry, result["geometry"])
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "result.json").write_text(json.dumps(result, indent=2))
    return result


schema.register()


@hydra.main(config_path="../configs", config_name="fit_one", version_base="1.3")
def main(cfg: DictConfig) -> None:
    out = common.output_dir()
    result = run(cfg, out)
    print(json.dumps({"model": result["model"], "method": result["method"], "errors": result.get("errors")}))


if __name__ == "__main__":
    launch(main)

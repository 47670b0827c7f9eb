"""Structured configs (dataclasses) for the experiment scripts: Hydra validates every
composed config against them, so a wrong type is a clear error at start-up, e.g.
``windows=many`` -> "Value 'many' of type 'str' could not be converted to Integer".

Registered in Hydra's ConfigStore by :func:`register`; each primary config in
``configs/`` lists its schema first in its defaults.  Only the experiment scripts import
this module; the library never imports Hydra.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class ModelConf:
    name: str = MISSING


@dataclass
class FitConf:
    method: str = "wrench"  # wrench | kinematic (| both, in fit_vs_samples: compare the two)
    restarts: int = 8
    irls_iterations: int = 10
    irls_exponent: float = 1.0
    solver: str = "lm"  # lm | bfgs
    solver_iterations: int = 10


@dataclass
class NoiseConf:
    position: float = 3.0e-4
    orientation_deg: float = 0.3
    force: float = 0.05
    moment: float = 0.005


@dataclass
class DataConf:
    kind: str = "synthetic"  # synthetic | csv
    seed: int = 0
    duration: float = 10.0
    rate: float = 120.0
    noise: NoiseConf = field(default_factory=NoiseConf)
    friction: float = 0.3
    path: Optional[str] = None  # csv: a file (fit_one) or a directory <path>/<model>/*.csv
    wrench_frame: str = "world"


@dataclass
class PopulationConf:
    demonstrators: int = 9
    trials: int = 2
    seed: int = 0


@dataclass
class FitOneConf:
    model: ModelConf = field(default_factory=ModelConf)
    fit: FitConf = field(default_factory=FitConf)
    data: DataConf = field(default_factory=DataConf)


@dataclass
class StudyConf:
    """What every experiment shares: fitting, data, the demonstrator population."""

    fit: FitConf = field(default_factory=FitConf)
    data: DataConf = field(default_factory=DataConf)
    population: PopulationConf = field(default_factory=PopulationConf)
    figures: bool = True


@dataclass
class FitVsSamplesConf(StudyConf):
    model: ModelConf = field(default_factory=ModelConf)
    models: Optional[List[str]] = None  # several models in one process; null: [model.name]
    n_samples: Optional[int] = None  # one N (a multirun job); null: all of sample_counts
    sample_counts: List[int] = field(default_factory=lambda: [5, 10, 20, 40, 60, 90, 120, 180, 240, 360, 480, 600])
    windows: int = 16
    reference_stride: int = 4
    seed: int = 0


@dataclass
class ModelSelectionConf(StudyConf):
    models: List[str] = MISSING
    segment_seconds: float = 3.33
    training_per_model: int = 10


@dataclass
class SituatedConf(StudyConf):
    models: List[str] = MISSING
    kinematic_models: List[str] = MISSING  # fitted by the kinematic method (the paper: 1-DOF ones)
    lift_cup_probability: float = 0.3333333333333333
    piece_seconds: float = 3.0
    min_iou: float = 0.5


SCHEMAS = {"fit_one_schema": FitOneConf, "fit_vs_samples_schema": FitVsSamplesConf,
           "model_selection_schema": ModelSelectionConf, "situated_schema": SituatedConf}


def register() -> None:
    cs = ConfigStore.instance()
    for name, node in SCHEMAS.items():
        cs.store(name=name, node=node)

"""The Hydra launcher configs (configs/hydra/launcher/) compose with every experiment
config, name the plugin the ``.[cluster]`` extra installs, and carry the plugin's fields.
Composing does not import the plugin, so this runs with ``.[test]`` alone."""

import re
import sys
import tomllib
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
LAUNCHER_DIR = CONFIGS / "hydra" / "launcher"
sys.path.insert(0, str(ROOT / "experiments"))

import schema  # noqa: E402

schema.register()

PRIMARY = sorted(p.stem for p in CONFIGS.glob("*.yaml"))
# launcher config -> (its _target_, the distribution that provides it)
PLUGINS = {
    "joblib_local": ("hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", "hydra-joblib-launcher"),
    "slurm": ("hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher", "hydra-submitit-launcher"),
}


def composed(name, overrides):
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides), return_hydra_config=True)


def launcher(primary, name, *overrides):
    cfg = composed(primary, [f"hydra/launcher={name}", *overrides])
    assert cfg.hydra.runtime.choices["hydra/launcher"] == name
    return cfg, OmegaConf.to_container(cfg.hydra.launcher, resolve=True)


def test_every_launcher_config_is_checked():
    assert sorted(p.stem for p in LAUNCHER_DIR.glob("*.yaml")) == sorted(PLUGINS)
    assert PRIMARY == ["fit_one", "fit_vs_samples", "model_selection", "situated"]


def test_the_cluster_extra_installs_every_launcher_plugin():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    cluster = {re.split(r"[<>=!~ ;\[]", req, maxsplit=1)[0] for req in extras["cluster"]}
    assert cluster == {dist for _, dist in PLUGINS.values()}


@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_launcher_comment_names_the_extra_and_itself(name):
    text = (LAUNCHER_DIR / f"{name}.yaml").read_text()
    assert 'pip install ".[cluster]"' in text
    assert re.findall(r"hydra/launcher=(\w+)", text) == [name]


@pytest.mark.parametrize("primary", PRIMARY)
def test_joblib_launcher_composes(primary):
    _, job = launcher(primary, "joblib_local")
    assert job["_target_"] == PLUGINS["joblib_local"][0]
    assert job["n_jobs"] == 2 and job["prefer"] == "processes" and job["pre_dispatch"] == "2*n_jobs"
    assert job["backend"] is None and job["timeout"] is None and job["mmap_mode"] == "r"


@pytest.mark.parametrize("primary", PRIMARY)
def test_slurm_launcher_composes(primary):
    cfg, job = launcher(primary, "slurm", "hydra.launcher.partition=gpu", "hydra.launcher.gpus_per_node=1")
    assert job["_target_"] == PLUGINS["slurm"][0]
    assert job["submitit_folder"] == f"{cfg.hydra.sweep.dir}/.submitit/%j"
    assert job["name"] == cfg.hydra.job.name
    assert job["partition"] == "gpu" and job["gpus_per_node"] == 1
    assert (job["timeout_min"], job["cpus_per_task"], job["mem_gb"], job["nodes"], job["tasks_per_node"]) == (60, 4, 16, 1, 1)
    assert job["additional_parameters"] == {} and job["array_parallelism"] == 256

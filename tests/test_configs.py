"""Every config composes with Hydra's compose API (against its structured schema), wrong
types fail at start-up, and each experiment runs end to end at a tiny size."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf.errors import ValidationError

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
sys.path.insert(0, str(ROOT / "experiments"))

import schema  # noqa: E402

schema.register()

from cinfer_jax.models import BUILTIN_MODELS, list_models  # noqa: E402

MODELS = list_models()  # every registered model, built-in and new
PRIMARY = {"fit_one": None, "fit_vs_samples": "paper_fit_vs_samples", "model_selection": "paper_model_selection",
           "situated": "paper_situated"}
LAUNCHERS = sorted(p.stem for p in (CONFIGS / "hydra" / "launcher").glob("*.yaml"))


def composed(name, overrides=(), hydra=False):
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides), return_hydra_config=hydra)


def test_one_model_config_accepts_any_registered_model():
    assert [p.stem for p in (CONFIGS / "model").glob("*.yaml")] == ["default"]
    assert composed("fit_one").model.name == "planar_relaxed"


def test_model_config_imports_a_user_module(tmp_path):
    """``model.name=<file.py>:<name>`` imports the module that registers the model."""
    import cinfer_jax as cj

    path = tmp_path / "my_models.py"
    path.write_text("import cinfer_jax as cj\n"
                    "from cinfer_jax.models import Param, Point\n"
                    "@cj.register_model('cfg_user_model', params={'c': Param((3,), init='position')},\n"
                    "                   friction=cj.friction.frictionless, geometry={'c': Point()})\n"
                    "def cfg_user_model(r, q, alpha):\n"
                    "    return r - alpha['c']\n")
    try:
        cfg = composed("fit_one", [f"model.name={path}:cfg_user_model"])
        assert cj.get_model(cfg.model.name).name == "cfg_user_model" and cj.get_model("cfg_user_model").dof == 3
    finally:
        cj.models.unregister_model("cfg_user_model")


def test_every_experiment_file_is_used():
    used = set(PRIMARY.values()) | {"tiny"}
    assert {p.stem for p in (CONFIGS / "experiment").glob("*.yaml")} == used - {None}


@pytest.mark.parametrize("fit", ["wrench", "kinematic"])
@pytest.mark.parametrize("model", MODELS)
def test_model_and_fit_configs_compose(model, fit):
    cfg = composed("fit_one", [f"model.name={model}", f"fit={fit}"])
    assert cfg.model.name == model and cfg.fit.method == fit and cfg.fit.restarts >= 1


@pytest.mark.parametrize("primary", sorted(PRIMARY))
def test_primary_and_experiment_configs_compose(primary):
    cfg = composed(primary)
    assert cfg.fit.restarts >= 1 and cfg.data.kind == "synthetic"
    if PRIMARY[primary]:
        paper = composed(primary, [f"experiment={PRIMARY[primary]}"])
        assert paper.population.demonstrators == 9 and paper.population.trials == 2
        tiny = composed(primary, ["experiment=tiny"])
        assert tiny.population.demonstrators == 1
    for data in ("synthetic", "csv_dir"):
        assert composed(primary, [f"data={data}"]).data.kind in ("synthetic", "csv")


def test_paper_sweep_covers_all_models():
    cfg = composed("fit_vs_samples", ["experiment=paper_fit_vs_samples"])
    assert sorted(cfg.models) == sorted(BUILTIN_MODELS) and cfg.fit.method == "both" and max(cfg.sample_counts) == 600


@pytest.mark.parametrize("launcher", LAUNCHERS)
def test_launcher_configs_compose(launcher):
    cfg = composed("fit_vs_samples", [f"hydra/launcher={launcher}"], hydra=True)
    assert cfg.hydra.launcher._target_.startswith("hydra_plugins.")
    assert cfg.hydra.sweep._get_node("dir")._value().startswith("multirun/${hydra.job.name}")


@pytest.mark.parametrize("override, field", [("windows=many", "windows"), ("fit.restarts=2.5", "restarts"),
                                             ("figures=maybe", "figures"), ("sample_counts=[5,x]", "sample_counts")])
def test_wrong_types_fail_at_startup(override, field):
    with pytest.raises(Exception) as info:
        composed("fit_vs_samples", [override])
    cause = info.value.__cause__ or info.value
    assert isinstance(cause, ValidationError) and f"full_key: {field}" in str(cause).replace("fit.", "")


def test_unknown_keys_fail_at_startup():
    with pytest.raises(Exception, match="windoows"):
        composed("fit_vs_samples", ["windoows=3"])


def test_fit_one_runs_tiny(tmp_path):
    import fit_one

    cfg = composed("fit_one", ["model.name=planar_relaxed", "data.duration=2.0", "fit.restarts=2", "fit.irls_iterations=2"])
    result = fit_one.run(cfg, tmp_path)
    assert (tmp_path / "result.json").exists()
    assert result["errors"]["normal"] < 2.0


TINY_SWEEP = ["experiment=tiny", "population.trials=1", "model.name=planar_relaxed", "sample_counts=[12,40]", "windows=2",
              "reference_stride=8"]


def test_fit_vs_samples_tiny_and_multirun_equal(tmp_path):
    import fit_vs_samples
    import plot_fit_vs_samples

    fast = fit_vs_samples.run(composed("fit_vs_samples", TINY_SWEEP), tmp_path / "fast")
    assert (tmp_path / "fast" / "fit_vs_samples.csv").exists() and (tmp_path / "fast" / "summary.csv").exists()
    assert [p.name for p in fast["figures"]] == ["fit_vs_samples_high_dof.png"]
    assert fast["figures"][0].stat().st_size > 10_000
    assert len(fast["rows"]) == 2 * 2 * 2 and all(math.isfinite(r["error_m"]) for r in fast["rows"])
    # One multirun job: one (method, N).  Same windows, restarts and padding -> same numbers.
    jobs = tmp_path / "multirun"
    for i, (method, n) in enumerate([("wrench", 40), ("kinematic", 12)]):
        job = fit_vs_samples.run(composed("fit_vs_samples", TINY_SWEEP + [f"fit.method={method}", f"n_samples={n}",
                                                                          "figures=false"]), jobs / str(i))
        ref = [r for r in fast["rows"] if r["method"] == method and r["n_samples"] == n]
        assert [(r["window"], r["start"]) for r in job["rows"]] == [(r["window"], r["start"]) for r in ref]
        np.testing.assert_allclose([r["error_m"] for r in job["rows"]], [r["error_m"] for r in ref], rtol=1e-6)
    collected = plot_fit_vs_samples.collect(jobs)
    assert len(collected["rows"]) == 4 and collected["figures"]


def test_model_selection_tiny(tmp_path):
    import model_selection

    cfg = composed("model_selection", ["experiment=tiny", "population.trials=1", "models=[planar_relaxed,prismatic_relaxed]",
                                       "training_per_model=1"])
    result = model_selection.run(cfg, tmp_path)
    assert (tmp_path / "results.json").exists() and (tmp_path / "choices.csv").exists()
    assert result["figure"].stat().st_size > 10_000
    assert len(result["labels"]) == 6 and result["split"].count("train") == 2
    assert all(0.0 <= a <= 1.0 for a in result["accuracy"].values())
    assert np.isfinite(result["beta"]) and np.isfinite(result["gamma"])
    assert sum(map(sum, result["confusion"]["combined"])) == 4  # the test split


def test_situated_tiny(tmp_path):
    import situated

    cfg = composed("situated", ["experiment=tiny", "population.trials=1", "lift_cup_probability=0.0"])
    result = situated.run(cfg, tmp_path)
    assert (tmp_path / "results.json").exists() and result["figure"].stat().st_size > 10_000
    assert result["constraints"] == 3 and sum(map(sum, result["confusion"][:-1])) == 3
    assert result["rows"][-1] == "extraneous" and sum(result["confusion"][-1]) == (
        result["extraneous_rejected"] + result["false_positives"])
    assert result["columns"][-2:] == ["missed", "rejected"]
    assert 0 <= result["correct"] <= 3 and result["extraneous_rejected"] >= 0

"""Every config composes with Hydra's compose API; the experiment runs at a tiny size."""

import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
sys.path.insert(0, str(ROOT / "experiments"))

MODELS = sorted(p.stem for p in (CONFIGS / "model").glob("*.yaml"))


def test_one_model_config_per_builtin_model():
    from cinfer_jax.models import BUILTIN_MODELS

    assert set(MODELS) == set(BUILTIN_MODELS)


@pytest.mark.parametrize("fit", ["wrench", "kinematic"])
@pytest.mark.parametrize("model", MODELS)
def test_configs_compose(model, fit):
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name="fit_one", overrides=[f"model={model}", f"fit={fit}"])
    assert cfg.model.name == model and cfg.fit.method == fit and cfg.fit.restarts >= 1


def test_fit_one_runs_tiny(tmp_path):
    import fit_one

    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(config_name="fit_one", overrides=["model=planar_relaxed", "data.duration=2.0", "fit.restarts=2",
                                                        "fit.irls_iterations=2"])
    result = fit_one.run(cfg, tmp_path)
    assert (tmp_path / "result.json").exists()
    assert result["errors"]["normal"] < 2.0

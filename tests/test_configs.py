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

from cinfer_jax.models import PAPER_MODELS, list_models  # noqa: E402
from cinfer_jax.inference.metrics import MetricConfig  # noqa: E402
from cinfer_jax.inference.tallying import Thresholds  # noqa: E402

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
    assert sorted(cfg.models) == sorted(PAPER_MODELS) and cfg.fit.method == "both" and max(cfg.sample_counts) == 600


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


# -- defaults live once, in the library; every library option reachable ------------------

def _script_objects(primary, overrides=()):
    """The library objects a script builds from its composed config (no fitting)."""
    import common
    import fit_vs_samples
    import model_selection
    import situated

    cfg = composed(primary, overrides)
    return {"fit_one": lambda: {"fit": common.fit_config(cfg.fit), "synthetic": common.synthetic_config(cfg.data)},
            "fit_vs_samples": lambda: {"sweep": fit_vs_samples.sweep_config(cfg), "population": common.population(cfg)},
            "model_selection": lambda: {"study": model_selection.study_config(cfg)},
            "situated": lambda: {"study": situated.study_config(cfg)}}[primary]()


def _library_defaults(primary):
    from dataclasses import replace

    import cinfer_jax as cj
    from cinfer_jax.studies import paper as studies
    from cinfer_jax.studies import sweep
    from cinfer_jax.synthetic import generator as synthetic

    if primary == "fit_one":
        return {"fit": cj.FitConfig(), "synthetic": synthetic.SyntheticConfig()}
    if primary == "fit_vs_samples":
        return {"sweep": sweep.SweepConfig(), "population": studies.Population()}
    if primary == "model_selection":
        study = studies.SelectionStudyConfig()
        # the script names the candidates (the library: None = study.models) and fits with
        # the default method (the library replaces fit.method by it per model)
        return {"study": replace(study, selection=replace(study.selection, models=study.models, fit=replace(
            study.selection.fit, method=study.selection.default_method)))}
    return {"study": studies.SituatedStudyConfig()}


@pytest.mark.parametrize("primary", sorted(PRIMARY))
def test_composed_configs_build_the_library_defaults(primary):
    """With no overrides every script builds exactly the library's default objects."""
    assert _script_objects(primary) == _library_defaults(primary)


def _patch_default(m, cls, name, value):
    """Change a dataclass field's default at runtime, as an edit of the library would."""
    import inspect

    init = cls.__init__
    names = [p.name for p in inspect.signature(init).parameters.values() if p.default is not p.empty]
    defaults = list(init.__defaults__)
    defaults[names.index(name)] = value
    m.setattr(init, "__defaults__", tuple(defaults))
    assert getattr(cls(), name) == value


def test_a_library_default_changed_changes_the_configs(monkeypatch):
    """No copies: defaults patched in the library show up in every composed config."""
    from cinfer_jax.inference import metrics
    from cinfer_jax.fitting import objectives
    from cinfer_jax.inference import selection
    from cinfer_jax.fitting import solvers
    from cinfer_jax.studies import paper as studies
    from cinfer_jax.studies import sweep
    from cinfer_jax.synthetic import generator as synthetic

    patches = [(objectives.ObjectiveScales, "force", 0.7), (Thresholds, "position", 4e-3),
               (selection.SelectionConfig, "beta", 1.1), (metrics.MetricConfig, "force_floor", 0.25),
               (sweep.SweepConfig, "windows", 5), (synthetic.SyntheticConfig, "duration", 7.0),
               (synthetic.NoiseConfig, "force", 0.08), (studies.Population, "trials", 3),
               (solvers.LevenbergMarquardt, "maxiter", 12), (studies.SituatedStudyConfig, "min_iou", 0.4)]
    try:
        with monkeypatch.context() as m:
            for cls, name, value in patches:
                _patch_default(m, cls, name, value)
            schema.register()
            one = _script_objects("fit_one")
            assert one["fit"].scales.force == 0.7 and one["fit"].solver.maxiter == 12
            assert one["synthetic"].duration == 7.0 and one["synthetic"].noise.force == 0.08
            swept = _script_objects("fit_vs_samples")
            assert swept["sweep"].windows == 5 and swept["sweep"].metric.force_floor == 0.25
            assert swept["population"].trials == 3 and swept["sweep"].fit.scales.force == 0.7
            study = _script_objects("model_selection")["study"]
            assert study.selection.thresholds.position == 4e-3 and study.selection.beta == 1.1
            assert study.selection.metrics.force_floor == 0.25 and study.population.synthetic.duration == 7.0
            assert _script_objects("situated")["study"].min_iou == 0.4
            for primary in PRIMARY:  # still the library's defaults, whatever they now are
                assert _script_objects(primary) == _library_defaults(primary)
    finally:
        schema.register()  # the library's real defaults again
    assert _script_objects("fit_one")["fit"].scales.force == _library_defaults("fit_one")["fit"].scales.force


REACHABLE = [  # (primary, overrides, path in the built objects, expected)
    ("fit_one", ["fit.scales.force=0.5"], "fit.scales.force", 0.5),
    ("fit_one", ["fit.scales.length=0.002"], "fit.scales.length", 0.002),
    ("fit_one", ["fit.scales.angle=0.03"], "fit.scales.angle", 0.03),
    ("fit_one", ["fit.restarts=3"], "fit.restarts", 3),
    ("fit_one", ["fit.irls_exponent=0.1"], "fit.irls_exponent", 0.1),
    ("fit_one", ["fit.explore_samples=0"], "fit.explore_samples", 0),
    ("fit_one", ["fit.polish=1"], "fit.polish", 1),
    ("fit_one", ["fit=kinematic"], "fit.method", "kinematic"),
    ("fit_one", ["fit.solver.maxiter=20"], "fit.solver.maxiter", 20),
    ("fit_one", ["fit/solver=bfgs", "fit.solver.maxls=10"], "fit.solver", "BFGS(maxiter=200, tol=1e-09, maxls=10"),
    ("fit_one", ["fit/solver=lbfgs"], "fit.solver", "LBFGS("),
    ("fit_one", ["data.noise.force=0.1"], "synthetic.noise.force", 0.1),
    ("fit_one", ["data.press_force=5.0"], "synthetic.press_force", 5.0),
    ("fit_vs_samples", ["metrics.closest_pose_iterations=5"], "sweep.metric.closest_pose_iterations", 5),
    ("fit_vs_samples", ["reference_stride=2"], "sweep.reference_stride", 2),
    ("fit_vs_samples", ["fit.method=kinematic"], "sweep.methods", ("kinematic",)),
    ("fit_vs_samples", ["fit.scales.force=0.5"], "sweep.fit.scales.force", 0.5),
    ("fit_vs_samples", ["population.seed=4", "data.seed=1"], "population.seed", 5),
    ("model_selection", ["selection.thresholds.position=0.003"], "study.selection.thresholds.position", 0.003),
    ("model_selection", ["selection.thresholds.orientation_deg=3"], "study.selection.thresholds.orientation_deg", 3.0),
    ("model_selection", ["selection.thresholds.force=0.1"], "study.selection.thresholds.force", 0.1),
    ("model_selection", ["selection.thresholds.moment=0.1"], "study.selection.thresholds.moment", 0.1),
    ("model_selection", ["selection.beta=1.2"], "study.selection.beta", 1.2),
    ("model_selection", ["selection.gamma=0.5"], "study.selection.gamma", 0.5),
    ("model_selection", ["metrics.force_floor=0.2"], "study.selection.metrics.force_floor", 0.2),
    ("model_selection", ["metrics.moment_floor=0.02"], "study.selection.metrics.moment_floor", 0.02),
    ("model_selection", ["metrics.penalty_weight=10"], "study.selection.metrics.penalty_weight", 10.0),
    ("model_selection", ["fit.scales.force=0.5"], "study.selection.fit.scales.force", 0.5),
    ("model_selection", ["betas=[1.0,2.0]"], "study.betas", (1.0, 2.0)),
    ("model_selection", ["training_per_model=3"], "study.training_per_model", 3),
    ("situated", ["inference.null_share=0.8"], "study.inference.null_share", 0.8),
    ("situated", ["inference.force_threshold=1.5"], "study.inference.force_threshold", 1.5),
    ("situated", ["selection.beta=1.2"], "study.inference.selection.beta", 1.2),
    ("situated", ["metrics.force_floor=0.2"], "study.inference.selection.metrics.force_floor", 0.2),
    ("situated", ["kinematic_models=[axial_relaxed]"], "study.inference.selection.methods", {"axial_relaxed": "kinematic"}),
    ("situated", ["piece_seconds=2.0"], "study.piece_seconds", 2.0),
]


@pytest.mark.parametrize("primary, overrides, path, expected", REACHABLE, ids=[" ".join(r[1]) for r in REACHABLE])
def test_every_library_option_is_reachable(primary, overrides, path, expected):
    from functools import reduce

    objects = _script_objects(primary, overrides)
    value = reduce(getattr, path.split(".")[1:], objects[path.split(".")[0]])
    if isinstance(expected, str) and "(" in expected:
        assert repr(value).startswith(expected)
    else:
        assert value == expected


@pytest.mark.parametrize("override, key", [("fit.scales.force=abc", "fit.scales.force"),
                                           ("selection.thresholds.positon=1", "selection.thresholds.positon"),
                                           ("metrics.force_floor=x", "metrics.force_floor")])
def test_wrong_library_options_fail_at_compose(override, key):
    with pytest.raises(Exception) as info:
        composed("model_selection", [override])
    assert key in str(info.value.__cause__ or info.value)


def test_a_wrong_method_is_one_clear_error():
    import common

    from cinfer_jax.fitting.config import FitError

    with pytest.raises(FitError, match="unknown method 'kinematc'; expected one of wrench, kinematic"):
        common.fit_config(composed("fit_one", ["fit.method=kinematc"]).fit)


def test_hydra_instantiate_builds_the_same_objects():
    """The ``_target_`` nodes are plain Hydra: ``hydra.utils.instantiate`` gives the same objects."""
    from hydra.utils import instantiate

    cfg = composed("model_selection", ["fit/solver=bfgs", "selection.thresholds.position=0.003"])
    assert instantiate(cfg.fit) == _script_objects("model_selection", ["fit/solver=bfgs"])["study"].selection.fit
    assert instantiate(cfg.selection.thresholds) == Thresholds(position=0.003)
    assert instantiate(cfg.metrics) == MetricConfig()


def test_fit_one_runs_tiny(tmp_path):
    import fit_one

    cfg = composed("fit_one", ["model.name=planar_relaxed", "data.duration=2.0", "fit.restarts=2", "fit.irls_iterations=2"])
    result = fit_one.run(cfg, tmp_path)
    assert (tmp_path / "result.json").exists()
    assert result["errors"]["normal"] < 2.0


TINY_SWEEP = ["experiment=tiny", "population.trials=1", "model.name=planar_relaxed", "sample_counts=[12,40]", "windows=2",
              "reference_stride=8"]


@pytest.mark.slow(expected_s=34)
def test_fit_vs_samples_tiny_and_multirun_equal(tmp_path):
    import fit_vs_samples
    import plot_fit_vs_samples

    fast = fit_vs_samples.run(composed("fit_vs_samples", TINY_SWEEP), tmp_path / "fast")
    assert (tmp_path / "fast" / "fit_vs_samples.csv").exists() and (tmp_path / "fast" / "summary.csv").exists()
    names = [p.name for p in fast["figures"]]
    assert names[0] == "fit_vs_samples_high_dof.png" and set(names[1:]) <= {"uncertainty_vs_samples_wrench.png",
                                                                             "uncertainty_vs_samples_kinematic.png"}
    assert all(p.stat().st_size > 10_000 for p in fast["figures"])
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


@pytest.mark.slow(expected_s=13)
def test_model_selection_tiny(tmp_path):
    import model_selection

    # selection.beta given (the README's example): used as given, never replaced by the grid search.
    cfg = composed("model_selection", ["experiment=tiny", "population.trials=1", "models=[planar_relaxed,prismatic_relaxed]",
                                       "training_per_model=1", "selection.beta=1.2"])
    result = model_selection.run(cfg, tmp_path)
    assert result["beta"] == 1.2 and result["penalty_searched"] is False
    assert (tmp_path / "results.json").exists() and (tmp_path / "choices.csv").exists()
    assert result["figure"].stat().st_size > 10_000
    assert len(result["labels"]) == 6 and result["split"].count("train") == 2
    # Measured (2026-12-25): every selector 1.0 on the 4 test items (planar-relaxed vs
    # prismatic-relaxed are far apart); the default (bic) must stay perfect, none may
    # miss more than one.
    assert result["accuracy"]["bic"] == 1.0, result["accuracy"]
    assert set(result["accuracy"]) == {"kinematic", "penalized", "combined", "bic", "bic_kinematic"}
    assert all(a >= 0.75 for a in result["accuracy"].values()), result["accuracy"]
    assert np.isfinite(result["beta"]) and np.isfinite(result["gamma"])
    assert sum(map(sum, result["confusion"]["combined"])) == 4  # the test split


@pytest.mark.slow(expected_s=38)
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

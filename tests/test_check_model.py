"""check_model over every registered model (built-in and new); the three new models
recovered by both methods, selected among all eleven, swept, drawn and listed; and
check_model catching a mis-declared model."""

import json
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

import cinfer_jax as cj
import cinfer_jax.models
from cinfer_jax import cli, testing
from cinfer_jax.core import friction
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.core.geometry import rotation_matrix
from cinfer_jax.models import PAPER_MODELS, Param, Point
from cinfer_jax.testing import check_model
from conftest import demo_and_truth, slow_beyond

NEW_MODELS = [m for m in cj.list_models() if m not in PAPER_MODELS]


def test_new_models_are_registered_and_opt_in():
    # every model file of the package registers its model, found by discovery, not a list
    files = {p.stem for p in pathlib.Path(cinfer_jax.models.__file__).parent.glob("*.py")}
    built_in = [m for m in cj.list_models() if cj.get_model(m).phi.__module__ == f"cinfer_jax.models.{m}"]
    assert set(built_in) == files - {"__init__", "_common", "base", "geometry_types", "sampling"}
    assert NEW_MODELS and set(NEW_MODELS) <= set(built_in)
    assert not any(cj.get_model(m).default_candidate for m in NEW_MODELS)
    # the joints' freedoms: a ball 3 (rotations), a cylinder 2 (slide and turn), a screw 1
    assert {m: cj.get_model(m).dof for m in NEW_MODELS} == {"ball_joint": 3, "cylindrical": 2, "screw": 1}
    assert len(PAPER_MODELS) == 8 and cj.SelectionConfig().candidates() == PAPER_MODELS
    assert [cj.get_model(m).paper_row for m in PAPER_MODELS] == list(range(1, 9))


@pytest.mark.parametrize("name", slow_beyond(cj.list_models(), keep=["planar_relaxed"], expected_s=4))
def test_check_model_quick_part(name):
    """Record, angular rows, phi on the sampler's trajectories, Jacobians three ways,
    friction synthesised = removed, finite at degenerate inputs (recovery of the eight
    built-ins is tests/test_fitting.py's)."""
    check_model(name, recovery=False)


@pytest.mark.slow(expected_s=31)
@pytest.mark.parametrize("name", NEW_MODELS)
def test_new_models_recover_by_both_methods(name):
    """10 s demos: within 1 deg / 2 mm, pitch within 5 %."""
    errors = check_model(name, seed=11, restarts=4, irls_iterations=5)
    assert set(errors) == {"wrench", "kinematic"}


@pytest.mark.slow(expected_s=30)  # compiles all eleven models' selection programs: ~180 s cold on 2 cores
@pytest.mark.parametrize("name", NEW_MODELS)
def test_selection_among_all_models_picks_new_model(name):
    demo, _ = demo_and_truth(name, seed=2, duration=3.33)
    sel = cj.select(demo, models=cj.list_models())
    assert sel.model == name, sel.likelihoods


@pytest.mark.slow(expected_s=27)
def test_new_model_is_swept_drawn_and_listed(tmp_path, capsys):
    from cinfer_jax import plotting
    from cinfer_jax.studies.sweep import Recording, SweepConfig, fit_vs_samples

    demo, truth = demo_and_truth("cylindrical", seed=2, duration=3.33)
    rows = fit_vs_samples("cylindrical", [Recording(demo, demo)],
                          SweepConfig(sample_counts=(40,), windows=2, methods=("wrench",), reference_stride=8,
                                      fit=cj.FitConfig(restarts=2, irls_iterations=2)))
    assert len(rows) == 2 and all(np.isfinite(r["error_m"]) for r in rows)
    plt = plotting._pyplot()
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    for name in cj.list_models():
        _, t = demo_and_truth(name, seed=0, duration=1.0) if name == "cylindrical" else synthetic.generate(
            name, seed=0, config=synthetic.SyntheticConfig(duration=1.0))
        before = len(ax.lines) + len(ax.collections)
        plotting.draw_constraint(ax, name, t.geometry, np.zeros((2, 3)) + 0.5, "C0")
        assert len(ax.lines) + len(ax.collections) > before, name  # every model draws something
    plt.close(fig)
    assert cli.main(["models"]) == 0
    listed = {row["name"] for row in json.loads(capsys.readouterr().out)}
    assert set(NEW_MODELS) <= listed


def _pinned(name, **overrides):
    """A ball joint declared by a user, with optional mistakes."""
    options = dict(params={"contact_body": Param((3,), init="body_vector"), "center": Param((3,), init="position")},
                   friction=friction.rotation_work, geometry={"center": Point()},
                   sampler=cj.get_model("ball_joint").sampler)
    options.update(overrides)

    @cj.register_model(name, **options)
    def pinned(r, q, alpha):
        return r + rotation_matrix(q) @ alpha["contact_body"] - alpha["center"]

    return pinned


@pytest.mark.parametrize("mistake, message", [
    ({"angular_rows": (1,)}, "angular_rows=\\(1,\\) but the rows that do not scale"),
    ({"params": {"contact_body": Param((3,)), "center": Param((3,), init="position")}}, "scale neither"),
])
def test_check_model_catches_mistakes(mistake, message):
    name = "test_pinned_wrong"
    try:
        model = _pinned(name, **mistake)
        with pytest.raises(AssertionError, match=message):
            check_model(model, recovery=False)
    finally:
        cj.models.unregister_model(name)


def test_check_model_without_a_sampler_runs_the_other_checks_and_says_what_it_skipped():
    name = "test_pinned_no_sampler"
    try:
        with pytest.warns(testing.ModelCheckWarning, match="no sampler.*skipped: phi vanishes.*friction.*recovery"):
            report = check_model(_pinned(name, sampler=None))
        assert report.skipped == ["phi vanishes on the sampler's trajectories", "friction synthesised = removed",
                                  "recovery"]
        cj.models.unregister_model(name)
        # The checks that need no sampler still run: a wrong angular_rows is caught.
        with pytest.raises(AssertionError, match="angular_rows"):
            check_model(_pinned(name, sampler=None, angular_rows=(1,)), recovery=False)
    finally:
        cj.models.unregister_model(name)


def test_check_model_catches_a_trajectory_off_the_constraint():
    name = "test_pinned_off"

    def sampler(rng, t, cfg):
        position, quat, params = cj.get_model("ball_joint").sampler(rng, t, cfg)
        return position + jnp.asarray([0.0, 0.0, 1e-3]) * np.sin(t)[:, None], quat, params

    try:
        with pytest.raises(AssertionError, match="does not vanish"):
            check_model(_pinned(name, sampler=sampler), recovery=False)
    finally:
        cj.models.unregister_model(name)

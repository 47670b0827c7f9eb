"""Metrics, selection and segmentation (paper Sections VI and VII)."""

import json

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax import cli
from cinfer_jax.synthetic import composite
from cinfer_jax.inference import metrics
from cinfer_jax.inference import segmentation
from cinfer_jax.inference import selection
from cinfer_jax.inference.tallying import Thresholds, likelihoods, penalized_choice, pick, tallies
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.models import PAPER_MODELS
from conftest import FAST_ESPRESSO, FAST_FIT, demo_and_truth

FAST = selection.SelectionConfig(fit=FAST_FIT)


def _truth_metrics(name, demo, truth, offset=None):
    params = dict(truth.params)
    if offset is not None:
        params["offset"] = params["offset"] + offset
    return metrics.sample_metrics(demo, name, params)


def test_metrics_zero_on_the_constraint_and_known_offset():
    demo, truth = demo_and_truth("planar_relaxed", seed=11)
    clean = cj.Demonstration.from_arrays(demo.time, demo.position - (demo.position @ truth.geometry["normal"] - truth.geometry["offset"])[:, None] * truth.geometry["normal"],
                                         demo.quat, demo.force, demo.moment)
    on = _truth_metrics("planar_relaxed", clean, truth)
    assert on.d_r.max() < 1e-6 and on.d_q.max() < 1e-6
    shifted = _truth_metrics("planar_relaxed", clean, truth, offset=0.01)  # plane moved 1 cm along its normal
    np.testing.assert_allclose(shifted.d_r, 0.01, rtol=2e-3)


def test_metrics_finite_when_force_or_moment_is_zero():
    demo, truth = demo_and_truth("point_on_plane", seed=11)
    zero = cj.Demonstration.from_arrays(demo.time, demo.position, demo.quat, 0 * demo.force, 0 * demo.moment)
    m = _truth_metrics("point_on_plane", zero, truth)
    for x in m:
        assert np.all(np.isfinite(x))
    assert m.e_f.max() == 0 and m.e_n.max() == 0


def test_relaxed_model_on_relaxed_data_collects_no_moment_tallies():
    demo, truth = demo_and_truth("planar_relaxed", seed=11)
    m = _truth_metrics("planar_relaxed", demo, truth)
    t = tallies(m, Thresholds())
    assert t[:, 3].mean() < 0.02 and t.mean(axis=0).max() < 0.05


def test_likelihoods_and_penalized_choice():
    lik = likelihoods({"planar": 1, "planar_relaxed": 3})
    assert lik == pytest.approx({"planar": 0.75, "planar_relaxed": 0.25})
    # equal kinematic likelihood: the penalty prefers fewer DOF (planar 3 DOF vs point_on_plane 5)
    assert penalized_choice({"point_on_plane": 0.5, "planar": 0.5}, 1.69, 0.40) == "planar"


@pytest.fixture(scope="module")
def selections():
    """3 recordings of 3.33 s per built-in model, seeds 300-302 (no selector or noise
    estimator was developed on them: the BIC's development seeds were 200-202), the middle
    one with contact forces that change from sample to sample (``contact_force="white"``)."""
    demos, labels = [], []
    for name in PAPER_MODELS:
        for seed in range(3):
            config = synthetic.SyntheticConfig(duration=3.33, contact_force="white" if seed == 1 else "smooth")
            demo, _ = synthetic.generate(name, seed=300 + seed, config=config)
            demos.append(demo)
            labels.append(name)
    return selection.select_many(demos, config=FAST), labels


@pytest.mark.slow(expected_s=123)
def test_combined_selection_accuracy(selections):
    sels, labels = selections
    acc = {k: np.mean([s.choices[k] == y for s, y in zip(sels, labels)]) for k in selection.SELECTORS}
    assert acc["combined"] >= 0.9, acc
    assert acc["bic"] >= acc["combined"] and acc["bic"] >= 0.95, acc  # the default, with wrench
    # the kinematic tallies tie rigid models with their more general relatives: reported as
    # ties, and broken towards the rigid one (issue 14); the paper's first-listed
    # tie-break confuses them
    assert acc["kinematic"] < acc["combined"], acc
    assert sum(1 for s in sels if s.ties.get("kinematic")) >= len(sels) // 3
    order = [pick(likelihoods(s.kinematic_errors), "order")[0] for s in sels]
    assert np.mean([p == y for p, y in zip(order, labels)]) < acc["combined"] - 0.3, acc
    confused = {(y, p) for p, y in zip(order, labels) if p != y}
    assert ("planar", "point_on_plane") in confused or ("planar_relaxed", "point_on_plane") in confused


@pytest.mark.slow(expected_s=1)
def test_fit_penalty_grid_search(selections):
    sels, labels = selections
    beta, gamma, acc = selection.fit_penalty(sels, labels, betas=np.linspace(0, 3, 7), gammas=np.linspace(0, 1, 5))
    paper = np.mean([penalized_choice(likelihoods(s.kinematic_errors), 1.69, 0.40) == y
                     for s, y in zip(sels, labels)])
    assert acc >= paper - 1e-12 and 0 <= beta <= 3 and 0 <= gamma <= 1


def test_select_api_and_unknown_names():
    demo, _ = demo_and_truth("prismatic", seed=11)
    sel = cj.select(demo[:400], models=["prismatic", "prismatic_relaxed"], config=FAST)
    assert sel.model == "prismatic" and set(sel.likelihoods) == {"prismatic", "prismatic_relaxed"}
    assert abs(sum(sel.likelihoods.values()) - 1) < 1e-12
    out = sel.to_dict()
    assert out["tie"] == sel.tie and set(out["choices"]) == set(selection.SELECTORS)
    bic = sel.as_selector("bic")
    assert bic.model == sel.choices["bic"] == "prismatic" and abs(sum(bic.likelihoods.values()) - 1) < 1e-12
    with pytest.raises(cj.UnknownModelError):
        cj.select(demo, models=["drawer"])
    with pytest.raises(ValueError, match="unknown selector"):
        cj.select(demo, selector="vote")


@pytest.mark.slow(expected_s=18)
@pytest.mark.parametrize("seed,lift", [(0, 0.0), (1, 0.0), (3, 1.0)])
def test_end_to_end_espresso(seed, lift):
    """The default (changepoint) segmentation on espresso tasks; with ``lift`` the cup is
    carried instead of slid, so two loaded carries are to be rejected whole (seed 3 was
    not used while developing the carry hypothesis that keeps their fragments out)."""
    demo, spans = composite.espresso_task(seed, lift_cup_probability=lift)
    inference = cj.infer(demo, config=FAST_ESPRESSO)
    for span in [s for s in spans if s.kind == "constraint"]:
        ious = [segmentation.span_iou((s.start_index, s.end_index), (span.start_index, span.end_index)) for s in inference.segments]
        best = int(np.argmax(ious))
        assert ious[best] >= 0.8 and inference.segments[best].model == span.model, (span, inference.to_dict())
    for carry in [s for s in spans if s.kind == "carry"]:
        assert any(segmentation.span_iou((r.start_index, r.end_index), (carry.start_index, carry.end_index)) > 0.8
                   for r in inference.rejected), (carry, inference.to_dict()["rejected"])
    assert len(inference.segments) == sum(s.kind == "constraint" for s in spans)  # nothing extraneous kept


@pytest.mark.slow(expected_s=19)
def test_no_constraint_gives_empty_segments():
    demo, spans = composite.composite([("carry", 2.0)], seed=3)
    still = cj.Demonstration.from_arrays(demo.time, demo.position, demo.quat, 0 * demo.force + np.random.default_rng(0).normal(scale=0.05, size=demo.force.shape),
                                         demo.moment)
    assert cj.infer(still, config=FAST_ESPRESSO).segments == []


def test_a_dip_shorter_than_a_segment_does_not_end_a_force_run():
    """A contact force passing near zero for fewer than ``min_segment_samples`` samples
    (the outside screw recording in contact throughout was cut in two by a one-sample
    dip) stays one run; a longer drop still separates two."""
    demo, _ = composite.composite([("carry", 2.0)], seed=3)
    for dip, expected in ((3, 1), (12, 2)):
        force = np.tile([2.0, 0.0, 0.0], (len(demo), 1))
        force[180:180 + dip] = 0.0
        runs, _ = segmentation.force_segments(cj.Demonstration.from_arrays(demo.time, demo.position, demo.quat, force,
                                                                             demo.moment), threshold=1.0, smoothing=1)
        assert len(runs) == expected and runs[0][0] == 0 and runs[-1][1] == len(demo)


def test_threshold_from_noise():
    demo, _ = composite.espresso_task(0)
    sigma = segmentation.estimate_force_noise(demo.force)
    assert 0.04 < sigma < 0.06  # the generator's 0.05 N


@pytest.mark.slow(expected_s=18)
def test_a_threshold_above_the_force_itself_is_reported_and_can_be_given(tmp_path, capsys):
    """A force that varies from sample to sample more than its own size (as the outside
    recordings in contact throughout with white contact forces: threshold 7.3-8.6 N,
    median force 4.3 N) leaves no force run: ``infer`` says why and names the option (a
    recording without contact gets the same message, as the force alone cannot tell the
    two apart); the CLI's ``--force-threshold`` is the threshold used (none of it a fit).
    (The motion of a loaded carry, which no candidate explains: the fit of the whole
    recording finds no smaller sensor noise; the length of the rattle test's, so the two
    share programs.)"""
    demo, _ = composite.composite([("carry", 2.0)], seed=3)
    force = 1.0 + np.random.default_rng(3).normal(scale=3.0, size=demo.force.shape)
    shaky = cj.Demonstration.from_arrays(demo.time, demo.position, demo.quat, force, demo.moment)
    runs, threshold = segmentation.force_segments(shaky)
    assert runs == [] and threshold > np.median(np.linalg.norm(force, axis=1))
    from cinfer_jax.data.demonstration import RecordingWarning  # noqa: PLC0415

    with pytest.warns(RecordingWarning, match="for no run of 6 samples.*if the tool was in contact.*--force-threshold"):
        assert cj.infer(shaky, config=FAST_ESPRESSO).segments == []
    path = cj.save_csv(shaky, tmp_path / "shaky.csv")
    assert cli.main(["infer", str(path), "--force-threshold", "1000"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["force_threshold"] == 1000.0 and out["segments"] == []
    assert cli.main(["infer", str(path), "--force-threshold", "-1"]) == 2
    assert "--force-threshold: must be a positive number" in capsys.readouterr().err


@pytest.mark.slow(expected_s=29)
@pytest.mark.parametrize("model, seed, before", [("planar_relaxed", 61, "fragments"), ("prismatic_relaxed", 62, "nothing")])
def test_a_rattling_contact_is_found_whole_from_the_sensor_noise_a_fit_leaves(model, seed, before):
    """A bilateral contact whose reaction changes size and sign from sample to sample
    (``contact_force="rattle"``, as the outside recordings' white forces do) inflates the
    force's second differences: their threshold leaves fragments (planar-relaxed) or no
    run at all (prismatic-relaxed; every outside recording in contact throughout with
    white forces, 32 of 63).  The threshold then comes from the sensor noise a fit of the
    doubtful span leaves (planar-relaxed: its force residual), or, where the chosen model
    explains every force component (prismatic-relaxed), the fits' assumed noise, and the
    contact is found whole with its model.  Seeds 61 and 62 were not used in development."""
    demo, _ = synthetic.generate(model, seed=seed, config=synthetic.SyntheticConfig(duration=3.0, contact_force="rattle"))
    runs, threshold = segmentation.force_segments(demo)
    assert (len(runs) > 1 if before == "fragments" else runs == [])  # the failure this fixes
    result = cj.infer(demo, config=FAST_ESPRESSO)
    assert [s.model for s in result.segments] == [model]
    assert result.segments[0].end_index - result.segments[0].start_index >= 0.95 * len(demo)
    assert result.force_threshold < 0.5 * threshold
    assert result.force_threshold_source == ("residual" if before == "fragments" else "assumed")
    assert result.to_dict()["force_threshold_source"].startswith("twice the")


@pytest.mark.slow(expected_s=34)
def test_cli_infer_and_select(tmp_path, capsys):
    demo, _ = composite.espresso_task(1)
    path = cj.save_csv(demo, tmp_path / "esp.csv")
    assert cli.main(["infer", str(path), "--models", ",".join(composite.ESPRESSO_MODELS), "--figure", str(tmp_path / "f.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["segments"]) >= 3 and set(out["segments"][0]) >= {"start_index", "end_index", "start_time", "end_time", "model", "likelihoods", "geometry"}
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert cli.main(["infer", str(path), "--models", "planar,lever"]) == 2
    assert "unknown model 'lever'" in capsys.readouterr().err

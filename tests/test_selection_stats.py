"""Ties, parameter counts and the BIC selector's statistics (issue 14).  Host-only: no
fitting, nothing compiled."""

import numpy as np
import pytest

from cinfer_jax.inference import selection
from cinfer_jax.inference.bic import bic_scores, moving_samples, posterior
from cinfer_jax.inference.tallying import param_count, penalized_scores, pick
from cinfer_jax.inference.metrics import SampleMetrics


def test_ties_are_reported_and_go_to_the_more_constrained_model():
    choice, tied = pick({"planar_relaxed": 0.5, "planar": 0.5})
    assert choice == "planar" and set(tied) == {"planar", "planar_relaxed"}
    # fewer DOF first (prismatic 1 DOF, 7 effective parameters beats prismatic_relaxed 4 DOF, 4)
    assert pick({"prismatic_relaxed": 0.5, "prismatic": 0.5})[0] == "prismatic"
    # the paper's arbitrary order: the first listed, still reported as a tie
    assert pick({"planar_relaxed": 0.5, "planar": 0.5}, "order") == ("planar_relaxed",
                                                                               ["planar_relaxed", "planar"])
    assert pick({"planar_relaxed": 0.6, "planar": 0.4}) == ("planar_relaxed", [])
    with pytest.raises(ValueError, match="unknown tie_break"):
        pick({"planar": 1.0}, "coin")


def test_penalty_counts_effective_or_paper_and_paper_config():
    assert param_count("axial_relaxed") == 6 and param_count("axial_relaxed", "paper") == 8
    lik = {"axial_relaxed": 0.5, "prismatic_relaxed": 0.5}
    eff = penalized_scores(lik, 0.0, 1.0)
    paper = penalized_scores(lik, 0.0, 1.0, "paper")
    assert eff["axial_relaxed"] - paper["axial_relaxed"] == pytest.approx(-2.0)
    cfg = selection.SelectionConfig.paper()
    assert (cfg.tie_break, cfg.param_counts) == ("order", "paper")
    assert selection.SelectionConfig().tie_break == "parsimony"
    with pytest.raises(ValueError, match="unknown param_counts"):
        selection.SelectionConfig(param_counts="chi")


def _metrics(d_r, d_q, f_res, n_res):
    z = np.zeros_like(d_r)
    return SampleMetrics(d_r, d_q, z, z, f_res, n_res)


UNITS = (1e-3, np.deg2rad(1.0), 0.3, 0.03)


def test_bic_prefers_the_constrained_model_when_both_fit_and_the_relaxed_when_it_misfits():
    """Planar data: planar_relaxed (1 residual row) fits the poses a little closer than
    planar (3 rows) at the noise, but kinematic only the latent-coordinate Occam factor
    (2 more DOF per sample) outweighs that, and with wrench the constraint moments about
    the in-plane axes (0.05 N m here), which a point contact cannot transmit, do;
    planar-relaxed data (rotation out of the plane): planar is far off and loses."""
    rng = np.random.default_rng(0)
    n = 400
    noise = lambda rows: np.sqrt(np.sum(rng.normal(scale=0.3, size=(n, rows)) ** 2, axis=1))  # noqa: E731
    zero = np.zeros(n)
    planar_data = {"planar": _metrics(1e-3 * noise(1), np.deg2rad(1.0) * noise(2), 0.3 * noise(3), 0.03 * noise(3)),
                   "planar_relaxed": _metrics(1e-3 * noise(1), zero, 0.3 * noise(3), 0.05 + 0.03 * noise(5))}
    bic, kin = bic_scores(planar_data, UNITS, widths=(4.0, 4.0))
    assert kin["planar"] > kin["planar_relaxed"] and bic["planar"] > bic["planar_relaxed"]
    probs = posterior(bic)
    assert probs["planar"] > 0.99 and sum(probs.values()) == pytest.approx(1.0)
    relaxed_data = dict(planar_data, planar=_metrics(1e-3 * noise(1), np.deg2rad(15.0) * np.abs(rng.normal(size=n)),
                                                     0.3 * noise(3), 0.03 * noise(3)))
    bic, kin = bic_scores(relaxed_data, UNITS, widths=(4.0, 4.0))
    assert kin["planar_relaxed"] > kin["planar"] and bic["planar_relaxed"] > bic["planar"]
    # pose only: the "with wrench" score is the kinematic one
    bic, kin = bic_scores(relaxed_data, UNITS, widths=(4.0, 4.0), wrench=False)
    assert bic == kin


def test_bic_penalty_uses_effective_parameters_and_samples():
    """Identical residuals: the scores differ by exactly (k_a - k_b) / 2 ln n (with
    wrench, where DOF + k_eq = 6 for both)."""
    n = 100
    m = _metrics(np.full(n, 1e-4), np.zeros(n), np.full(n, 0.01), np.zeros(n))
    bic, _ = bic_scores({"axial_relaxed": m, "prismatic_relaxed": m}, UNITS, widths=(3.0, 3.0))
    assert bic["prismatic_relaxed"] - bic["axial_relaxed"] == pytest.approx(0.5 * (6 - 4) * np.log(n))


def test_selection_output_names_ties():
    sel = selection.Selection("planar", "combined", {"planar": 0.5, "planar_relaxed": 0.5}, {}, {}, {},
                              {"combined": "planar"}, {}, ties={"combined": ["planar", "planar_relaxed"]})
    assert sel.to_dict()["tie"] == ["planar", "planar_relaxed"]
    assert sel.as_selector("combined").tie == ["planar", "planar_relaxed"]


def test_bic_outliers_cost_a_bounded_amount_the_same_for_every_model():
    """A stretch of free-space samples (far from every model) shifts every model's score
    by about the same bounded amount (at most the outlier cost ``6 ln W + ln(1/eps)``
    per sample), so it does not change the choice."""
    rng = np.random.default_rng(1)
    n = 300
    noise = lambda rows: np.sqrt(np.sum(rng.normal(scale=0.3, size=(n, rows)) ** 2, axis=1))  # noqa: E731
    truth = _metrics(1e-3 * noise(1), np.deg2rad(1.0) * noise(2), 0.3 * noise(3), 0.03 * noise(3))
    other = _metrics(1e-3 * noise(1), np.deg2rad(1.0) * noise(2), 0.3 * noise(3), 0.03 * (1.5 + noise(3)))
    clean, _ = bic_scores({"planar": truth, "planar_relaxed": other}, UNITS, widths=(4.0, 4.0))
    far = np.zeros(n, dtype=bool)
    far[:60] = True  # 20 % free space: 5 cm / 40 deg away for planar, 3 cm for the relaxed model
    truth_far = truth._replace(d_r=np.where(far, 0.05, truth.d_r), d_q=np.where(far, np.deg2rad(40), truth.d_q))
    other_far = other._replace(d_r=np.where(far, 0.03, other.d_r))
    dirty, _ = bic_scores({"planar": truth_far, "planar_relaxed": other_far}, UNITS, widths=(4.0, 4.0))
    assert clean["planar"] > clean["planar_relaxed"] and dirty["planar"] > dirty["planar_relaxed"]
    shift = {m: clean[m] - dirty[m] for m in clean}
    assert 0 < shift["planar"] < 60 * (6 * 4.0 + np.log(20.0)) + 1e-9
    assert abs(shift["planar"] - shift["planar_relaxed"]) < 0.2 * shift["planar"]


def test_bic_wrench_of_samples_at_rest_does_not_decide_against_the_relaxed_model():
    """A creeping axial_relaxed segment: the poses favour axial_relaxed (axial misses by
    ~4 sigma: 3 mm and 3 deg plus noise); at rest (2/3 of the samples) the static friction along the circle (2 N)
    is left in axial_relaxed's wrench residual, while axial's reaction span absorbs it.
    With the rest samples' wrench dropped (the same samples for both models) the choice
    is axial_relaxed; with every sample's wrench the rigid model wins on the friction."""
    rng = np.random.default_rng(2)
    n = 400
    noise = lambda rows: np.sqrt(np.sum(rng.normal(scale=0.3, size=(n, rows)) ** 2, axis=1))  # noqa: E731
    rest = np.arange(n) < 260
    relaxed = _metrics(1e-3 * noise(2), np.zeros(n), np.where(rest, 2.0, 0.0) + 0.3 * noise(4), 0.03 * noise(3))
    rigid = _metrics(3e-3 + 1e-3 * noise(5), np.deg2rad(3.0) + np.deg2rad(1.0) * noise(5), 0.3 * noise(1),
                     0.03 * noise(1))
    metrics = {"axial": rigid, "axial_relaxed": relaxed}
    every, kin = bic_scores(metrics, UNITS, widths=(4.8, 1.8))
    moving, kin_moving = bic_scores(metrics, UNITS, widths=(4.8, 1.8), moving=~rest)
    assert kin == kin_moving and kin["axial_relaxed"] > kin["axial"]
    assert every["axial"] > every["axial_relaxed"]  # the failure mode (measured on the selector study)
    assert moving["axial_relaxed"] > moving["axial"]
    # all samples moving: the same as no mask
    assert bic_scores(metrics, UNITS, widths=(4.8, 1.8), moving=np.ones(n, bool))[0] == every


def test_moving_samples_uses_the_rest_gate_thresholds():
    from cinfer_jax.data.demonstration import Demonstration
    from cinfer_jax.data.noise import NoiseModel
    from cinfer_jax.fitting.objectives import ObjectiveScales

    n = 6
    t = np.arange(n) / 120.0
    speed = np.array([0.0, 1e-3, 5e-3, 5e-3, 5e-2, 5e-2])  # m/s along x; rad/s along z below
    spin = np.array([1.0, 1.0, 1.0, 1e-3, 1.0, 0.0])
    demo = Demonstration.from_arrays(t, np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)), np.zeros((n, 3)),
                                     np.zeros((n, 3)), velocity=np.column_stack([speed, 0 * t, 0 * t]),
                                     angular_velocity=np.column_stack([0 * t, 0 * t, spin]))
    # Moving: translating *or* turning above the gate (a drawer only translates, a hinge only turns).
    quiet = NoiseModel(linear_speed=1e-4, angular_speed=1e-3)  # thresholds: the floors, 2 mm/s and 0.03 rad/s
    assert moving_samples(demo, ObjectiveScales(), quiet).tolist() == [True, True, True, True, True, True]
    still = Demonstration.from_arrays(t, np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)), np.zeros((n, 3)),
                                      np.zeros((n, 3)), velocity=np.column_stack([speed, 0 * t, 0 * t]),
                                      angular_velocity=np.zeros((n, 3)))
    assert moving_samples(still, ObjectiveScales(), quiet).tolist() == [False, False, True, True, True,
                                                                                   True]
    loud = NoiseModel(linear_speed=2e-3, angular_speed=1e-3)  # 6 x 2 mm/s = 12 mm/s
    assert moving_samples(still, ObjectiveScales(), loud).tolist() == [False] * 4 + [True, True]

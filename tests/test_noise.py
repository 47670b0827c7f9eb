"""The noise model: pose noise from fourth differences, wrench noise from what the
constraint cannot explain (never from the raw wrench's fast variation), slices keep their
recording's model, figures can be given.

Accuracy checks use the project's own generator with ``contact_force="white"`` (the
multipliers drawn afresh at every sample) at seeds 41-43, which no part of the method was
developed on; the outside validation set is not used by tests (benchmarks/validation.py).
"""

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.inference import evaluation
from cinfer_jax.data import noise
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.data.noise import estimate_noise, residual_noise, wrench_bound, with_given_noise

WHITE = synthetic.SyntheticConfig(duration=4.0, contact_force="white")
SENSOR = synthetic.NoiseConfig()  # the generator's per-axis figures: 0.05 N, 0.005 N m


def _random_residual_maps(rng, n, rank):
    """Per sample a 6 x 6 map of rank ``rank`` (an orthogonal projector in a scaled metric)."""
    maps = []
    for _ in range(n):
        basis = np.linalg.qr(rng.normal(size=(6, 6)))[0][:, :rank]
        scale = np.diag(np.r_[np.ones(3), rng.uniform(5.0, 20.0) * np.ones(3)])  # moments in their own units
        p = basis @ basis.T
        maps.append(np.linalg.inv(scale) @ p @ scale)
    return np.array(maps)


@pytest.mark.parametrize("rank, outlier_share", [(1, 0.1), (2, 0.3), (3, 0.3)])
def test_residual_noise_recovers_the_sensor_noise_through_the_residual_maps(rank, outlier_share):
    rng = np.random.default_rng(5)
    n, s_f, s_m = 600, 0.05, 0.004
    maps = _random_residual_maps(rng, n, rank)
    wrench = rng.normal(size=(n, 6)) * np.r_[s_f * np.ones(3), s_m * np.ones(3)]
    # What the residual removes is arbitrary (a reaction of any size, changing every sample).
    res = np.einsum("nij,nj->ni", maps, wrench)
    outliers = rng.random(n) < outlier_share  # static friction at rest, slips: left in the residual
    res[outliers, :3] += rng.normal(scale=1.0, size=(outliers.sum(), 3))
    sq = maps**2
    stats = np.column_stack([np.sum(res[:, :3] ** 2, 1), np.sum(res[:, 3:] ** 2, 1), sq[:, :3, :3].sum((1, 2)),
                             sq[:, :3, 3:].sum((1, 2)), sq[:, 3:, :3].sum((1, 2)), sq[:, 3:, 3:].sum((1, 2))])
    f, m, info_f, info_m = residual_noise(stats)
    # The estimator's own scatter at 600 samples: 5-13 % (sd over 8 seeds, measured); the
    # untrimmed moments would be 10-20x too large with these outliers.
    assert abs(f / s_f - 1) < 0.3 and abs(m / s_m - 1) < 0.3, (f, m)
    assert info_f > 50 and info_m > 50


def _point_contact_stats(rng, n, s_f, s_m, lever=0.13, twist_share=None):
    """Residual statistics of a point contact: the moment residual holds the force noise
    through the lever (at 13 cm about 65 % of the moment residual's variance, as on the
    outside recordings' pens), and, where given, a twist noise share
    ``twist_share (n, 2)`` of known expectation."""
    maps = []
    for _ in range(n):
        basis = np.linalg.qr(rng.normal(size=(6, 6)))[0][:, :4]
        arm = rng.normal(size=3)
        arm *= lever / np.linalg.norm(arm)
        cross = np.array([[0, -arm[2], arm[1]], [arm[2], 0, -arm[0]], [-arm[1], arm[0], 0]])
        lift = np.block([[np.eye(3), np.zeros((3, 3))], [-cross, np.eye(3)]])  # N about the origin: N_c + r x F
        units = np.diag(np.r_[np.ones(3), 10.0 * np.ones(3)])  # a projector with moments in their own units
        maps.append(lift @ np.linalg.inv(units) @ (basis @ basis.T) @ units @ np.linalg.inv(lift))
    maps = np.array(maps)
    wrench = rng.normal(size=(n, 6)) * np.r_[s_f * np.ones(3), s_m * np.ones(3)]
    res = np.einsum("nij,nj->ni", maps, wrench)
    sq = maps**2
    offsets = np.zeros((n, 2)) if twist_share is None else twist_share
    # A share of known expectation: Gaussian with that variance spread over three axes.
    res[:, :3] += rng.normal(size=(n, 3)) * np.sqrt(offsets[:, :1] / 3)
    res[:, 3:] += rng.normal(size=(n, 3)) * np.sqrt(offsets[:, 1:] / 3)
    gates = np.ones((n, 2))
    return np.column_stack([np.sum(res[:, :3] ** 2, 1), np.sum(res[:, 3:] ** 2, 1), sq[:, :3, :3].sum((1, 2)),
                            sq[:, :3, 3:].sum((1, 2)), sq[:, 3:, :3].sum((1, 2)), sq[:, 3:, 3:].sum((1, 2)),
                            np.zeros(n), gates, offsets])


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_residual_noise_separates_a_moment_residual_made_mostly_of_force_noise(seed):
    """The moment residual of a point contact is mostly the force noise through the lever;
    reading the moment part alone put its figure 1.4-1.75x too high (outside recordings),
    and so did weights that grew with a row's expectation (they were ``E^2``, not
    ``1 / E^2``: the force rows set both figures).  Seeds 11-13 (none used in developing
    the estimator)."""
    rng = np.random.default_rng(seed)
    s_f, s_m = 0.05, 0.003
    stats = _point_contact_stats(rng, 800, s_f, s_m)
    f, m, _, _ = residual_noise(stats)
    assert abs(f / s_f - 1) < 0.15 and abs(m / s_m - 1) < 0.2, (f / s_f, m / s_m)


@pytest.mark.parametrize("seed", [21, 22])
def test_residual_noise_takes_off_the_twist_noise_share(seed):
    """Where the contact point nearly stops, the friction direction's error (a known
    share, ``t_F``, ``t_M``) is many times the sensor's; taken off and those samples
    weighed down, the figures stay the sensor's (counted as noise they read 2-5x)."""
    rng = np.random.default_rng(seed)
    n, s_f, s_m = 800, 0.05, 0.003
    share = np.zeros((n, 2))
    slow = rng.random(n) < 0.3
    share[slow] = rng.uniform(0.5, 30.0, size=(slow.sum(), 1)) * np.array([4 * s_f**2, 2 * s_m**2])
    stats = _point_contact_stats(rng, n, s_f, s_m, twist_share=share)
    f, m, _, _ = residual_noise(stats)
    assert abs(f / s_f - 1) < 0.2 and abs(m / s_m - 1) < 0.25, (f / s_f, m / s_m)
    counted, _, _, _ = residual_noise(stats[:, :9])  # the same residuals without the shares
    assert counted / s_f > 1.5


def test_residual_noise_says_when_the_residual_has_no_rank():
    stats = np.zeros((100, 6))  # e.g. a prismatic joint: reaction and friction explain all six
    f, m, info_f, info_m = residual_noise(stats)
    assert np.isnan(f) and np.isnan(m) and info_f == info_m == 0.0


@pytest.fixture(scope="module")
def white_planar_relaxed():
    return [synthetic.generate("planar_relaxed", seed=seed, config=WHITE) for seed in (41, 42, 43)]


def test_white_contact_force_noise_comes_from_the_fit_residual(white_planar_relaxed):
    for demo, truth in white_planar_relaxed:
        before = estimate_noise(demo)
        assert before.force == 0.0 and before.wrench_source == noise.WRENCH_SOURCES["unknown"]
        bound_f, _ = wrench_bound(demo)
        assert bound_f > 10 * SENSOR.force  # the raw wrench's fourth differences: the chatter, not the sensor
        fit = cj.fit(demo, "planar_relaxed", restarts=4, irls_iterations=5)
        assert estimate_noise(demo) == before  # the recording is a value: the fit changed nothing in it
        after = fit.noise_model
        assert after.wrench_source == noise.WRENCH_SOURCES["residual"]
        assert abs(after.force / SENSOR.force - 1) < 0.3 and abs(after.moment / SENSOR.moment - 1) < 0.3, after
        err = evaluation.geometry_errors(truth.geometry, fit.geometry, "planar_relaxed")
        assert err["normal"] < 0.5 and err["offset"] < 1e-3, err
        assert fit.noise["estimate"]["wrench_source"] == noise.WRENCH_SOURCES["residual"]
        assert fit.noise["estimate"]["force"] == pytest.approx(after.force)


def test_a_slice_keeps_its_recordings_noise_model(white_planar_relaxed):
    demo, _ = white_planar_relaxed[0]
    window = demo[100:112]
    assert window.noise is demo.noise and window[2:5].noise is demo.noise
    assert estimate_noise(window) == estimate_noise(demo)


def test_given_noise_is_used_as_given():
    demo, _ = synthetic.generate("point_on_plane", seed=44, config=WHITE)
    given = with_given_noise(demo, force=0.2, moment=0.01)
    model = estimate_noise(given[0:50])
    assert (model.force, model.moment, model.wrench_source) == (0.2, 0.01, "given")
    assert estimate_noise(demo).wrench_source == noise.WRENCH_SOURCES["unknown"]  # the original is unchanged
    with pytest.raises(ValueError, match="unknown noise figures speed"):
        with_given_noise(demo, speed=1.0)
    with pytest.raises(ValueError, match="noise figures are name=value pairs"):
        noise.parse_noise("force:0.1")
    assert noise.parse_noise("force=0.05, moment=0.003") == {"force": 0.05, "moment": 0.003}
    refined, changed = noise.refine_wrench_noise([given], [[{"force": 0.04, "moment": 0.004, "force_info": 80.0,
                                                              "moment_info": 80.0}]])
    assert not changed and refined[0].noise == given.noise  # given figures are never re-estimated


def test_a_not_estimated_wrench_figure_is_null_in_json():
    demo, _ = synthetic.generate("point_on_plane", seed=48, config=synthetic.SyntheticConfig(duration=1.0))
    assert demo.noise.to_dict()["force"] is None and demo.noise.to_dict()["moment"] is None
    assert with_given_noise(demo, force=0.1).noise.to_dict()["force"] == 0.1


def test_white_contact_forces_are_generated_as_asked():
    smooth, _ = synthetic.generate("point_on_plane", seed=45, config=synthetic.SyntheticConfig(duration=2.0))
    white, _ = synthetic.generate("point_on_plane", seed=45, config=WHITE)
    assert wrench_bound(white)[0] > 10 * wrench_bound(smooth)[0]
    with pytest.raises(ValueError, match="contact_force must be"):
        synthetic.SyntheticConfig(contact_force="pink")


def test_refinement_never_stores_a_non_finite_figure():
    demo, _ = synthetic.generate("point_on_plane", seed=46, config=synthetic.SyntheticConfig(duration=1.0))
    nan = float("nan")
    same, changed = noise.refine_wrench_noise([demo], [[{"force": nan, "moment": 0.01, "force_info": 0.0,
                                                         "moment_info": 0.0}]])  # no information: nothing to say
    assert not changed and same[0].noise == demo.noise
    (refined,), _ = noise.refine_wrench_noise([demo], [[{"force": 0.2, "moment": nan, "force_info": 80.0,
                                                         "moment_info": 0.0}]])
    model = estimate_noise(refined)
    assert np.isfinite(model.vector()).all() and model.force > 0.0 and model.moment == 0.0
    assert model.to_dict()["moment"] is None and model.to_dict()["force"] == pytest.approx(model.force)


def test_a_later_stage_that_cannot_tell_keeps_the_earlier_figure():
    demo, _ = synthetic.generate("point_on_plane", seed=47, config=synthetic.SyntheticConfig(duration=1.0))
    (first,), _ = noise.refine_wrench_noise([demo], [[{"force": 0.04, "moment": 0.004, "force_info": 80.0,
                                                       "moment_info": 80.0}]])
    nan = float("nan")
    (later,), _ = noise.refine_wrench_noise([first], [[{"force": 0.03, "moment": nan, "force_info": 80.0,
                                                        "moment_info": 0.0}]])
    assert later.noise.moment == first.noise.moment > 0.0 and later.noise.force <= first.noise.force
    assert demo.noise.force == 0.0  # refinement returns new values; its input is unchanged


def test_slices_of_one_recording_pool_and_other_recordings_do_not():
    one, _ = synthetic.generate("point_on_plane", seed=49, config=synthetic.SyntheticConfig(duration=1.0))
    other, _ = synthetic.generate("point_on_plane", seed=50, config=synthetic.SyntheticConfig(duration=1.0))
    est = lambda f: {"force": f, "moment": float("nan"), "force_info": 80.0, "moment_info": 0.0}  # noqa: E731
    out, _ = noise.refine_wrench_noise([one[0:50], one[50:100], other[0:50]], [[est(0.03)], [est(0.04)], [est(0.2)]])
    pooled = float(np.sqrt((0.03**2 + 0.04**2) / 2))
    assert out[0].noise == out[1].noise and out[0].noise.force == pytest.approx(min(pooled, one.noise.force_bound))
    assert out[2].noise.force == pytest.approx(min(0.2, other.noise.force_bound))

"""Uncertainty of every fit (:mod:`cinfer_jax.fitting.uncertainty`): keys and units, JSON,
degenerate data stay finite, unidentifiable geometry is flagged, and calibration (the
nominal 95 % regions cover the truth 85-99 % of the time; the full check is slow).

The fast tests reuse the programs of ``test_fitting.test_recovers_every_model`` (10 s
demonstrations, 4 restarts x 5 IRLS iterations), so they add no compilation there."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.inference import evaluation
from cinfer_jax import fitting
from cinfer_jax.fitting.api import prepare_many
from cinfer_jax.fitting.assembly import fit_many_program
from cinfer_jax.fitting.results import chosen_restarts, summaries
from cinfer_jax.fitting.results import _robust_exponent
from cinfer_jax.jit import programs
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.fitting import uncertainty
from conftest import demo_and_truth

CONFIG = {"restarts": 4, "irls_iterations": 5}


def _fit(demo, name, method="wrench"):
    return cj.fit(demo, name, method, **CONFIG)


def test_planar_uncertainty_keys_units_and_json(tmp_path):
    demo, truth = demo_and_truth("planar", seed=11)
    res = _fit(demo, "planar")
    unc = res.uncertainty
    assert set(unc) == {"normal_deg", "offset_mm", "body_normal_deg", "unidentified"}
    assert unc["unidentified"] == []
    for key in ("normal_deg", "offset_mm", "body_normal_deg"):
        assert np.isfinite(unc[key]) and 0.0 < unc[key]
    assert unc["normal_deg"] < 0.5 and unc["offset_mm"] < 1.0  # 10 s of clean-ish data
    errors = evaluation.geometry_errors(truth.geometry, res.geometry, "planar")
    assert errors["normal"] < 5 * unc["normal_deg"] + 1e-3, (errors, unc)
    assert 1e3 * errors["offset"] < 5 * unc["offset_mm"] + 1e-3, (errors, unc)
    # The parameter covariance: symmetric PSD, rank = effective parameters.
    cov = res.covariance["params"]
    assert cov.shape == (len(res.covariance["param_names"]),) * 2
    assert np.allclose(cov, cov.T, atol=1e-12 * np.abs(cov).max())
    eig = np.linalg.eigvalsh(cov)
    assert eig.min() > -1e-9 * eig.max()
    out = json.loads(json.dumps(res.to_dict()))
    assert out["uncertainty"]["normal_deg"] == pytest.approx(unc["normal_deg"])
    assert len(out["param_covariance"]["names"]) == len(out["param_covariance"]["matrix"])
    from cinfer_jax.plotting import plot_fit  # noqa: PLC0415  (the error-cone figure)

    assert plot_fit(demo, res, tmp_path / "fit.png").stat().st_size > 10_000


def test_uncertainty_of_given_fits_is_the_fits_own():
    """``with_uncertainty`` (segmentation's identification test) gives a fit made without
    the uncertainty exactly the standard errors and covariance of the same fit made with
    it (the fitting program is the same; the summary adds the covariance)."""
    demo, _ = demo_and_truth("planar", seed=11)
    with_unc = _fit(demo, "planar")
    plain = cj.fit(demo, "planar", "wrench", uncertainty=False, **CONFIG)
    assert plain.uncertainty == {} and plain.covariance == {}
    model, config, batch, _ = prepare_many([demo], "planar", cj.FitConfig(uncertainty=False, **CONFIG))
    (given,) = fitting.results.with_uncertainty(model, config, batch, [plain])
    assert given.uncertainty["unidentified"] == with_unc.uncertainty["unidentified"] == []
    for key, value in with_unc.uncertainty.items():
        if key != "unidentified":
            assert given.uncertainty[key] == pytest.approx(value, rel=1e-6), key
    np.testing.assert_allclose(given.covariance["params"], with_unc.covariance["params"], rtol=1e-6,
                               atol=1e-9 * np.abs(with_unc.covariance["params"]).max())
    assert given.params is plain.params and given.objective == plain.objective  # nothing refitted


@pytest.mark.slow(expected_s=25)  # three more models' programs (compiled by test_fitting too, but not always first)
@pytest.mark.parametrize("name", ["point_on_line", "axial_relaxed", "screw"])
def test_every_item_has_a_finite_standard_error(name):
    demo, truth = demo_and_truth(name, seed=11)
    res = _fit(demo, name)
    model = cj.get_model(name)
    assert set(res.uncertainty) == {uncertainty.key_name(k, t) for k, t in model.geometry_types.items()} | {
        "unidentified"}
    errors = evaluation.geometry_errors(truth.geometry, res.geometry, name)
    for key, kind in model.geometry_types.items():
        se = res.uncertainty[uncertainty.key_name(key, kind)]
        assert np.isfinite(se) and se >= 0.0
        if kind.unit in ("deg", "m") and key not in res.uncertainty["unidentified"]:
            actual = errors[key] * (1e3 if kind.unit == "m" else 1.0)
            assert actual < 6 * se + 1e-3, (key, actual, se)


def test_point_on_plane_contact_without_rotation_is_flagged():
    """Kinematically, a contact point that never turns is only known along the normal:
    the fit must say so, not give a confident number."""
    cfg = synthetic.SyntheticConfig(duration=10.0, rotation_scale=0.0)
    demo, truth = synthetic.generate("point_on_plane", seed=11, config=cfg)
    res = _fit(demo, "point_on_plane", "kinematic")
    assert "contact_point_body" in res.uncertainty["unidentified"], res.uncertainty
    assert res.uncertainty["contact_point_body_mm"] > 100.0
    assert "normal" not in res.uncertainty["unidentified"]
    assert all(np.isfinite(v) for k, v in res.uncertainty.items() if k != "unidentified")
    # the flagged point's reported region is the ball of its standard error
    ball = np.asarray(res.covariance["geometry"]["contact_point_body"])
    np.testing.assert_allclose(ball, ball[0, 0] * np.eye(3), rtol=0, atol=1e-12 * ball[0, 0])
    assert 1e3 * np.sqrt(np.trace(ball)) == pytest.approx(res.uncertainty["contact_point_body_mm"], rel=1e-9)
    again = uncertainty.standard_errors(cj.get_model("point_on_plane"), res.geometry, res.covariance["geometry"])
    assert again.pop("unidentified") == res.uncertainty["unidentified"]  # the same flags and errors from the regions
    assert again == pytest.approx({k: v for k, v in res.uncertainty.items() if k != "unidentified"}, rel=1e-12)


def test_an_unidentified_items_region_is_the_ball_of_its_standard_error():
    """A hinge's centre seen over a short arc: the linearised ellipsoid is 5 m long and
    1 mm thin, and the truth 0.1 m off across it (where the true centre lies when the
    fit's radius is wrong: the valley is curved).  Flagged, the centre's region is the
    5 m ball and holds it; the same ellipsoid, unflagged, does not (the linearised
    region is kept for identified items), nor are the axis and 1-D items changed."""
    model = cj.get_model("axial")
    axis = np.array([0.0, 0.0, 1.0])
    geometry = {"center": np.zeros(3), "axis": axis, "body_offset": np.array([0.1, 0.0, 0.0])}
    long, thin = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    ellipsoid = 25.0 * np.outer(long, long) + 1e-6 * (np.outer(thin, thin) + np.outer(axis, axis))
    cov = {"center": ellipsoid, "axis": np.diag([1e-4, 4e-4, 0.0]), "body_offset": 1e-6 * np.eye(3)}
    truth = dict(geometry, center=np.array([0.3, 0.1, 0.0]))
    flagged = uncertainty.unidentified_regions(model, geometry, cov, ["center"])
    np.testing.assert_allclose(flagged["center"], np.trace(ellipsoid) / 3 * np.eye(3))
    assert flagged["axis"] is cov["axis"] and flagged["body_offset"] is cov["body_offset"]
    assert uncertainty.covers(model, truth, geometry, flagged)["center"]
    assert not uncertainty.covers(model, truth, geometry, cov)["center"]
    # a direction's ball lies in its tangent plane; an unflagged model is unchanged
    tilted = uncertainty.unidentified_regions(model, geometry, cov, ["axis"])["axis"]
    np.testing.assert_allclose(tilted, 2.5e-4 * np.diag([1.0, 1.0, 0.0]), atol=1e-15)
    assert uncertainty.unidentified_regions(model, geometry, cov, []) == cov


def test_static_and_wrench_free_recordings_stay_finite():
    """Zero velocity and zero force (a recording at rest): nothing is determined but the
    offset; every value finite, the directions flagged."""
    demo, _ = demo_and_truth("planar", seed=11)
    n = len(demo)
    still = cj.Demonstration.from_arrays(demo.time, np.repeat(demo.position[:1], n, 0), np.repeat(demo.quat[:1], n, 0),
                                         np.zeros((n, 3)), np.zeros((n, 3)))
    res = _fit(still, "planar")
    assert res.method == "kinematic"
    values = [v for k, v in res.uncertainty.items() if k != "unidentified"]
    assert all(np.isfinite(v) for v in values), res.uncertainty
    assert np.all(np.isfinite(res.covariance["params"]))
    assert "normal" in res.uncertainty["unidentified"], res.uncertainty


@pytest.mark.slow(expected_s=9)
def test_overflowed_lane_is_flagged_and_never_reaches_lapack():
    """A diverged restart lane (parameters that overflow): LAPACK's SVD and eigensolvers
    can loop forever on Inf / NaN entries, so the covariance of such a lane is computed
    from the identity instead and reports every item unidentified, all values finite."""
    import jax  # noqa: PLC0415

    from cinfer_jax.data.batch import batch_from_demo  # noqa: PLC0415
    from cinfer_jax.core.linalg import finite_or_identity  # noqa: PLC0415

    bad = np.array([[np.inf, 1.0, 1.0], [1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    fixed, ok = finite_or_identity(bad)
    assert not bool(ok) and np.array_equal(np.asarray(fixed), np.eye(3))
    good, ok = finite_or_identity(np.ones((2, 3)))
    assert bool(ok) and np.array_equal(np.asarray(good), np.ones((2, 3)))

    model = cj.get_model("planar")
    demo, _ = synthetic.generate("planar", seed=3, config=synthetic.SyntheticConfig(duration=1.0))
    batch = batch_from_demo(demo)
    alpha = {"body_normal": np.array([0.0, 0.0, 1e308]), "normal_rotvec": np.array([np.inf, 0.0]), "offset": 1e308}
    cov = jax.jit(lambda a, b: uncertainty.laplace(model, "wrench", cj.FitConfig().scales, a, b))(alpha, batch)
    for leaf in jax.tree_util.tree_leaves(cov):
        assert np.all(np.isfinite(np.asarray(leaf)))
    geometry = {k: np.asarray(v) for k, v in model.geometry(model.constrain(alpha)).items()}
    errors = uncertainty.standard_errors(model, geometry, cov["geometry"], cov["weak"])
    assert set(errors["unidentified"]) == set(model.geometry_types), errors


@pytest.mark.slow(expected_s=29)
def test_jacobi_eigh_matches_lapack_and_leaves_no_lapack_call_in_the_fit():
    """``linalg.symmetric_eigh`` (which replaced batched LAPACK ``eigh``/``svd`` in the
    fitting programs: two of them at once deadlocked XLA's 2-worker pool) agrees with
    LAPACK to double precision on random, rank-deficient and 1e-12..1e3 graded matrices,
    and neither the fitting program nor the summary program (the covariance) holds a
    custom call at all."""
    import jax  # noqa: PLC0415
    import jax.numpy as jnp  # noqa: PLC0415

    from cinfer_jax.core.linalg import symmetric_eigh  # noqa: PLC0415

    rng = np.random.default_rng(0)
    eig = jax.jit(jax.vmap(symmetric_eigh))
    for n in (3, 12):
        x = rng.normal(size=(50, n, n))
        q, _ = np.linalg.qr(rng.normal(size=(50, n, n)))
        graded = q @ (10.0 ** rng.uniform(-12, 3, size=(50, n, 1)) * np.swapaxes(q, 1, 2))
        for m in (x + np.swapaxes(x, 1, 2), x[:, :, :2] @ np.swapaxes(x[:, :, :2], 1, 2), graded):
            m = 0.5 * (m + np.swapaxes(m, 1, 2))
            lam, vec = (np.asarray(v) for v in eig(jnp.asarray(m)))
            scale = np.abs(m).max()
            assert np.max(np.abs(lam - np.linalg.eigvalsh(m))) < 1e-13 * scale
            assert np.max(np.abs(vec @ (lam[..., None] * np.swapaxes(vec, 1, 2)) - m)) < 1e-13 * scale
            assert np.max(np.abs(np.swapaxes(vec, 1, 2) @ vec - np.eye(n))) < 1e-13
    demo, _ = synthetic.generate("planar", seed=3, config=synthetic.SyntheticConfig(duration=1.0))
    model, config, batch, keys = prepare_many([demo], "planar", cj.FitConfig(**CONFIG))
    text = fit_many_program(model, config).lower(keys, batch).as_text()
    assert "custom_call" not in text
    chosen = chosen_restarts(fitting.run_many(model, config, keys, batch), np.zeros(1, int))
    summary = programs.get(summaries, model, config.scales, config.method,
                           _robust_exponent(config), config.uncertainty)
    assert summary(chosen.params, batch, chosen.weights)[4] is not None  # the covariance is in it
    assert "custom_call" not in summary.lower(chosen.params, batch, chosen.weights).as_text()


def test_calibration_fast():
    """A small version of the calibration check: six planar fits (18 items)."""
    covered = []
    for seed in range(6):
        demo, truth = demo_and_truth("planar", seed=200 + seed)
        res = _fit(demo, "planar")
        covered += list(uncertainty.covers(cj.get_model("planar"), truth.geometry, res.geometry,
                                           res.covariance["geometry"]).values())
    assert np.mean(covered) >= 0.7, covered


@pytest.mark.slow(expected_s=40)  # a kinematic screw program of its own
def test_screw_axis_error_matches_its_standard_error():
    """The screw's axis was biased (off by 1.2-7x its standard error, covered in 2 of 10
    fits) while its helix phase was t_bar's along-axis part, a lever of 0.1-0.7 m that
    multiplied the orientation noise; with the phase its own parameter: 0.1-1.4x."""
    model = cj.get_model("screw")
    demos, truths = zip(*(synthetic.generate("screw", seed=1000 + s, config=synthetic.SyntheticConfig(duration=4.0))
                          for s in range(5)))
    results = fitting.fit_many(list(demos), model, cj.FitConfig(method="kinematic"))
    ratios, covered = [], []
    for res, truth in zip(results, truths):
        actual = evaluation.geometry_errors(truth.geometry, res.geometry, model)["axis"]
        ratios.append(actual / res.uncertainty["axis_deg"])
        covered.append(uncertainty.covers(model, truth.geometry, res.geometry, res.covariance["geometry"])["axis"])
    assert max(ratios) < 3.0 and sum(covered) >= 4, (ratios, covered)


@pytest.mark.slow(expected_s=800)  # 216 fits: ~13 min on 2 cores (the last run: docs/results/uncertainty_calibration.json)
def test_calibration_over_200_fits(tmp_path):
    """>= 200 synthetic fits across models and sample counts: nominal 95 % regions cover
    the truth 85-99 % of the time (overall; measured per model in the report).

    Run as the experiment script is run, in a process of its own: its eight 1024-sample
    programs do not pile onto the worker's, and a hang (twice in CI, once here: batched
    LAPACK deadlocking XLA's pool, since removed) fails with the process's stacks
    instead of stalling the run."""
    import sys  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    from conftest import run_watched  # noqa: PLC0415

    script = Path(__file__).parent.parent / "experiments" / "calibration.py"
    proc = run_watched([sys.executable, str(script), "--durations", "1.5", "4", "8", "--seeds", "9",
                        "--out", str(tmp_path / "calib.json")], timeout_s=3600)  # 4.5x the 800 s measured
    assert proc.returncode == 0, proc.stderr[-5000:]
    out = json.loads((tmp_path / "calib.json").read_text())
    assert out["fits"] >= 200
    assert 0.85 <= out["coverage"] <= 0.99, {k: v for k, v in out.items() if k != "rows"}


@pytest.mark.parametrize("lag", [0, 3, 24])
def test_hac_meat_is_the_bartlett_sum_of_autocovariances(lag):
    """The windowed-sum form equals Newey-West's ``sum_{|l|<=L} (1 - |l|/(L+1)) Gamma_l``."""
    from cinfer_jax.fitting.uncertainty import hac_meat

    rng = np.random.default_rng(3)
    s = rng.normal(size=(60, 4))
    n = len(s)
    expected = sum((1 - abs(l) / (lag + 1)) * (s[max(l, 0):n + min(l, 0)].T @ s[max(-l, 0):n - max(l, 0)])
                   for l in range(-lag, lag + 1))
    np.testing.assert_allclose(np.asarray(hac_meat(jnp.asarray(s), lag)), expected, rtol=1e-12, atol=1e-12)


def test_leverages_are_the_hat_matrix_diagonal_for_least_squares():
    """For plain least squares (rho' = 1, rho'' = 0) a sample's leverage is its block of
    the hat matrix, ``tr(J_i (J^T J)^-1 J_i^T)``, and they sum to the parameter count."""
    import jax.numpy as jnp  # noqa: PLC0415

    from cinfer_jax.fitting.uncertainty import MAX_LEVERAGE, leverages  # noqa: PLC0415

    rng = np.random.default_rng(5)
    js = rng.normal(size=(30, 2, 4))
    js[3] *= 6.0  # one influential sample
    ones, zeros = jnp.ones(30), jnp.zeros(30)
    bread = 2.0 * np.einsum("nkm,nkl->ml", js, js)
    h = np.asarray(leverages(jnp.asarray(js), jnp.zeros((30, 4)), ones, zeros, jnp.asarray(np.linalg.inv(bread))))
    flat = js.reshape(-1, 4)
    hat = np.diag(flat @ np.linalg.inv(flat.T @ flat) @ flat.T).reshape(30, 2).sum(axis=1)
    assert np.allclose(h, np.minimum(hat, MAX_LEVERAGE)) and abs(hat.sum() - 4.0) < 1e-9
    assert h[3] == h.max() and np.all(np.isfinite(h))


def _short_window_d2(dim: int, rho: float, n: int = 40, lag: int = 10, reps: int = 4000, seed: int = 7):
    """``(d2 (reps,), share)``: the squared Mahalanobis distance of the mean of ``reps``
    AR(1) series (``dim`` components, coefficient ``rho``, ``n`` samples) from zero, its
    covariance from the Bartlett HAC meat at bandwidth ``lag`` (share ``(lag + 1) / n``)."""
    import jax  # noqa: PLC0415

    from cinfer_jax.fitting.uncertainty import hac_meat  # noqa: PLC0415

    burn = 100
    rng = np.random.default_rng(seed)
    e = rng.normal(size=(reps, n + burn, dim))
    x = np.zeros_like(e)
    for t in range(1, n + burn):
        x[:, t] = rho * x[:, t - 1] + e[:, t]
    x = x[:, burn:]
    mean = x.mean(axis=1)
    meat = np.asarray(jax.vmap(lambda s: hac_meat(s, lag))(jnp.asarray(x - mean[:, None])))
    return n**2 * np.einsum("ri,rij,rj->r", mean, np.linalg.inv(meat), mean), (lag + 1) / n


def test_fixed_b_critical_values_restore_the_coverage_of_a_short_correlated_window():
    """The mean of a short AR(1) series (rho 0.5, 40 samples, seed 7; 4,000 series) with
    its variance from the Bartlett HAC meat at a bandwidth of a quarter of the samples:
    chi-square's 95 % interval covers the truth in about 0.82 of the series (the estimate
    is biased low and noisy at that share), the fixed-b one in about 0.92; with no
    bandwidth the factor is 1."""
    from cinfer_jax.fitting.uncertainty import CHI2_95, fixed_b_factor  # noqa: PLC0415

    d2, share = _short_window_d2(1, rho=0.5)
    chi2_coverage = np.mean(d2 <= CHI2_95[1])
    fixed_b_coverage = np.mean(d2 <= CHI2_95[1] * float(fixed_b_factor(share)))
    assert chi2_coverage < 0.87, chi2_coverage
    assert 0.90 <= fixed_b_coverage <= 0.98, fixed_b_coverage
    assert float(fixed_b_factor(0.0)) == 1.0


def test_fixed_b_table_reproduces_kiefer_vogelsang_and_grows_with_the_dimension():
    """The simulated table (experiments/fixed_b_table.py, iid series, seed 0) against the
    published one-dimensional polynomial c(b)^2 (within 5 %), and the factor grows with
    the share and with the region's dimension."""
    grid = np.asarray(uncertainty.FIXED_B_GRID)
    c = 1.96 + 2.9694 * grid + 0.4160 * grid**2 - 0.5324 * grid**3
    np.testing.assert_allclose(uncertainty.FIXED_B_95[1], c**2, rtol=0.05)
    for dim in (1, 2, 3):
        assert uncertainty.FIXED_B_95[dim][0] == pytest.approx(uncertainty.CHI2_95[dim])
        assert float(uncertainty.fixed_b_factor(0.0, dim)) == 1.0
        assert np.all(np.diff(uncertainty.FIXED_B_95[dim]) > 0)
    for b in (0.05, 0.1, 0.2, 0.3):
        f = [float(uncertainty.fixed_b_factor(b, dim)) for dim in (1, 2, 3)]
        assert 1.0 < f[0] < f[1] < f[2], (b, f)


def _region_coverage(dim: int, rho: float) -> tuple:
    """How often the chi-square region of :func:`_short_window_d2`'s mean covers zero:
    ``(one-dimensional factor, own factor)``."""
    from cinfer_jax.fitting.uncertainty import CHI2_95, fixed_b_factor  # noqa: PLC0415

    d2, share = _short_window_d2(dim, rho)
    return (float(np.mean(d2 <= CHI2_95[dim] * float(fixed_b_factor(share)))),
            float(np.mean(d2 <= CHI2_95[dim] * float(fixed_b_factor(share, dim)))))


@pytest.mark.parametrize("dim", [2, 3])
def test_the_fixed_b_factor_of_the_region_dimension_covers_a_short_window(dim):
    """The mean of short ``dim``-dimensional series (40 samples, bandwidth a quarter,
    seed 7, 4,000 series; not the series the table was simulated on).  Independent
    samples, fixed-b's own setting: the factor of the region's dimension covers 0.93-0.97,
    the one-dimensional factor under-covers (measured 0.91 for two dimensions, 0.86 for
    three).  AR(1) with rho 0.5, where 40 samples are short for the asymptotics: the own
    factor still covers more, by at least 0.04 (measured 0.85 -> 0.90, 0.73 -> 0.86)."""
    one_dim, own = _region_coverage(dim, rho=0.0)
    assert one_dim < 0.92 and 0.93 <= own <= 0.97, (one_dim, own)
    one_dim, own = _region_coverage(dim, rho=0.5)
    assert own >= one_dim + 0.04 and own >= 0.85, (one_dim, own)

"""Real-recording effects (issue 10): noise model, pauses, sensor bias / tool weight /
offset compensation, pose-only recordings, no re-trace for other noise."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.inference import evaluation
from cinfer_jax import fitting
from cinfer_jax.inference import metrics
from cinfer_jax.data import noise
from cinfer_jax.jit import programs
from cinfer_jax.inference import selection
from cinfer_jax.inference.tallying import Thresholds, tallies
from cinfer_jax.data import sensor
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.models import PAPER_MODELS
from cinfer_jax.fitting.objectives import ObjectiveScales

FAST = dict(restarts=4, irls_iterations=5)
BASE = synthetic.SyntheticConfig(duration=5.0)


@pytest.mark.slow(expected_s=5)
@pytest.mark.parametrize("scale", [0.1, 1.0, 30.0])
def test_noise_estimate_follows_the_generator(scale):
    """Poses from their fourth differences at once; the wrench once a fit has said what
    the constraint leaves unexplained (before: not estimated, the paper's scales)."""
    demo, _ = synthetic.generate("point_on_plane", seed=3, config=replace(BASE, noise_scale=scale))
    before = noise.estimate_noise(demo)
    assert before.force == before.moment == 0.0 and before.wrench_source == noise.WRENCH_SOURCES["unknown"]
    est = cj.fit(demo, "point_on_plane", **FAST).noise_model  # the fit's noise model (the demo is unchanged)
    truth = synthetic.NoiseConfig()
    for got, want in [(est.position, truth.position), (est.orientation, np.deg2rad(truth.orientation_deg)),
                      (est.force, truth.force), (est.moment, truth.moment)]:
        assert abs(got / (scale * want) - 1.0) < 0.25, (got, scale * want, est)
    used = noise.derived(est)
    paper = noise.derived(noise.PAPER)
    assert all(used[k] >= paper[k] for k in used)  # never below the paper's values
    if scale <= 1.0:  # clean data: the paper's constants (the rest gate follows the velocity noise always)
        assert {k: v for k, v in used.items() if not k.startswith("rest")} == \
            {k: v for k, v in paper.items() if not k.startswith("rest")}


@pytest.mark.parametrize("name", ["point_on_plane", "planar", "planar_relaxed", "axial"])
def test_true_model_tallies_few_paused_samples(name):
    """With the true parameters, at most 5 % of the paused samples exceed a wrench
    threshold (E_F or E_N; before the noise-derived rest gate 30-65 % exceeded any, and
    5.9-7.6 % with the gate alone, from the velocity estimate's lag at the pause edges;
    with the admissible-twist projection 0-2.9 %).  The kinematic tallies do not involve
    friction and are not what pauses change (axial's D_r tallies ~6 % of samples at the
    true hinge, paused or not)."""
    cfg = replace(BASE, pauses=2, pause_duration=1.0)
    demo, truth = synthetic.generate(name, seed=5, config=cfg)
    paused = synthetic.paused_mask(demo.time, cfg)
    assert paused.sum() > 150
    m = metrics.sample_metrics(demo, name, truth.params)
    wrench = tallies(m, Thresholds().for_noise(noise.estimate_noise(demo)))[:, 2:].any(axis=1)
    # Pause interiors (more than half a velocity window, 0.1 s, from the motion) are at
    # rest in the velocity estimate too: nothing there may be tallied for friction.
    interior = paused.copy()
    for s in range(1, 13):
        interior &= np.roll(paused, s) & np.roll(paused, -s)
    assert wrench[interior].mean() <= 0.05, wrench[interior].mean()
    assert wrench[paused].mean() <= 0.05, wrench[paused].mean()


def test_friction_gate_is_finite_at_rest():
    import jax
    import jax.numpy as jnp

    from cinfer_jax.core.friction import rest_gate

    g = jax.jacfwd(lambda v: rest_gate(v, 2e-3))(jnp.zeros(3))
    assert np.all(np.isfinite(g)) and np.all(np.asarray(rest_gate(jnp.zeros(3), 2e-3)) == 0.0)
    np.testing.assert_allclose(rest_gate(jnp.array([0.1, 0.0, 0.0]), 2e-3), [0.1, 0.0, 0.0], rtol=1e-10)


SENSOR = dict(bias=(1.0, -0.5, 0.3, 0.05, -0.02, 0.01), tool_mass=0.4, tool_com=(0.0, 0.01, 0.05),
              sensor_pose=(0.0, 0.02, 0.05, 0.9238795325, 0.0, 0.0, 0.3826834324))


def test_compensation_undoes_bias_weight_and_offset():
    quiet = replace(BASE, noise=synthetic.NoiseConfig(0.0, 0.0, 0.0, 0.0))
    clean, _ = synthetic.generate("planar", seed=2, config=quiet)
    raw, _ = synthetic.generate("planar", seed=2, config=replace(quiet, **SENSOR))
    assert np.abs(raw.force - clean.force).max() > 1.0  # the effects are there
    fixed, report = sensor.compensate(raw, sensor.SensorSetup(**SENSOR))
    np.testing.assert_allclose(fixed.force, clean.force, atol=1e-9)
    np.testing.assert_allclose(fixed.moment, clean.moment, atol=1e-9)
    assert report["tool_mass"] == 0.4


def test_bias_and_weight_estimated_from_free_space():
    rng = np.random.default_rng(0)
    quat = rng.normal(size=(400, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    setup = sensor.SensorSetup(**SENSOR)
    f, n = setup.measure(quat, np.zeros((400, 3)), np.zeros((400, 3)))
    f[:100] += [0.0, 0.0, 8.0]  # some contact samples, found and left out
    f += rng.normal(scale=0.05, size=f.shape)
    n += rng.normal(scale=0.005, size=n.shape)
    b, mass, com, report = sensor.estimate_bias_weight(setup.gravity_sensor(quat), f, n)
    np.testing.assert_allclose(b, SENSOR["bias"], atol=0.02)
    assert abs(mass - 0.4) < 0.01 and np.abs(com - SENSOR["tool_com"]).max() < 3e-3
    assert report["determinable"] and report["free_samples"] >= 280
    with pytest.warns(sensor.CompensationWarning):  # one orientation cannot tell mass from bias
        sensor.estimate_bias_weight(setup.gravity_sensor(np.tile(quat[:1], (50, 1))), f[:50], n[:50])


@pytest.mark.slow(expected_s=7)
@pytest.mark.parametrize("name", PAPER_MODELS)
def test_recovery_with_pauses_and_compensated_sensor_effects(name):
    """Pauses + bias + tool weight + sensor offset (compensated with the known setup):
    directions within 1 deg, offsets and points within 2 mm."""
    cfg = replace(synthetic.SyntheticConfig(), pauses=2, **SENSOR)
    raw, truth = synthetic.generate(name, seed=11, config=cfg)
    demo, _ = sensor.compensate(raw, sensor.SensorSetup(**SENSOR))
    result = cj.fit(demo, name, **FAST)
    errors = evaluation.geometry_errors(truth.geometry, result.geometry, name)
    for key, err in errors.items():
        limit = 1.0 if evaluation.error_units(name)[key] == "deg" else 2e-3
        assert err < limit, (key, err, errors)
    assert result.noise["adaptive"] and "estimate" in result.noise and not result.poor


def _about(axis, deg):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return (np.cos(np.radians(deg) / 2), *(np.sin(np.radians(deg) / 2) * axis))


@pytest.mark.slow(expected_s=10)
@pytest.mark.parametrize("offset, axis, deg", [((0.08, 0.02, -0.03), (1, 1, 0), 30.0), ((0.15, -0.05, 0.02), (0, 1, 1), 90.0)])
def test_an_offset_sensor_is_exact_within_a_millimetre(offset, axis, deg):
    """A pen's F/T sensor 8-15 cm from the tracked origin, turned 30-90 deg, with a bias
    and a 0.4 kg tool below it; its noise (0.1 N, 0.005 N m) in its own axes about its own
    origin, poses 0.5 mm / 0.5 deg.  Compensated with the setup (N_body = A_s N_c + p x F),
    the plane and contact point are within 1 mm of the same recording's fit with the
    sensor at the origin (same noise draws).  Seed 7 (no method developed on it)."""
    rng = np.random.default_rng(7)
    quiet = synthetic.SyntheticConfig(duration=6.0, noise=synthetic.NoiseConfig(5e-4, 0.5, 0.0, 0.0))
    demo, truth = synthetic.generate("point_on_plane", seed=7, config=quiet)
    setup = sensor.SensorSetup(sensor_pose=(*offset, *_about(axis, deg)), bias=SENSOR["bias"], tool_mass=0.4,
                               tool_com=(0.01, 0.0, 0.03))
    noise_f, noise_n = rng.normal(scale=0.1, size=demo.force.shape), rng.normal(scale=0.005, size=demo.force.shape)
    f_s, n_s = setup.measure(demo.quat, demo.force, demo.moment)
    force, moment, _ = setup.compensate(demo.quat, f_s + noise_f, n_s + noise_n)
    at_origin = sensor.SensorSetup()
    f_o, n_o = at_origin.measure(demo.quat, demo.force, demo.moment)
    force_o, moment_o, _ = at_origin.compensate(demo.quat, f_o + noise_f, n_o + noise_n)
    fits = [cj.fit(cj.Demonstration.from_arrays(demo.time, demo.position, demo.quat, f, n), "point_on_plane", **FAST)
            for f, n in ((force, moment), (force_o, moment_o))]
    offset_fit, origin_fit = (evaluation.geometry_errors(truth.geometry, f.geometry, "point_on_plane") for f in fits)
    assert origin_fit["offset"] < 1e-3 and origin_fit["normal"] < 0.5, origin_fit
    assert abs(offset_fit["offset"] - origin_fit["offset"]) < 1e-3, (offset_fit, origin_fit)
    gap = np.linalg.norm(fits[0].geometry["contact_point_body"] - fits[1].geometry["contact_point_body"])
    assert gap < 1e-3 and abs(offset_fit["normal"] - origin_fit["normal"]) < 0.5, (gap, offset_fit, origin_fit)


def test_other_noise_does_not_retrace_and_is_reported(steady_programs):
    config = fitting.FitConfig(restarts=2, irls_iterations=2)
    a, _ = synthetic.generate("planar_relaxed", seed=4, config=replace(BASE, duration=1.0))
    b, _ = synthetic.generate("planar_relaxed", seed=4, config=replace(BASE, duration=1.0, noise_scale=10.0))
    fa = cj.fit(a, "planar_relaxed", config=config)
    before = dict(programs.traces())
    fb = cj.fit(b, "planar_relaxed", config=config)
    assert programs.traces() == before
    assert fb.noise["used"]["length_scale"] > 5 * fa.noise["used"]["length_scale"]
    assert fa.to_dict()["noise"]["estimate"]["position"] > 0


@pytest.mark.slow(expected_s=16)
def test_pose_only_recording_fits_kinematically_and_selects_by_the_kinematic_bic():
    demo, _ = synthetic.generate("prismatic", seed=1, config=replace(BASE, duration=3.0))
    pose_only = cj.Demonstration.from_arrays(demo.time, demo.position, demo.quat, np.zeros((len(demo), 3)),
                                             np.zeros((len(demo), 3)))
    # a tally selector asked for: the penalised kinematic one, said so
    sel = cj.select(pose_only, models=["prismatic", "point_on_plane"], selector="combined")
    assert sel.selector == "penalized" and sel.notes and "pose-only" in sel.to_dict()["notes"][0]
    assert all(f.method == "kinematic" for f in sel.fits.values())
    assert sel.model == "prismatic"
    # the default (BIC) on a pose-only recording: the kinematic-only BIC, said so
    bic = cj.select(pose_only, models=["prismatic", "point_on_plane"])
    assert bic.selector == "bic_kinematic" and "BIC" in bic.to_dict()["notes"][0]
    assert bic.model == "prismatic" and bic.bic == bic.bic_kinematic
    assert abs(sum(bic.likelihoods.values()) - 1) < 1e-12 and bic.to_dict()["tie"] == []


def test_paper_literal_scales():
    s = ObjectiveScales.paper_literal()
    assert (s.length, s.force, s.angle, s.moment, s.adaptive) == (1.0, 1.0, 1.0, 1.0, False)
    paper = selection.SelectionConfig.paper()
    assert not paper.fit.scales.adaptive and not paper.metrics.adaptive and not paper.thresholds.adaptive
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert paper.thresholds.for_noise(noise.NoiseModel(position=1.0)) == paper.thresholds


def _within_tolerance(name, truth, result):
    errors = evaluation.geometry_errors(truth.geometry, result.geometry, name)
    units = evaluation.error_units(name)
    return {k: e for k, e in errors.items() if e >= (1.0 if units[k] == "deg" else 2e-3)}, errors


TEN_X = replace(synthetic.SyntheticConfig(duration=30.0), noise_scale=10.0)


@pytest.mark.slow(expected_s=35)
@pytest.mark.parametrize("name", PAPER_MODELS)
def test_recovery_at_ten_times_the_noise(name):
    """10x the synthetic noise (3 mm, 3 deg, 0.5 N, 0.05 N m per axis, camera-tracking
    level): directions within 1 deg, offsets and points within 2 mm, by both methods.

    30 s: on 10 s a contact point is not determined to 2 mm at this noise (the
    Cramer-Rao bound of point-on-plane's offset is 1.4-3 mm there, measured from the
    Fisher information of the constraint), so that duration tests the noise, not the
    method.  Before the effective-variance objective (errors in variables) and the
    admissible-twist friction direction, point-on-plane was 11-18 mm off on 10 s."""
    demo, truth = synthetic.generate(name, seed=11, config=TEN_X)
    for method in ("wrench", "kinematic"):
        result = cj.fit(demo, name, method, **FAST)
        bad, errors = _within_tolerance(name, truth, result)
        assert not bad, (method, errors)
        assert not result.poor, result.quality


@pytest.mark.slow(expected_s=16)
def test_pose_noise_does_not_shrink_the_contact_point():
    """Errors in variables: orientation noise enters ``Phi`` through the lever arm, and
    plain least squares (the paper's constant scales) pulls the contact point toward the
    body origin and the plane offset with it.  The effective-variance objective (the
    noise model's default) removes that to first order.  Kinematic fits, 30 s at 10x the
    orientation noise only."""
    base = synthetic.NoiseConfig()
    cfg = replace(synthetic.SyntheticConfig(duration=30.0), noise=replace(base, orientation_deg=10 * base.orientation_deg))
    demo, truth = synthetic.generate("point_on_plane", seed=11, config=cfg)
    plain = cj.fit(demo, "point_on_plane", config=fitting.FitConfig(
        method="kinematic", scales=ObjectiveScales.constant(), restarts=4, irls_iterations=5))
    sampson = cj.fit(demo, "point_on_plane", method="kinematic", **FAST)
    err = {k: evaluation.geometry_errors(truth.geometry, r.geometry, "point_on_plane")["contact_point_body"]
           for k, r in (("plain", plain), ("sampson", sampson))}
    shrink = np.linalg.norm(plain.geometry["contact_point_body"]) - np.linalg.norm(truth.geometry["contact_point_body"])
    assert shrink < -2e-3 and err["plain"] > 3e-3, (shrink, err)  # the bias is there without the correction
    assert err["sampson"] < 1.5e-3 and err["sampson"] < err["plain"] / 3, err


def test_admissible_twist_projects_onto_the_constraint():
    import jax.numpy as jnp

    from cinfer_jax.fitting.objectives import admissible_twist, effective_scales
    from cinfer_jax.core.jacobians import constraint_jacobians

    demo, truth = synthetic.generate("point_on_plane", seed=2, config=replace(BASE, duration=1.0))
    model = cj.get_model("point_on_plane")
    alpha = {k: jnp.asarray(v) for k, v in truth.params.items()}
    eff = effective_scales(ObjectiveScales(), jnp.asarray(noise.estimate_noise(demo).vector()))
    phi_r, phi_pi = constraint_jacobians(model.phi, jnp.asarray(demo.position[5]), jnp.asarray(demo.quat[5]), alpha)
    rng = np.random.default_rng(0)
    v, w = jnp.asarray(rng.normal(size=3) * 0.1), jnp.asarray(rng.normal(size=3))
    pv, pw = admissible_twist(phi_r, phi_pi, v, w, eff)
    # the contact point slides in the plane (to the 1e-10 relative ridge of the projection)
    np.testing.assert_allclose(phi_r @ pv + phi_pi @ pw, 0.0, atol=1e-9 * float(jnp.linalg.norm(v)))
    qv, qw = admissible_twist(phi_r, phi_pi, pv, pw, eff)  # admissible twists are kept
    np.testing.assert_allclose(np.r_[qv, qw], np.r_[pv, pw], atol=1e-12)
    zero = admissible_twist(jnp.zeros((1, 3)), jnp.zeros((1, 3)), v, w, eff)  # no constraint row: finite, unchanged
    np.testing.assert_allclose(np.r_[zero[0], zero[1]], np.r_[v, w], atol=1e-12)


def test_smoothed_poses_are_the_local_fits():
    from cinfer_jax.data.velocity import smooth_poses

    t = np.arange(240) / 120.0
    clean = np.column_stack([0.1 * t**2, 0.05 * t, np.ones_like(t)])  # quadratic: reproduced exactly
    rng = np.random.default_rng(1)
    flipping = np.tile([0.0, 0.0, 0.0, -1.0], (240, 1)) * np.where(np.arange(240) % 7 == 3, -1.0, 1.0)[:, None]
    pos, quat = smooth_poses(t, clean, flipping)
    np.testing.assert_allclose(pos, clean, atol=1e-12)
    np.testing.assert_allclose(quat, flipping, atol=1e-12)  # one rotation throughout, each sample's own sign
    noisy = clean + rng.normal(scale=1e-3, size=clean.shape)
    pos, _ = smooth_poses(t, noisy, np.tile([1.0, 0, 0, 0], (240, 1)))
    assert np.std(pos - clean) < 0.4 * np.std(noisy - clean)  # a 25-sample quadratic fit: ~0.3x
    demo, _ = synthetic.generate("planar", seed=1, config=replace(BASE, duration=1.0))
    assert np.abs(demo.smooth_quat - demo.quat).max() < 0.02 and demo[10:20].smooth_position.shape == (10, 3)

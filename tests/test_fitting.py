"""Fitting: recovery of every model by both methods, IRLS robustness, batched restarts,
a user-defined ninth model, and clear errors."""

import functools
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.inference import evaluation
from cinfer_jax import fitting
from cinfer_jax.fitting.api import prepare_many, seed_key
from cinfer_jax.fitting.assembly import fit_lanes, fit_many_program, restarts_program, single_program
from cinfer_jax.fitting.irls import PieceLayout, explore_and_polish_lanes, irls_lanes, lanes_recordings_restarts
from cinfer_jax.fitting.results import best_restarts, chosen_restarts, chosen_summaries, summaries, summary_static
from cinfer_jax.fitting.starts import initial_guesses, starts_lanes, starts_many_lanes
from cinfer_jax.data.batch import batch_from_demo, bucket_size, data_stats, stack_batches, subsample
from cinfer_jax.core import friction
from cinfer_jax.jit import programs
from cinfer_jax.fitting import solvers
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.core.geometry import rotation_matrix
from cinfer_jax.models import PAPER_MODELS, Param
from conftest import FAST_FIT, demo_and_truth, slow_beyond



@pytest.mark.parametrize("name, method", slow_beyond(
    [(name, method) for name in PAPER_MODELS for method in ("wrench", "kinematic")],
    keep=[("planar_relaxed", "kinematic")], expected_s=11))  # the wrench method: test_independent_recordings
def test_recovers_every_model(name, method):
    """Clean 10 s at 120 Hz, noise 0.3 mm / 0.3 deg / 0.05 N: directions within 1 deg,
    offsets and points within 2 mm."""
    demo, truth = demo_and_truth(name, seed=11)
    # 4 restarts x 5 IRLS iterations (defaults: 8 x 10) keep the suite within its time budget.
    result = cj.fit(demo, name, method, restarts=4, irls_iterations=5)
    errors = evaluation.geometry_errors(truth.geometry, result.geometry, name)
    for key, err in errors.items():
        limit = 1.0 if evaluation.error_units(name)[key] == "deg" else 2e-3
        assert err < limit, (key, err, errors)
    assert result.model == name and result.method == method
    assert np.isfinite(result.objective) and result.status_name in ("converged", "iteration_limit_small_gradient", "iteration_limit")
    assert set(result.geometry) == set(truth.geometry)


def chess_demo(seed=0, outlier_fraction=0.3):
    """The paper's chess example: a planar(-relaxed) slide whose last 30 % is really the
    piece lifted off into free space (no contact force), mislabelled into the segment."""
    demo, truth = demo_and_truth("planar_relaxed", seed=seed)
    n = len(demo)
    n_out = int(outlier_fraction * n)
    n_in = n - n_out
    rng = np.random.default_rng(seed + 100)
    tau = demo.time[n_in:] - demo.time[n_in - 1]
    lift = 0.06 * np.sin(0.5 * np.pi * tau / tau[-1])[:, None] * truth.geometry["normal"]
    pos = demo.position.copy()
    pos[n_in:] = demo.position[n_in - 1] + lift + 0.5 * (demo.position[n_in:] - demo.position[n_in - 1])
    pos[n_in:] += rng.normal(scale=3e-4, size=(n_out, 3))
    force, moment = demo.force.copy(), demo.moment.copy()
    force[n_in:] = rng.normal(scale=0.05, size=(n_out, 3))
    moment[n_in:] = rng.normal(scale=0.005, size=(n_out, 3))
    return cj.Demonstration.from_arrays(demo.time, pos, demo.quat, force, moment), truth


@pytest.mark.parametrize("method", slow_beyond(["wrench", "kinematic"], keep=["wrench"], expected_s=8))
def test_irls_rejects_mislabelled_free_space_samples(method):
    demo, truth = chess_demo()
    robust = cj.fit(demo, "planar_relaxed", method, irls_iterations=10)
    plain = cj.fit(demo, "planar_relaxed", method, irls_iterations=1)
    e_robust = evaluation.geometry_errors(truth.geometry, robust.geometry)
    e_plain = evaluation.geometry_errors(truth.geometry, plain.geometry)
    assert e_robust["normal"] < 2.0 and e_robust["offset"] < 2e-3, e_robust
    assert e_plain["normal"] > 3 * e_robust["normal"] and e_plain["offset"] > 5e-3, e_plain
    # the free-space samples end with far less weight than the contact samples
    n_in = int(0.7 * len(demo))
    assert robust.weights[n_in + 50:].mean() < 0.1 * robust.weights[:n_in].mean()


@pytest.mark.slow(expected_s=14)
def test_batched_restarts_equal_individual_fits():
    demo, _ = demo_and_truth("point_on_plane", seed=11)
    model = cj.get_model("point_on_plane")
    config = fitting.FitConfig(restarts=4, irls_iterations=2)
    batch = batch_from_demo(demo)
    stats = data_stats(batch, use_wrench=True)
    guesses = initial_guesses(model, jax.random.PRNGKey(3), stats, 4)
    batched = restarts_program(model, config)(guesses, batch)
    single = single_program(model, config)
    for i in range(4):
        one = single(jax.tree_util.tree_map(lambda x: x[i], guesses), batch)
        np.testing.assert_allclose(batched.objective[i], one.objective, rtol=1e-9)
        for key in one.params:
            np.testing.assert_allclose(batched.params[key][i], one.params[key], rtol=1e-7, atol=1e-9)


@pytest.mark.slow(expected_s=17)
def test_best_restart_is_returned():
    """A 10 s recording explores its 8 restarts on a subsample and polishes the best 2 on
    all samples; a short one fits all 8 on all samples."""
    demo, _ = demo_and_truth("axial_relaxed", seed=11)
    config = fitting.FitConfig()
    assert config.explores(bucket_size(len(demo))) and not config.explores(bucket_size(200))
    result = cj.fit(demo, "axial_relaxed", "wrench")
    best = int(np.nanargmin(result.restart_losses))
    assert result.objective == pytest.approx(result.restart_objectives[best])
    assert len(result.restart_objectives) == len(result.restart_losses) == config.polish
    short = cj.fit(demo[:200], "axial_relaxed", "wrench")
    assert len(short.restart_objectives) == 8
    assert short.objective == pytest.approx(short.restart_objectives[int(np.nanargmin(short.restart_losses))])


def test_restart_choice_by_common_robust_loss_not_own_weighted_objective():
    """A degenerate restart that down-weights half the samples has the lowest
    ``sum w_i E_i`` (its weights sit on the few samples it explains) but a far higher
    robust loss ``mean log(1 + E_i)`` on all samples: the old rule (lowest objective)
    picks it, the robust-loss rule does not.  The errors are what IRLS would produce."""
    rng = np.random.default_rng(0)
    good = rng.chisquare(3, 200)  # the right fit on noisy data: E ~ 3 (three residual rows at the scale)
    bad = np.concatenate([np.full(100, 1e-3), np.full(100, 1e4)])  # explains half the samples exactly
    errors = np.stack([good, bad])[None]  # (D=1, R=2, N)
    raw = 1.0 / (1.0 + errors)
    weights = raw / raw.sum(-1, keepdims=True)
    objective = (weights * errors).sum(-1)
    assert objective[0, 1] < objective[0, 0]  # today's yardstick prefers the degenerate restart
    results = fitting.IRLSResult(params={}, objective=objective, weights=weights, status=np.zeros((1, 2)),
                                 num_steps=np.zeros((1, 2)), robust_loss=np.log1p(errors).mean(-1))
    assert int(np.argmin(objective, axis=-1)[0]) == 1
    assert best_restarts(results).tolist() == [0]


@pytest.mark.slow(expected_s=15)
def test_exploring_on_a_subsample_finds_the_same_fit():
    """Restarts explored on 256 of 1200 samples, the best polished on all: the same
    optimum as fitting every restart on every sample."""
    demo, truth = demo_and_truth("point_on_plane", seed=11)
    explored = cj.fit(demo, "point_on_plane", config=fitting.FitConfig(restarts=4, irls_iterations=5))
    full = cj.fit(demo, "point_on_plane", config=fitting.FitConfig(restarts=4, irls_iterations=5, explore_samples=0))
    # 5 IRLS iterations stop short of full convergence: the same optimum to solver tolerance.
    assert explored.objective == pytest.approx(full.objective, rel=1e-4)
    errors = evaluation.geometry_errors(full.geometry, explored.geometry)
    assert max(errors.values()) < 1e-3, errors
    # Selection's candidates polish only the best explored restart: the same fit.
    from cinfer_jax.inference.selection import selection_fit

    single = cj.fit(demo, "point_on_plane", config=selection_fit())
    assert selection_fit().polish == 1 and len(single.restart_objectives) == 1
    assert single.objective == pytest.approx(explored.objective, rel=1e-9)
    errors = evaluation.geometry_errors(explored.geometry, single.geometry)
    assert max(errors.values()) < 1e-6, errors


@pytest.mark.slow(expected_s=21)
def test_explore_and_polish_in_one_loop_equals_two_loops():
    """Exploring and polishing share one IRLS loop (the polish fits' samples cut into
    pieces, their normal equations summed): the same fits as exploring with one loop and
    polishing the best restarts with a second, to rounding; and the program holds one
    solver loop per phase layout, not two."""
    demo, _ = demo_and_truth("point_on_plane", seed=11)
    model = cj.get_model("point_on_plane")
    config = fitting.FitConfig(restarts=4, irls_iterations=3)
    batch, keys = stack_batches([demo]), seed_key(0)[None]
    layout = PieceLayout.of(config, int(batch.mask.shape[-1]))
    assert (layout.samples, layout.pieces, layout.lanes) == (256, 6, 12)

    def guesses(keys, batch):
        stats = jax.vmap(lambda b: data_stats(b, True))(batch)
        return jax.vmap(lambda k, st: initial_guesses(model, k, st, config.restarts))(keys, stats)

    def one_loop(keys, batch):
        return explore_and_polish_lanes(model, config, guesses(keys, batch), batch)

    def two_loops(keys, batch):
        sub = jax.vmap(lambda b: subsample(b, config.explore_samples))(batch)
        explored = irls_lanes(model, config, guesses(keys, batch), sub, lanes_recordings_restarts)
        best = jnp.argsort(explored.robust_loss, axis=1)[:, : config.polish]
        starts = jax.tree_util.tree_map(lambda p: jnp.take_along_axis(
            p, best.reshape(best.shape + (1,) * (p.ndim - 2)), axis=1), explored.params)
        return irls_lanes(model, config, starts, batch, lanes_recordings_restarts)

    one, two = jax.jit(one_loop)(keys, batch), jax.jit(two_loops)(keys, batch)
    np.testing.assert_allclose(one.objective, two.objective, rtol=1e-9)
    np.testing.assert_allclose(one.robust_loss, two.robust_loss, rtol=1e-9)
    np.testing.assert_array_equal(one.num_steps, two.num_steps)
    np.testing.assert_allclose(one.weights, two.weights, rtol=1e-7, atol=1e-15)
    for key in one.params:
        np.testing.assert_allclose(one.params[key], two.params[key], rtol=1e-7, atol=1e-12)

    def while_loops(fn):
        return str(jax.make_jaxpr(fn)(keys, batch)).count("while[")

    assert while_loops(one_loop) == while_loops(two_loops) // 2


def test_short_segment_pads_and_fits():
    demo, truth = demo_and_truth("planar_relaxed", seed=11)
    result = cj.fit(demo[:90], "planar_relaxed", "wrench")
    assert len(result.weights) == 90
    assert evaluation.geometry_errors(truth.geometry, result.geometry)["normal"] < 2.0


def test_too_few_samples_is_a_clear_error():
    demo, _ = demo_and_truth("prismatic", seed=11)
    with pytest.raises(cj.FitError, match="too few samples to fit prismatic: 2"):
        cj.fit(demo[:2], "prismatic")


def test_unknown_model_and_method_are_clear_errors():
    demo, _ = demo_and_truth("planar", seed=11)
    with pytest.raises(cj.UnknownModelError, match="unknown model 'sphere'"):
        cj.fit(demo, "sphere")
    with pytest.raises(ValueError, match="unknown method 'force'"):
        cj.fit(demo, "planar", "force")


@pytest.mark.slow(expected_s=33)
def test_jaxopt_bfgs_solver_behind_our_interface():
    demo, truth = demo_and_truth("planar_relaxed", seed=11)
    config = fitting.FitConfig(restarts=2, irls_iterations=2, solver=solvers.BFGS(maxiter=60, linesearch="zoom", maxls=15))
    result = cj.fit(demo, "planar_relaxed", config=config)
    errors = evaluation.geometry_errors(truth.geometry, result.geometry)
    assert errors["normal"] < 1.0 and errors["offset"] < 2e-3, errors


@pytest.mark.slow(expected_s=14)
def test_optax_lbfgs_solver_behind_our_interface():
    """optax's L-BFGS on the lane interface: batched like LM, the same fit."""
    demo, truth = demo_and_truth("planar_relaxed", seed=11)
    config = fitting.FitConfig(restarts=2, irls_iterations=3, solver=solvers.LBFGS(maxiter=40))
    result = cj.fit(demo[:240], "planar_relaxed", config=config)
    errors = evaluation.geometry_errors(truth.geometry, result.geometry)
    assert errors["normal"] < 1.0 and errors["offset"] < 2e-3, errors
    assert result.status_name in ("converged", "iteration_limit_small_gradient", "iteration_limit")


@pytest.mark.slow(expected_s=7)
def test_solver_status_says_how_the_fit_stopped():
    """One Gauss-Newton step from the guesses is stopped by the iteration limit far from the
    optimum: "iteration_limit", not "converged" (and not "..._small_gradient", which a fit
    gets only within 0.1 standard errors of the optimum)."""
    demo, _ = demo_and_truth("planar_relaxed", seed=11)
    # The program of test_no_recompilation_within_a_size_bucket (the iteration limits are
    # traced), on its bucket: no new compiled signature for that test to count.
    config = fitting.FitConfig(restarts=2, irls_iterations=1, solver=solvers.LevenbergMarquardt(maxiter=1))
    assert cj.fit(demo[:100], "planar_relaxed", config=config).status_name == "iteration_limit"


@pytest.mark.slow(expected_s=14)
def test_a_ninth_model_defined_outside_the_package():
    """A ball joint (a body point pinned in space), in a few lines, with no library change."""
    name = "test_ball_joint"
    def _sample(rng, t, cfg):
        center, contact = np.array([0.2, -0.1, 0.6]), np.array([0.05, -0.12, 0.02])
        quat = synthetic.free_orientation(rng, t, synthetic.random_quat(rng), 0.4)
        rot = np.asarray(jax.vmap(rotation_matrix)(jnp.asarray(quat)))
        return center - rot @ contact, quat, {"contact_body": contact, "center": center}

    try:
        @cj.register_model(name, dof=3, friction=friction.spinning, sampler=_sample,
                           params={"contact_body": Param((3,), init="body_vector"), "center": Param((3,), init="position")},
                           geometry=lambda a: {"center": a["center"], "contact_point_body": a["contact_body"]})
        def ball_joint(r, q, alpha):
            return r + rotation_matrix(q) @ alpha["contact_body"] - alpha["center"]

        demo, truth = synthetic.generate(name, seed=5)
        for method in ("wrench", "kinematic"):
            result = cj.fit(demo, name, method)
            errors = evaluation.geometry_errors(truth.geometry, result.geometry)
            assert max(errors.values()) < 2e-3, errors
    finally:
        cj.models.unregister_model(name)


def test_no_recompilation_within_a_size_bucket(steady_programs):
    """Sample counts in one padding bucket share one compiled program; a new bucket adds one."""
    demo, _ = demo_and_truth("planar_relaxed", seed=11)
    config = fitting.FitConfig(restarts=2, irls_iterations=1)
    program = fit_many_program(cj.get_model("planar_relaxed"), config)
    for n in (100, 110, 128):  # bucket 128
        cj.fit(demo[:n], "planar_relaxed", config=config)
    assert program._cache_size() == 1
    cj.fit(demo[:150], "planar_relaxed", config=config)  # bucket 192
    assert program._cache_size() == 2
    assert [bucket_size(n) for n in (1, 16, 17, 24, 25, 33, 100, 1200)] == [16, 16, 24, 24, 32, 48, 128, 1536]


def test_one_shot_programs_agree_with_default_compilation():
    """A fit is three programs: the guesses and the chosen fit's summary (loop-free,
    ``programs.one_shot``: XLA level 0) and the IRLS loop (XLA's default level).  The
    level-0 summary (errors, geometry, covariance) equals the same program compiled at
    the default level to rounding, and the guesses program is shared by configs that
    differ in anything but the model, restart count and method's use of the wrench."""
    demo, _ = demo_and_truth("planar_relaxed", seed=11)
    config = fitting.FitConfig(restarts=2, irls_iterations=1)  # as test_no_recompilation_within_a_size_bucket
    model, config, batch, keys = prepare_many([demo[:100]], "planar_relaxed", config)
    assert programs.compiler_options(starts_lanes) == programs.ONE_SHOT_OPTIONS
    assert programs.compiler_options(summaries) == programs.ONE_SHOT_OPTIONS
    assert programs.compiler_options(fit_lanes) is None
    results = fitting.run_many(model, config, keys, batch)
    chosen = chosen_restarts(results, best_restarts(results))
    level0 = chosen_summaries(model, config, batch, chosen)
    default = jax.jit(functools.partial(summaries, model, *summary_static(config)))(
        chosen.params, batch, chosen.weights)
    flat0, flat = jax.tree_util.tree_leaves(level0), jax.tree_util.tree_leaves(default)
    assert len(flat0) == len(flat) > 5  # errors, geometry, quality and the covariance's parts
    for a, b in zip(flat0, flat):
        np.testing.assert_allclose(a, np.asarray(b), rtol=1e-7, atol=1e-12)
    other = fit_many_program(model, replace(config, irls_iterations=3, polish=1, uncertainty=False))
    assert other.starts is fit_many_program(model, config).starts


def test_one_guesses_program_for_many_models_draws_their_own_guesses():
    """``starts_many_lanes`` (a ``select``'s one guesses program for all its candidates)
    draws what each model's own ``starts_lanes`` draws, with each model's wrench use,
    and its key persists across processes (models in a tuple)."""
    demo, _ = demo_and_truth("planar_relaxed", seed=11)
    model, config, batch, keys = prepare_many([demo[:100]], "planar_relaxed",
                                                      fitting.FitConfig(restarts=2, irls_iterations=1))
    models = (model, cj.get_model("point_on_line"))
    both = programs.get(starts_many_lanes, models, 2, (True, False))(keys, batch)
    for m, wrench, drawn in zip(models, (True, False), both):
        own = programs.get(starts_lanes, m, 2, wrench)(keys, batch)
        assert set(own) == set(drawn)
        for name in own:
            np.testing.assert_allclose(np.asarray(drawn[name]), np.asarray(own[name]), rtol=1e-12, atol=1e-15)
    key = programs._static_key(starts_many_lanes, (models, 2, (True, False)))
    assert key is not None and "planar_relaxed" in key and "point_on_line" in key


@pytest.mark.slow(expected_s=9)
def test_chunked_many_equals_one_call():
    """run_many in chunks (bounded memory) gives the lanes of one big call."""
    demo, _ = demo_and_truth("planar_relaxed", seed=2)
    batch = stack_batches([demo[s:s + 16] for s in (0, 40, 80, 120, 160)])
    keys = jax.random.split(jax.random.PRNGKey(1), 5)
    config = fitting.FitConfig(restarts=2, irls_iterations=2)
    model = cj.get_model("planar_relaxed")
    whole = fitting.run_many(model, config, keys, batch)
    chunked = fitting.run_many(model, config, keys, batch, max_lane_samples=2 * 16 * 2)  # 2 windows per call
    np.testing.assert_allclose(chunked.objective, whole.objective, rtol=1e-9)
    np.testing.assert_allclose(chunked.params["normal_rotvec"], whole.params["normal_rotvec"], rtol=1e-8, atol=1e-12)


@pytest.mark.slow(expected_s=12)
def test_clear_programs_then_fit_again():
    """Long sweeps drop compiled programs between models; fitting afterwards recompiles
    and gives the same answer."""
    demo, _ = demo_and_truth("planar_relaxed", seed=3)
    config = fitting.FitConfig(restarts=1, irls_iterations=1)
    before = cj.fit(demo[:40], "planar_relaxed", config=config)
    programs.clear()
    assert programs.info()["live"] == 0
    after = cj.fit(demo[:40], "planar_relaxed", config=config)
    np.testing.assert_allclose(after.objective, before.objective, rtol=1e-12)


@pytest.mark.slow(expected_s=18)
def test_second_fit_does_not_retrace(steady_programs):
    """The same model, config and padding bucket reuse the traced and compiled program:
    a second fit traces nothing (counted by JAX's own tracing of the program body)."""
    demo, _ = demo_and_truth("planar_relaxed", seed=4)
    # 3 restarts: no other test builds this program, so the bucket-192 trace is this test's
    config = fitting.FitConfig(restarts=3, irls_iterations=2)
    previous = programs.use_program_dir(None)  # in memory only: a program loaded from disk is not traced at all
    try:
        cj.fit(demo[:100], "planar_relaxed", config=config)
        before = dict(programs.traces())
        cj.fit(demo[:110], "planar_relaxed", config=config)  # same bucket (128), other data
        assert programs.traces() == before
        cj.fit(demo[:150], "planar_relaxed", config=config)  # bucket 192: traced once more
        assert programs.traces()["fit_lanes"] == before["fit_lanes"] + 1
    finally:
        programs.use_program_dir(previous)


def test_iteration_limits_share_one_program(steady_programs):
    """Configs that differ only in IRLS iterations and LM steps run one compiled program
    (the limits are arguments), and the limits still act: more iterations, more steps."""
    demo, _ = demo_and_truth("planar_relaxed", seed=4)
    # (irls_iterations >= 2 on both: one iteration is plain least squares, whose
    # covariance differs, so it has a program of its own)
    short = fitting.FitConfig(restarts=2, irls_iterations=2, solver=solvers.LevenbergMarquardt(maxiter=3))
    long = fitting.FitConfig(restarts=2, irls_iterations=4, solver=solvers.LevenbergMarquardt(maxiter=12))
    previous = programs.use_program_dir(None)
    try:
        a = fitting.fit_many([demo[:60]], "planar_relaxed", short)[0]
        before = dict(programs.traces())
        b = fitting.fit_many([demo[:60]], "planar_relaxed", long)[0]
        assert programs.traces() == before
    finally:
        programs.use_program_dir(previous)
    model, keys, batch = cj.get_model("planar_relaxed"), jax.random.split(jax.random.PRNGKey(0), 1), \
        stack_batches([demo[:60]])
    steps_short = int(np.max(fitting.run_many(model, short, keys, batch).num_steps))
    steps_long = int(np.max(fitting.run_many(model, long, keys, batch).num_steps))
    assert steps_short <= 2 * 3 < steps_long  # summed over the IRLS iterations
    assert not np.allclose(a.weights, b.weights)


def _scaled(factor, x):
    return factor * x


def test_map_budget_clears_compiled_programs_before_the_process_runs_out(monkeypatch):
    """Each XLA:CPU executable maps pages per kernel and the kernel limits maps per
    process: over the budget, a new program first clears every compiled one (they
    rebuild on their next call), so a long run cannot abort in XLA."""
    for factor in (5.0, 6.0, 7.0):
        assert float(programs.get(_scaled, factor)(1.0)) == factor
    mapped = programs.map_count()
    assert 0 < mapped < programs.map_limit()
    cleared = programs.info()["cleared"]
    monkeypatch.setattr(programs, "MAP_BUDGET", (mapped - 1) / programs.map_limit())  # over budget now
    assert float(programs.get(_scaled, 8.0)(2.0)) == 16.0  # cleared, then built
    assert programs.info()["cleared"] == cleared + 1
    assert programs.info()["live"] == 1  # only the program being built survives the clear
    monkeypatch.setattr(programs, "MAP_BUDGET", 0.5)
    assert float(programs.get(_scaled, 5.0)(2.0)) == 10.0  # a cleared program rebuilds
    before = programs.map_count()
    programs.clear()
    assert programs.map_count() < before  # clearing really unmaps executables


def test_program_cache_is_bounded():
    """More programs than the bound: the least recently used are dropped, never more live."""
    evicted = programs.info()["evicted"]
    for factor in range(programs.MAX_PROGRAMS + 3):
        programs.get(_scaled, float(factor))  # building a program compiles nothing until it is called
    info = programs.info()
    assert info["live"] == programs.MAX_PROGRAMS and info["evicted"] >= evicted + 3
    assert float(programs.get(_scaled, 2.0)(3.0)) == 6.0


def test_lm_first_step_evaluates_the_start_and_keeps_the_step_budget():
    """init evaluates nothing; the loop's extra first iteration evaluates x0, so maxiter
    counts real steps: one step of a linear least squares lands (almost) on its solution,
    and a non-finite start stays where it was with the non-finite status."""
    a = jnp.asarray([[2.0, 0.0], [1.0, 3.0], [0.0, 1.0]])
    b = jnp.asarray([1.0, -2.0, 0.5])

    def residual(x, a, b):
        return a @ x - b

    x0 = jnp.asarray([5.0, -4.0])
    exact = np.linalg.lstsq(np.asarray(a), np.asarray(b), rcond=None)[0]
    one = solvers.LevenbergMarquardt(maxiter=1).minimize(None, residual, x0, a, b)
    assert int(one.num_steps) == 1
    np.testing.assert_allclose(one.params, exact, atol=1e-2)  # damping 1e-3: nearly Gauss-Newton
    optimum = float(np.sum((np.asarray(a) @ exact - np.asarray(b)) ** 2))
    many = solvers.LevenbergMarquardt(maxiter=20).minimize(None, residual, x0, a, b)
    assert int(many.status) == solvers.SUCCESS and 1 <= int(many.num_steps) < 20
    np.testing.assert_allclose(float(many.value), optimum, rtol=1e-9)
    bad = solvers.LevenbergMarquardt(maxiter=5).minimize(None, residual, jnp.asarray([jnp.nan, 0.0]), a, b)
    assert int(bad.status) == solvers.NONFINITE and int(bad.num_steps) == 0
    assert not np.isfinite(float(bad.value))


@pytest.mark.slow(expected_s=24)
def test_a_cylinder_turning_more_than_it_slides_is_found_from_its_turn_axis():
    """A cylindrical joint whose slide is short beside the arc its origin turns through
    (the generator's slide shrunk to 3 cm, 4 s; seeds 41-46, not used while writing the
    method): the positions' main direction is then not the axis, so the slide guess
    alone misses it (restart 0 of a one-restart fit: axis error 56-89 deg on 5 of these
    seeds), while the orientations turn about the axis whichever way the positions
    spread (``DataStats.turn_axis``), and the second data-driven start, about that axis
    through the centre of the positions' arc across it, finds it with no random restart
    (``FAST_FIT``: 2 restarts, both data-driven; before, the second was a random draw
    and 3 of the 6 were missed, axis errors 61-86 deg).
    Where nothing turns the statistics stay finite."""
    cfg = synthetic.SyntheticConfig(duration=4.0, motion_scale=0.03)
    off_main = 0
    for seed in range(41, 47):
        demo, truth = synthetic.generate("cylindrical", seed=seed, config=cfg)
        axis = np.asarray(truth.geometry["axis"])
        stats = data_stats(batch_from_demo(demo), use_wrench=True)
        assert abs(float(np.asarray(stats.turn_axis) @ axis)) > np.cos(np.radians(1.0)), seed
        across = np.asarray(stats.turn_center) - np.asarray(truth.geometry["point"])
        assert np.linalg.norm(across - (across @ axis) * axis) < 5e-3, seed
        off_main += abs(float(np.asarray(stats.axes)[:, 2] @ axis)) < np.cos(np.radians(30.0))
        errors = evaluation.geometry_errors(truth.geometry, cj.fit(demo, "cylindrical", config=FAST_FIT).geometry,
                                            "cylindrical")
        assert errors["axis"] < 1.0 and errors["point"] < 2e-3, (seed, errors)
    assert off_main >= 3  # the case in question: the axis is not the positions' main direction
    still, _ = demo_and_truth("prismatic", seed=11)
    for name in ("turn_axis", "turn_center"):
        assert np.all(np.isfinite(np.asarray(getattr(data_stats(batch_from_demo(still), use_wrench=True), name))))


@pytest.mark.parametrize("name", ["point_on_line", "point_on_plane"])
def test_the_wrench_locates_a_point_contact_for_the_first_guess(name):
    """At a point contact the whole wrench, friction included, acts through the contact
    point, so ``data_stats`` recovers it from force and moment alone (seed 11, noisy, with
    friction; the method was not tuned on it), restart 0 starts there, and without wrench
    data, or with no force at all, the statistics stay the origin's and finite."""
    demo, truth = demo_and_truth(name, seed=11)
    batch = batch_from_demo(demo)
    stats = data_stats(batch, use_wrench=True)
    contact_true = np.asarray(truth.geometry["contact_point_body"])
    assert np.linalg.norm(np.asarray(stats.contact_body) - contact_true) < 2e-3, (stats.contact_body, contact_true)
    world = demo.position + np.einsum("nij,j->ni", np.asarray(jax.vmap(rotation_matrix)(jnp.asarray(demo.quat))), contact_true)
    np.testing.assert_allclose(stats.contact_centroid, world.mean(axis=0), atol=2e-3)
    guess = cj.get_model(name).guess(stats)
    np.testing.assert_allclose(guess["contact_body"], stats.contact_body)

    kinematic = data_stats(batch, use_wrench=False)
    np.testing.assert_array_equal(kinematic.contact_body, np.zeros(3))
    np.testing.assert_allclose(kinematic.contact_centroid, kinematic.centroid)
    unloaded = data_stats(batch._replace(force=0.0 * batch.force, moment=0.0 * batch.moment), use_wrench=True)
    assert np.all(np.isfinite(np.asarray(unloaded.contact_body))) and np.allclose(unloaded.contact_body, 0.0)

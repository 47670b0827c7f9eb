"""Changepoint segmentation inside force-contact runs (issue 13): constraints that follow
each other without the force dropping."""

import json

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax import cli
from cinfer_jax.inference import carry, changepoint
from cinfer_jax.synthetic import composite
from cinfer_jax.inference import segmentation
from cinfer_jax.studies import paper as studies
from cinfer_jax.synthetic import generator as synthetic
from conftest import FAST_ESPRESSO


def test_contiguous_composite_is_one_force_run_with_continuous_pose():
    demo, spans = composite.contiguous_composite(composite.CONTIGUOUS_TASKS["pen_ruler"], seed=3)
    runs, _ = segmentation.force_segments(demo)
    assert len(runs) == 1  # the force never drops between the two constraints
    joint = spans[2].start_index
    step = np.linalg.norm(np.diff(demo.position, axis=0), axis=1)
    assert step[joint - 1] < 5 * np.median(step) + 0.002  # no jump at the joint
    assert [s.model for s in spans if s.kind == "constraint"] == ["point_on_plane", "point_on_line"]


@pytest.mark.slow(expected_s=47)
def test_slide_carry_drawer_found_inside_one_force_run():
    """The issue's failure: a planar slide, a loaded carry lifting straight off it, and a
    drawer pull, with the force on throughout.  Force thresholding sees one segment;
    changepoints must split it into the slide, the (rejected) carry and the drawer."""
    demo, spans = composite.contiguous_composite(composite.CONTIGUOUS_TASKS["slide_carry_drawer"], seed=5)
    force_only = cj.infer(demo, config=FAST_ESPRESSO, segmentation="force")
    assert force_only.segmentation == "force"
    assert len(force_only.segments) + len(force_only.rejected) == 1 and force_only.boundaries == []
    inference = cj.infer(demo, config=FAST_ESPRESSO)  # "changepoint" is the default (see segmentation.py)
    assert inference.segmentation == "changepoint"
    body = [s for s in spans if s.kind != "free"]
    edges = np.array(sorted({b.index for b in inference.boundaries}))
    for span in body[1:]:
        assert np.min(np.abs(demo.time[edges] - demo.time[span.start_index])) <= 0.1, inference.to_dict()["boundaries"]
    for span in body:
        if span.kind == "constraint":
            ious = [segmentation.span_iou((s.start_index, s.end_index), (span.start_index, span.end_index))
                    for s in inference.segments]
            assert max(ious) >= 0.8 and inference.segments[int(np.argmax(ious))].model == span.model
        else:
            assert any(segmentation.span_iou((r.start_index, r.end_index), (span.start_index, span.end_index)) >= 0.8
                       for r in inference.rejected)
    out = json.loads(json.dumps(inference.to_dict()))
    assert out["segmentation"] == "changepoint"
    assert all(set(b) == {"time", "index", "cost_drop", "interval", "interval_clipped"} and b["cost_drop"] > 0
               and b["interval"][0] <= b["time"] <= b["interval"][1] for b in out["boundaries"])


def _pen_ruler_pen(seed: int, ruler_s: float = 1.0, paper_s: float = 3.0):
    """A pen on paper, ``ruler_s`` along a ruler edge lying in the paper, then on the same
    paper again from where the ruler left it (the force on throughout): a short stretch
    of one constraint between two pieces of another."""
    import jax.numpy as jnp  # noqa: PLC0415

    from cinfer_jax.core.geometry import plane_frame  # noqa: PLC0415
    from cinfer_jax.models import sampling  # noqa: PLC0415

    cfg = synthetic.SyntheticConfig()
    rng = np.random.default_rng(seed)
    rec = composite._Recording(cfg)
    paper = synthetic.constrained_piece("point_on_plane", rng, rec.times(paper_s), cfg)
    t = rec.times(ruler_s)
    previous = ("point_on_plane", paper[0][-1], paper[1][-1], paper[4].params)
    ruler = synthetic.constrained_piece("point_on_line", rng, t, cfg,
                                        motion=composite._continuation("point_on_line", previous, rng, t, cfg))
    params = paper[4].params
    normal = np.asarray(plane_frame(jnp.asarray(params["normal_rotvec"])))[:, 2]
    contact_body = np.asarray(params["contact_body"])
    p_end, q_end = ruler[0][-1], ruler[1][-1]
    t = rec.times(paper_s)
    slide = sampling.smooth_signal(rng, t, 2, cfg.motion_scale)
    path = p_end + sampling.rotation(q_end) @ contact_body + (slide - slide[:1]) @ np.stack(sampling.orthonormal_pair(normal))
    quat = sampling.rebase(sampling.free_orientation(rng, t, q_end, cfg.rotation_scale), q_end)
    again = synthetic.constrained_piece("point_on_plane", rng, t, cfg,
                                        motion=(sampling.body_origin(path, quat, contact_body), quat, params))
    rec.hold(paper[0][0], paper[1][0], 0.5)
    for piece, model in ((paper, "point_on_plane"), (ruler, "point_on_line"), (again, "point_on_plane")):
        rec.add(piece[:4], "constraint", model, piece[4].geometry)
    rec.hold(again[0][-1], again[1][-1], 0.5)
    return rec.finish(rng)


@pytest.mark.slow(expected_s=10)
@pytest.mark.parametrize("seed", [11, 12])  # held out: not used while developing (below)
def test_a_short_stretch_between_two_pieces_of_one_constraint_is_not_masked(seed):
    """Issue 29, item 1 (a search that cannot mask short pieces): 1 s along a ruler edge
    between two stretches on the same paper, one force run.  Either half of any single
    split keeps the ruler's whole misfit, so no single split pays for itself: binary
    segmentation alone found no boundary (pilot seeds 201-203, used while developing;
    this test fails on the code before the pair search).  The pair search
    (``changepoint._epidemic_pair``) must find both boundaries, to 0.1 s.  The search
    alone, with the contiguous study's pen candidates: a whole ``infer`` of three pieces
    added 30 programs to the default suite (new recording counts and padded sizes for
    every selection program), the search alone 4.  Seeds 11 and 12, not used while
    developing."""
    from cinfer_jax.data.noise import estimate_noise  # noqa: PLC0415

    models = ["point_on_plane", "point_on_line", "planar_relaxed"]
    demo, spans = _pen_ruler_pen(seed)
    runs, _ = segmentation.force_segments(demo)
    assert len(runs) == 1
    (found,) = changepoint.run_changepoints(demo, runs, estimate_noise(demo), models, lambda m: "wrench")
    edges = np.array([b.index for b in found])
    truth = [s.start_index for s in spans if s.kind == "constraint"][1:]
    assert len(edges) == 2, (seed, [b.to_dict() for b in found])
    for index in truth:
        assert np.min(np.abs(demo.time[edges] - demo.time[index])) <= 0.1, (seed, edges, truth)
    for b in found:  # each boundary's support interval holds it (coverage: benchmarks/boundary_intervals.py)
        lo, hi = b.interval
        assert lo <= b.time <= hi and hi - lo < 1.0, b.to_dict()


def test_options_fail_with_one_line_errors(tmp_path, capsys):
    demo, _ = composite.contiguous_composite(composite.CONTIGUOUS_TASKS["drawer_turn"], seed=0)
    with pytest.raises(ValueError, match="unknown segmentation 'pelt'"):
        cj.infer(demo, segmentation="pelt")
    with pytest.raises(ValueError, match="grid_s and min_piece_s must be positive"):
        changepoint.ChangepointConfig(grid_s=0)
    with pytest.raises(ValueError, match="no contiguous continuation for 'planar'"):
        composite.contiguous_composite([("prismatic", 1.0), ("planar", 1.0)])
    path = cj.save_csv(demo, tmp_path / "d.csv")
    assert cli.main(["infer", str(path), "--segmentation", "pelt"]) == 2
    assert "invalid choice: 'pelt'" in capsys.readouterr().err


@pytest.mark.slow(expected_s=410)
def test_contiguous_study_meets_the_issue_goals():
    """Every contiguous task of the issue, seeds not used while developing (101, 102 were):
    median boundary error <= 0.1 s and the right model (or rejection, for carries) for
    >= 90 % of pieces, with the library's default changepoint settings."""
    models = {"pen_ruler": ["point_on_plane", "point_on_line", "planar_relaxed"],
              "slide_carry_drawer": list(composite.ESPRESSO_MODELS),
              "drawer_turn": ["prismatic", "axial", "prismatic_relaxed"]}
    result = studies.contiguous_study(studies.ContiguousStudyConfig(seeds=(0, 1, 2), models=models,
                                                                    segmentation="changepoint"))
    assert result["median_boundary_error_s"] <= 0.1, result
    assert result["accuracy"] >= 0.9, result


@pytest.mark.slow(expected_s=115)
def test_espresso_changepoints_find_what_force_finds():
    """On the espresso composites (free space between constraints), splitting force runs
    at changepoints finds every constraint that force segmentation finds, with the same
    model.  Extraneous segments are not asserted here: before the carry hypothesis
    (cinfer_jax.inference.carry) changepoints kept 2 (24 constraints) where force kept 0;
    with it, on the --quick study of 48 constraints, 0 under both
    (benchmarks/results/changepoint.json), not yet measured at this test's settings."""
    cfg = studies.SituatedStudyConfig(population=studies.Population(trials=1))

    def study(kind):
        return studies.situated_study(studies.SituatedStudyConfig(
            population=cfg.population, inference=segmentation.InferenceConfig(
                selection=cfg.inference.selection, segmentation=kind)))

    with_cp, force = study("changepoint"), study("force")
    assert force["correct"] == force["constraints"] > 0, force
    assert with_cp["correct"] == force["correct"], (with_cp, force)


@pytest.mark.slow(expected_s=101)
def test_kept_pieces_earn_their_boundary_and_their_constraint():
    """Two halves of one slide are joined (the BIC evidence of the two joined, under one
    prior width, beats the two apart less a changepoint's cost); a slide and a drawer
    that follow each other keep their boundary; a piece too short to say where its
    constraint is is not kept.  Seed 83 (no method developed on it)."""
    from cinfer_jax.inference.selection import SelectionConfig, select_many

    demo, spans = composite.contiguous_composite((("planar_relaxed", 3.0), ("prismatic_relaxed", 3.0)), seed=83)
    slide, drawer = [(s.start_index, s.end_index) for s in spans if s.kind != "free"][:2]
    middle = (slide[0] + slide[1]) // 2
    pieces = [(slide[0], middle), (middle, slide[1]), (slide[1], drawer[1])]  # contiguous: no free space between
    config = segmentation.InferenceConfig(selection=SelectionConfig(models=composite.ESPRESSO_MODELS))
    selections = select_many([demo[a:b] for a, b in pieces], config=config.selection)
    joined, chosen = segmentation.merge_unearned_boundaries(demo, pieces, selections, config)
    assert joined == [(slide[0], slide[1]), (slide[1], drawer[1])], joined
    assert [s.model for s in chosen] == ["planar_relaxed", "prismatic_relaxed"]
    # 0.1 s of a hinge: its axis is not determined to 5 deg (8.5 deg measured).
    hinge, _ = synthetic.generate("axial_relaxed", seed=83, config=synthetic.SyntheticConfig(duration=2.0))
    short = [(60, 72)]
    reasons = segmentation.piece_identification(hinge, short, select_many([hinge[a:b] for a, b in short],
                                                                           config=config.selection), config)
    assert reasons and next(iter(reasons.values())).startswith("not identified"), reasons


def _v_slide(seed: int, stroke_s: float = 3.0):
    """A planar-relaxed slide whose origin makes two straight strokes, 100 deg apart (a V,
    at rest at the corner), orientation free: each stroke alone is also a
    prismatic-relaxed motion (a line), the two together only a plane's."""
    from cinfer_jax.models import sampling  # noqa: PLC0415
    from cinfer_jax.models._common import true_plane  # noqa: PLC0415

    cfg = synthetic.SyntheticConfig()
    rng = np.random.default_rng(seed)
    rec = composite._Recording(cfg)
    point = sampling.random_centre(rng)
    plane, normal = true_plane(sampling.tilted_normal(rng), point)
    e1, e2 = sampling.orthonormal_pair(normal)
    second = np.cos(np.deg2rad(100.0)) * e1 + np.sin(np.deg2rad(100.0)) * e2
    t = rec.times(2 * stroke_s)
    half = len(t) // 2
    tau = np.concatenate([np.linspace(0.0, 1.0, half), np.linspace(0.0, 1.0, len(t) - half)])
    s = 1.5 * cfg.motion_scale * 0.5 * (1.0 - np.cos(np.pi * tau))[:, None]  # from rest to rest
    path = np.where(np.arange(len(t))[:, None] < half, point + s * e1, point + 1.5 * cfg.motion_scale * e1 + s * second)
    quat = sampling.free_orientation(rng, t, sampling.random_quat(rng), cfg.rotation_scale)
    piece = synthetic.constrained_piece("planar_relaxed", rng, t, cfg, motion=(path, quat, plane))
    rec.hold(piece[0][0], piece[1][0], 0.5)
    rec.add(piece[:4], "constraint", "planar_relaxed", piece[4].geometry)
    rec.hold(piece[0][-1], piece[1][-1], 0.5)
    demo, spans = rec.finish(rng)
    start = spans[1].start_index
    return demo, [(start, start + half), (start + half, spans[1].end_index)]


@pytest.mark.slow(expected_s=29)
def test_pieces_a_nested_constraint_fits_by_coincidence_are_joined_under_the_joined_spans_choice():
    """Two straight strokes of one planar-relaxed slide: each stroke is selected as
    prismatic-relaxed (a line fits it, and the BIC rewards the tighter model), their lines
    differ, so neither piece's model explains both and the BIC evidence keeps them apart.
    The joined span's own choice (the plane) passes the paper's null hypothesis on each
    stroke, so the boundary has no evidence of a change and the slide is one segment.
    Without the joined span's choice as a candidate (before 2026-12-24) the two were kept
    as prismatic-relaxed pieces; at ten times the outside noise a point sliding on a plane
    was cut so (``noise10x_10s/point_on_plane-1021``).  Seed 91, not used while
    developing."""
    from cinfer_jax.inference.selection import SelectionConfig, select_many  # noqa: PLC0415

    demo, pieces = _v_slide(91)
    config = segmentation.InferenceConfig(selection=SelectionConfig(models=composite.ESPRESSO_MODELS))
    selections = select_many([demo[a:b] for a, b in pieces], config=config.selection)
    assert [s.model for s in selections] == ["prismatic_relaxed", "prismatic_relaxed"]
    (joined_span,) = select_many([demo[pieces[0][0]:pieces[1][1]]], config=config.selection)
    assert joined_span.model == "planar_relaxed"
    split = pieces[0][1] - pieces[0][0]
    assert segmentation._one_explains_both(joined_span, ("prismatic_relaxed",), split, config) is None
    joined, chosen = segmentation.merge_unearned_boundaries(demo, pieces, selections, config)
    assert joined == [(pieces[0][0], pieces[1][1])], joined
    assert [s.model for s in chosen] == ["planar_relaxed"]


def test_carry_hypothesis_recovers_a_load_and_does_not_explain_a_slide():
    """The changepoint search's loaded-carry hypothesis (cinfer_jax.inference.carry): on
    a noise-free carry (seed 21) the closed-form fit finds the load's mass and hanging
    point, and explains the wrench to a small fraction of the noise scales; a planar
    slide with friction is not a carry; a still, unloaded recording stays finite."""
    rng = np.random.default_rng(21)
    t = np.arange(240) / 120.0
    position, quat, force, moment = composite.loaded_carry(rng, t, np.array([0.0, 0.0, 0.5]), np.array([1.0, 0, 0, 0]))
    demo = cj.Demonstration.from_arrays(t, position, quat, force, moment)
    data = carry.CarryData.of(demo)
    fit = carry.fit_carry(data, 0.3, 0.03)
    assert abs(fit.mass - 0.2) < 0.01 and np.allclose(fit.load_body, [0.0, 0.0, -0.06], atol=2e-3), fit
    assert np.median(carry.carry_errors(fit, data, 0.3, 0.03)) < 1e-2
    slide, _ = composite.composite([("planar_relaxed", 3.0)], seed=21)
    inner = carry.CarryData.of(slide)[60:420]
    assert np.median(carry.carry_errors(carry.fit_carry(inner, 0.3, 0.03), inner, 0.3, 0.03)) > 1.0
    still = cj.Demonstration.from_arrays(t, np.zeros((240, 3)), np.tile([1.0, 0, 0, 0], (240, 1)),
                                         np.zeros((240, 3)), np.zeros((240, 3)))
    data = carry.CarryData.of(still)
    errors = carry.carry_errors(carry.fit_carry(data, 0.3, 0.03), data, 0.3, 0.03)
    assert np.all(np.isfinite(errors)) and np.max(errors) < 1e-12


def test_carry_windows_batched_equal_one_at_a_time():
    """``fit_carry_windows`` (the search's batched carry costs) gives every window the
    fit and mean Cauchy loss of ``fit_carry`` on that window alone, whatever the windows
    it is padded with (lengths 8 to 400, a still stretch included); the rotations it reads
    are ``rotation_matrix``'s (scalar-first quaternions)."""
    import jax  # noqa: PLC0415

    from cinfer_jax.core.geometry import rotation_matrix  # noqa: PLC0415

    slide, _ = composite.composite([("planar_relaxed", 3.0)], seed=21)
    data = carry.CarryData.of(slide)
    np.testing.assert_allclose(data.rotation, np.asarray(jax.vmap(rotation_matrix)(slide.quat)), atol=1e-12)
    windows = [(0, 8), (10, 410), (60, 200), (100, 130), (0, len(slide))]
    fits, losses = carry.fit_carry_windows(data, windows, 0.3, 0.03, chunk=2)
    for (a, b), fit, loss in zip(windows, fits, losses):
        alone = carry.fit_carry(data[a:b], 0.3, 0.03)
        assert fit.mass == pytest.approx(alone.mass, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(fit.load_body, alone.load_body, rtol=1e-9, atol=1e-12)
        assert loss == pytest.approx(np.mean(np.log1p(carry.carry_errors(alone, data[a:b], 0.3, 0.03))), rel=1e-12)


@pytest.mark.slow(expected_s=26)
def test_changepoint_decisions_take_every_sample_of_a_window():
    """Issue 29, item 1: a window's decision cost is the Cauchy loss summed over *all*
    its samples under the fits made on its subsample, least over the candidates and the
    carry; the (window, sample) pairs program equals each window evaluated as its own
    batch.  Recording: seed 5's slide, carry and drawer (the test above's)."""
    from cinfer_jax.data.batch import stack_batches
    from cinfer_jax.data.noise import estimate_noise, inherit_noise
    from cinfer_jax.jit import programs
    from cinfer_jax.synthetic.composite import ESPRESSO_MODELS

    demo, _ = composite.contiguous_composite(composite.CONTIGUOUS_TASKS["slide_carry_drawer"], seed=5)
    noise = estimate_noise(demo)
    costs = changepoint.WindowCosts(demo, noise, ESPRESSO_MODELS, lambda m: "wrench", changepoint.ChangepointConfig())
    cached = changepoint.CachedCosts(costs)
    (a, b), = segmentation.force_segments(demo)[0]
    windows = [(a, a + 200), (a + 40, a + 240), (b - 230, b - 30)]  # one padded size below: one program per model
    exact = cached.full(windows)
    differs = 0
    for (x, y), value in zip(windows, exact):
        totals = []
        for hypothesis in cached._hypotheses((x, y)):
            if isinstance(hypothesis, carry.CarryFit):
                totals.append(float(np.sum(costs.sample_losses(hypothesis, x, y))))
                continue
            model, method, scales, params = hypothesis
            batch = stack_batches([inherit_noise(demo[x:y], noise)], pad_to=256)
            errors = programs.get(changepoint._sample_errors, model, method, scales)(
                {k: np.asarray(v)[None] for k, v in params.items()}, batch)
            own = np.log1p(np.maximum(np.asarray(errors)[0, : y - x], 0.0))
            assert np.allclose(costs.sample_losses(hypothesis, x, y), own, rtol=1e-9, atol=1e-12)
            totals.append(float(own.sum()))
        assert np.isclose(value, min(totals), rtol=1e-9), (x, y, value, totals)
        differs += not np.isclose(value, cached[(x, y)], rtol=1e-6)
    assert differs >= 1  # the decision cost is not the subsample's n x mean


@pytest.mark.slow(expected_s=45)
def test_pieces_across_a_short_force_lapse_are_joined_only_if_the_pose_stays_on_the_constraint():
    """A steady hand's contact force passes near zero for a few samples (an outside
    cylindrical recording in contact for 10 s had a 9-sample dip, and was reported as two
    constraints): the two force runs' pieces are joined when the joined span's fit passes
    the null hypothesis on each piece and the lapse's poses stay on the constraint.  The
    same lapse with the tool lifted 1 cm off the board is two contacts, and so is any
    lapse with joining across lapses off (``lapse_samples=0``, the paper's reading);
    without the test of the lapse's own poses the lifted one was joined too.
    Planar-relaxed slide, seed 93 (no method developed on it)."""
    from cinfer_jax.inference.selection import SelectionConfig, select_many  # noqa: PLC0415

    # 6 s: pieces and joined span in the padded shapes of the V-slide test above (shared programs)
    demo, truth = synthetic.generate("planar_relaxed", seed=93, config=synthetic.SyntheticConfig(duration=6.0))
    normal = np.asarray(truth.geometry["normal"])
    a, b = len(demo) // 2, len(demo) // 2 + 9
    pieces = [(0, a), (b, len(demo))]
    config = segmentation.InferenceConfig(selection=SelectionConfig(models=composite.ESPRESSO_MODELS))
    rng = np.random.default_rng(93)
    force, moment, position = demo.force.copy(), demo.moment.copy(), demo.position.copy()
    force[a:b] = rng.normal(scale=0.05, size=(b - a, 3))  # the sensor's noise alone
    moment[a:b] = rng.normal(scale=0.005, size=(b - a, 3))
    lifted = position.copy()
    lifted[a:b] += 0.01 * np.sin(np.linspace(0.0, np.pi, b - a))[:, None] * normal  # off and back in 75 ms
    for pose, joins in ((position, True), (lifted, False)):
        dipped = cj.Demonstration.from_arrays(demo.time, pose, demo.quat, force, moment)
        selections = select_many([dipped[p:q] for p, q in pieces], config=config.selection)
        assert [s.model for s in selections] == ["planar_relaxed", "planar_relaxed"]
        joined, chosen = segmentation.merge_unearned_boundaries(dipped, pieces, selections, config, lapse_samples=72)
        assert joined == ([(0, len(demo))] if joins else pieces), (joins, joined)
        if joins:
            assert [s.model for s in chosen] == ["planar_relaxed"]
            apart, _ = segmentation.merge_unearned_boundaries(dipped, pieces, selections, config)
            assert apart == pieces

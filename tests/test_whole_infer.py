"""One whole ``infer`` in the default run (issue 52): the installed command's code path
(``cinfer_jax.cli.main``) on the synthetic espresso task as ``cinfer generate --model
espresso`` writes it, with the README's candidates and the default (changepoint)
segmentation and fit settings, its JSON read from stdout.

Seed 1001: held out, not used while developing the segmentation or the selectors.  The
bounds were set from the errors this run measured (stated next to them), a few times
over, so a regression shows; they are not tuned to pass.
"""

import json

import numpy as np

from cinfer_jax import cli
from conftest import module_state
from cinfer_jax.inference import evaluation
from cinfer_jax.inference.segmentation import span_iou
from cinfer_jax.synthetic import composite

SEED = 1001
# Measured on this seed: every IoU 0.989; planar_relaxed normal 0.022 deg, offset 0.04 mm;
# prismatic_relaxed direction 0.0046 deg, point 0.02 mm; axial_relaxed axis 0.12 deg,
# centre 0.39 mm, radius 0.13 mm.  Bounds ~5x those (deg for directions, m otherwise).
BOUNDS = {"planar_relaxed": {"normal": 0.1, "offset": 2e-4},
          "prismatic_relaxed": {"direction": 0.03, "point": 1e-4},
          "axial_relaxed": {"axis": 0.6, "center": 2e-3, "radius": 7e-4}}


def test_cli_infer_on_the_espresso_task_finds_each_constraint_where_and_what_it_is(tmp_path, capsys):
    path = tmp_path / "task.csv"
    assert cli.main(["generate", "--model", "espresso", "--out", str(path), "--seed", str(SEED)]) == 0
    capsys.readouterr()
    _, spans = composite.espresso_task(seed=SEED)  # the generator's truth for the file just written
    state = module_state()
    assert cli.main(["infer", str(path), "--models", "planar_relaxed,prismatic_relaxed,axial_relaxed"]) == 0
    assert module_state() == state, "an infer changed module-level state"
    out = json.loads(capsys.readouterr().out)
    assert len(out["constraints"]) == 3  # three different constraints: none grouped with another
    segments = out["segments"]
    constraints = [s for s in spans if s.kind == "constraint"]
    assert [s.model for s in constraints] == ["planar_relaxed", "prismatic_relaxed", "axial_relaxed"]
    assert len(segments) == len(constraints), [(s["model"], s["start_index"], s["end_index"]) for s in segments]
    for span in constraints:
        ious = [span_iou((s["start_index"], s["end_index"]), (span.start_index, span.end_index)) for s in segments]
        best = segments[int(np.argmax(ious))]
        assert max(ious) >= 0.95 and best["model"] == span.model, (span, max(ious), best["model"])
        errors = evaluation.geometry_errors(span.geometry, {k: np.asarray(v) for k, v in best["geometry"].items()},
                                            span.model)
        assert set(errors) == set(BOUNDS[span.model])
        for key, err in errors.items():
            assert err < BOUNDS[span.model][key], (span.model, key, err, errors)

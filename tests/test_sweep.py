"""Fit-vs-samples sweep: the paper's headline trend, determinism, and clear errors."""

import numpy as np
import pytest

from cinfer_jax import fitting
from cinfer_jax.studies import paper as studies
from cinfer_jax.studies import sweep


@pytest.mark.slow(expected_s=22)
def test_wrench_beats_kinematic_for_point_on_plane_at_small_n():
    """Paper Fig. 6: with few samples, wrench data pins the plane that a short kinematic
    window leaves undetermined."""
    recordings = studies.sweep_recordings("point_on_plane", studies.Population(demonstrators=2, trials=1))
    config = sweep.SweepConfig(sample_counts=(20,), windows=8, fit=fitting.FitConfig(restarts=4, irls_iterations=5),
                               reference_stride=8)
    summary = {r["method"]: r for r in sweep.summarize(sweep.fit_vs_samples("point_on_plane", recordings, config))}
    assert summary["wrench"]["mean_error_m"] < 0.5 * summary["kinematic"]["mean_error_m"], summary
    assert all(np.isfinite(r["mean_error_m"]) for r in summary.values())
    # Predicted (RMS standard error) and actual (RMS error against the truth) per item.
    assert {"pred_normal_deg", "actual_normal_deg", "pred_contact_point_body_mm"} <= set(summary["wrench"])


def test_independent_reference_shares_the_constraint():
    recordings = studies.sweep_recordings("point_on_plane", studies.Population(demonstrators=1, trials=1))
    rec = recordings[0]
    assert len(rec.demo) == len(rec.reference) == 1200
    assert rec.reference.time[0] > rec.demo.time[-1]  # the second half: new motion, same plane
    own = studies.sweep_recordings("planar", studies.Population(demonstrators=1, trials=1))[0]
    assert own.reference is own.demo


def test_windows_depend_only_on_seed_and_n():
    a = sweep.draw_windows([1200, 1200, 300], 240, 6, seed=3)
    assert a == sweep.draw_windows([1200, 1200, 300], 240, 6, seed=3)
    assert a != sweep.draw_windows([1200, 1200, 300], 240, 6, seed=4)
    assert all(start + 240 <= [1200, 1200, 300][rec] for rec, start in a)
    with pytest.raises(ValueError, match="no recording has 2000 samples"):
        sweep.draw_windows([1200], 2000, 2, seed=0)


def test_bad_sweep_configs_are_clear():
    with pytest.raises(ValueError, match="unknown method 'pose'"):
        sweep.SweepConfig(methods=("pose",))
    with pytest.raises(ValueError, match="sample_counts"):
        sweep.SweepConfig(sample_counts=(0, 5))

"""Calibration per item type and window length (:mod:`cinfer_jax.studies.calibration`):
the binomial intervals, the table's verdicts, the windows, one real fit's rows, and the
experiment script's re-plot path in a subprocess."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.fitting import uncertainty
from cinfer_jax.studies import calibration
from conftest import demo_and_truth

Z2 = uncertainty.Z95 ** 2


def test_wilson_interval_closed_forms_and_empty():
    # k = n: the lower end is n / (n + z^2) (0.758 for 12 items), the upper 1.
    lo, hi = calibration.wilson_interval(12, 12)
    assert lo == pytest.approx(12 / (12 + Z2)) and hi == 1.0
    # k = 0: the upper end is z^2 / (n + z^2).
    assert calibration.wilson_interval(0, 20) == pytest.approx((0.0, Z2 / (20 + Z2)))
    assert calibration.wilson_interval(0, 0) == (0.0, 1.0)
    a, b = calibration.wilson_interval(30, 40)
    assert a < 0.75 < b and b - a < 0.3


def _rows(item, window, covered, whole=False):
    return [{"item": item, "window": window, "whole": whole, "covered": c} for c in covered]


def test_coverage_table_within_consistent_and_inconsistent():
    rows = (_rows("normal", 40, [True] * 34 + [False] * 2)      # 0.94: within
            + _rows("normal", 120, [True] * 12)                 # 1.00: outside, consistent
            + _rows("offset", 40, [True] * 5 + [False] * 7)     # 0.42: interval below 0.85
            + _rows("offset", 1200, [True, False], whole=True))  # 0.50 of 2: consistent
    table = calibration.coverage_table(rows)
    cells = table["per_item"]
    assert cells["normal"]["40"]["within"] and cells["normal"]["40"]["consistent"]
    assert not cells["normal"]["120"]["within"] and cells["normal"]["120"]["consistent"]
    assert not cells["offset"]["40"]["consistent"] and cells["offset"]["40"]["interval"][1] < 0.85
    assert cells["offset"]["whole"]["n"] == 2 and cells["offset"]["whole"]["consistent"]
    assert table["inconsistent"] == ["offset@40"]
    assert table["cells_within"] == 0.25 and table["cells_consistent"] == 0.75
    assert table["worst_cell"] == pytest.approx(5 / 12)
    assert table["overall"] == pytest.approx(52 / 62)
    assert table["per_window"]["whole"] == 0.5
    # what an exactly calibrated method reads on cells of these sizes (12, 12, 36, 2)
    chance = [calibration.chance_within(n) for n in (12, 12, 36, 2)]
    assert chance[0] == pytest.approx(12 * 0.05 * 0.95**11)  # only 11 of 12 lies inside 0.85-0.99
    assert chance[3] == 0.0  # 2 regions read 0, 0.5 or 1
    assert table["cells_within_expected"] == pytest.approx(np.mean(chance))
    assert table["all_within_probability"] == 0.0
    assert calibration.chance_within(1000) > 0.99 and calibration.chance_within(6) == 0.0
    # the identified items' own table: rows flagged unidentified left out
    flagged = [dict(r, unidentified=i < 2) for i, r in enumerate(_rows("axis", 40, [False] * 2 + [True] * 10))]
    both = calibration.coverage_table(flagged)
    assert both["unidentified_items"] == 2 and both["overall"] == pytest.approx(10 / 12)
    assert both["identified"]["overall"] == 1.0 and both["identified"]["per_item"]["axis"]["40"]["n"] == 10


def test_windows_spread_disjoint_and_checked():
    demo, _ = demo_and_truth("planar", seed=200)
    windows = calibration.windows_of(demo, 40, 6)
    assert [len(w) for w in windows] == [40] * 6
    starts = [int(np.argmin(np.abs(demo.time - w.time[0]))) for w in windows]
    assert starts[0] == 0 and starts[-1] == len(demo) - 40 and min(np.diff(starts)) >= 40
    assert calibration.windows_of(demo, None, 6) == [demo]
    # by default: tiled with disjoint windows (1200 samples: 30 of 40), at least MIN_WINDOWS
    tiled = calibration.windows_of(demo, 40)
    assert len(tiled) == len(demo) // 40 and sum(len(w) for w in tiled) == 40 * len(tiled)
    assert len(calibration.windows_of(demo, 360)) == calibration.MIN_WINDOWS
    with pytest.raises(ValueError, match="does not fit"):
        calibration.windows_of(demo, len(demo) + 1, 2)


def test_window_coverage_rows_of_a_real_fit():
    """The whole 10 s recording (the programs of test_uncertainty's calibration check):
    one row per item the truth gives, with the label, finite standard errors, and the
    same verdict ``uncertainty.covers`` gives the same fit."""
    demo, truth = demo_and_truth("planar", seed=200)
    config = cj.FitConfig(restarts=4, irls_iterations=5)
    rows = calibration.window_coverage(demo, "planar", truth.geometry, windows=(None,), config=config,
                                       label={"file": "planar-200"})
    assert [r["item"] for r in rows] == list(cj.get_model("planar").geometry_types)
    assert all(r["file"] == "planar-200" and r["whole"] and r["window"] == len(demo) for r in rows)
    assert all(np.isfinite(r["predicted"]) and r["predicted"] > 0 for r in rows)
    fit = cj.fit(demo, "planar", config=config)
    covered = uncertainty.covers(cj.get_model("planar"), truth.geometry, fit.geometry,
                                            fit.covariance["geometry"])
    assert {r["item"]: r["covered"] for r in rows} == covered


def test_script_replots_rows_without_fitting(tmp_path):
    rows = [dict(r, unidentified=False)
            for r in _rows("normal", 40, [True] * 11 + [False]) + _rows("axis", 360, [True] * 3 + [False] * 9)]
    source = tmp_path / "validation.json"
    source.write_text(json.dumps({"coverage": {"rows": rows}}))
    script = Path(__file__).parent.parent / "experiments" / "window_calibration.py"
    proc = subprocess.run([sys.executable, str(script), "--sources", "outside", "--outside-json", str(source),
                           "--out", str(tmp_path / "c.json"), "--figure", str(tmp_path / "c.png")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "RESULT outside overall=0.583" in proc.stdout and "inconsistent=axis@360" in proc.stdout
    assert (tmp_path / "c.png").stat().st_size > 10_000
    out = json.loads((tmp_path / "c.json").read_text())
    assert out["tables"]["outside"]["per_item"]["normal"]["40"]["n"] == 12
    bad = subprocess.run([sys.executable, str(script), "--sources", "elsewhere"], capture_output=True, text=True,
                         timeout=300)
    assert bad.returncode == 2 and "unknown sources" in bad.stderr


@pytest.mark.slow(expected_s=150)  # four 10 s recordings, windows of every length: 114 s here (programs cached)
def test_window_calibration_on_unseen_seeds(tmp_path):
    """Our generator, seeds 5000-5003 (never used to tune the method), planar and
    prismatic: over every window length (30 / 10 / 6 windows of 40 / 120 / 360 samples
    and the whole recording), nominal 95 % regions hold the truth 85-99 % of the time,
    over all items and over the identified ones."""
    from conftest import run_watched  # noqa: PLC0415

    script = Path(__file__).parent.parent / "experiments" / "window_calibration.py"
    proc = run_watched([sys.executable, str(script), "--sources", "synthetic", "--models", "planar", "prismatic",
                        "--seeds", "2", "--first-seed", "5000", "--out", str(tmp_path / "w.json")], timeout_s=1800)
    assert proc.returncode == 0, proc.stderr[-5000:]
    out = json.loads((tmp_path / "w.json").read_text())
    rows = out["rows"]["synthetic"]
    assert len(rows) == (3 + 2) * 2 * (30 + 10 + 6 + 1)  # (planar 3 + prismatic 2 items) x 2 seeds x windows
    table = out["tables"]["synthetic"]
    summary = (table["per_window"], table["identified"]["per_window"])
    assert 0.85 <= table["overall"] <= 0.99, summary
    assert 0.85 <= table["identified"]["overall"] <= 0.99, summary

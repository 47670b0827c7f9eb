"""Repeated constraints recognised (cinfer_jax.inference.grouping): agreement by the
items' own metrics, pooling by information, and a whole inference of a recording whose
three constraints recur five times (slow; seed 2005, held out; benchmarks/recurring_constraints.py
reports seeds 2001-2005)."""

import numpy as np
import pytest

from cinfer_jax.inference.grouping import distances, group_constraints, pool

NORMAL = np.array([0.0, 0.6, 0.8])
SE_RAD, SE_M = np.radians(0.5), 1e-3  # a direction's and an offset's standard errors


def _plane(normal=NORMAL, offset=0.3, se_rad=SE_RAD, se_m=SE_M):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    tangent = np.eye(3) - np.outer(n, n)
    # sqrt(trace) of the tangent covariance is se_rad: each of the two tangent axes se/sqrt 2
    return {"normal": n, "offset": offset}, {"normal": tangent * se_rad**2 / 2, "offset": np.array([[se_m**2]])}


def _line(point, direction=(1.0, 0.0, 0.0), se_m=SE_M, se_rad=SE_RAD):
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    across = np.eye(3) - np.outer(d, d)
    return ({"point": np.asarray(point, float), "direction": d},
            {"point": across * se_m**2 / 2, "direction": across * se_rad**2 / 2})


def test_identical_occurrences_pool_to_one_over_sqrt_n():
    geometry, cov = _plane()
    pooled, _, unc = pool("planar_relaxed", [geometry] * 4, [cov] * 4)
    np.testing.assert_allclose(pooled["normal"], NORMAL, atol=1e-12)
    assert pooled["offset"] == pytest.approx(0.3)
    assert unc["normal_deg"] == pytest.approx(0.5 / 2, rel=1e-9)  # 1/sqrt(4)
    assert unc["offset_mm"] == pytest.approx(1.0 / 2, rel=1e-9)


def test_pooling_weighs_by_information():
    a, ca = _plane(offset=0.300, se_m=1e-3)
    b, cb = _plane(offset=0.303, se_m=3e-3)  # nine times less information
    pooled, _, unc = pool("planar_relaxed", [a, b], [ca, cb])
    assert pooled["offset"] == pytest.approx((9 * 0.300 + 0.303) / 10)
    assert unc["offset_mm"] == pytest.approx(np.sqrt(1 / (1 + 1 / 9)))


def test_a_flipped_normal_is_the_same_plane():
    a, ca = _plane()
    b, cb = _plane(normal=-NORMAL, offset=-0.3)
    assert max(distances("planar_relaxed", a, ca, b, cb).values()) == pytest.approx(0.0, abs=1e-12)
    pooled, _, _ = pool("planar_relaxed", [a, b], [ca, cb])
    np.testing.assert_allclose(pooled["normal"], NORMAL, atol=1e-12)
    assert pooled["offset"] == pytest.approx(0.3)


@pytest.mark.parametrize("shift_se, joined", [(1.0, True), (2.0, True), (6.0, False), (20.0, False)])
def test_agreement_is_within_the_combined_uncertainty(shift_se, joined):
    """Offsets ``shift_se`` combined standard errors apart: the 99 % test for one
    dimension is 2.58 combined standard errors."""
    a, ca = _plane()
    b, cb = _plane(offset=0.3 + shift_se * np.sqrt(2) * SE_M)
    groups = group_constraints(["planar_relaxed"] * 2, [a, b], [ca, cb])
    assert (len(groups) == 1) == joined


def test_a_lines_point_may_lie_anywhere_along_it():
    a, ca = _line([0.0, 0.1, 0.2])
    b, cb = _line([0.5, 0.1, 0.2])  # the same line, another point of it
    c, cc = _line([0.5, 0.1, 0.22])  # 20 mm across it: another line
    assert max(distances("prismatic_relaxed", a, ca, b, cb).values()) < 1e-9
    groups = group_constraints(["prismatic_relaxed"] * 3, [a, b, c], [ca, cb, cc])
    assert [g.occurrences for g in groups] == [(0, 1), (2,)]
    pooled = groups[0].geometry
    across = pooled["point"] - np.array([0.0, 0.1, 0.2])
    assert abs(across[1]) < 1e-12 and abs(across[2]) < 1e-12  # still on the line


def test_other_models_and_missing_covariances_stay_apart():
    a, ca = _plane()
    groups = group_constraints(["planar_relaxed", "planar", "planar_relaxed"], [a, a, a], [ca, ca, None])
    assert [g.occurrences for g in groups] == [(0,), (1,), (2,)]
    assert groups[2].uncertainty == {}


@pytest.mark.slow(expected_s=60)
@pytest.mark.xfail(strict=True, reason="seed 2005 (held out): one drawer's five occurrences stay two groups (2 + 3), "
                   "each ~1.4 pooled standard errors from the truth on opposite sides: the fits' standard errors "
                   "(noise only, 0.045 mm / 0.01 deg) do not cover the spread between occurrences; a model-error "
                   "variance (issue 49) is what is missing")
def test_three_constraints_recurring_five_times_make_three_groups_of_five():
    """The issue's goal on seed 2005 (held out; 2004 was the pilot the joint test was
    chosen on): three groups of five, each pooled standard error <= 0.6 of the median
    single one, each pooled error within 3 pooled standard errors."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from recurring_constraints import recurring  # noqa: PLC0415

    row = recurring(2005)
    assert row["found"] == row["total"] == 15
    assert sorted(g["size"] for g in row["groups"]) == [5, 5, 5]
    for g in row["groups"]:
        for name, item in g["items"].items():
            assert item["ratio"] <= 0.6, (g["model"], name, item)
            assert item["error_in_se"] <= 3.0, (g["model"], name, item)

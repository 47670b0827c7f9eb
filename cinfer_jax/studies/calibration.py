"""Calibration of the fit uncertainty per item type and window length: how often each
geometry item's nominal 95 % region (:func:`cinfer_jax.fitting.uncertainty.covers`) holds
the truth, on windows of a few fixed lengths cut from recordings whose truth is known
(the project's generator or an outside one; ``experiments/window_calibration.py`` runs
both and draws the figure, ``benchmarks/validation.py`` the outside part).

Why windows of fixed *sample* counts rather than recordings of a few durations: the
covariance's weak points are set by how many correlation lengths a fit spans (the wrench
rows use 0.2 s smoothed poses, :func:`cinfer_jax.fitting.uncertainty.hac_meat`), so a
40-sample window (1.7 smoothing windows at 120 Hz) tests what a 10 s recording cannot.

Why each cell carries a binomial interval: a cell of ``n`` items at a true coverage of
0.95 reads ``n / n`` with probability ``0.95^n`` (0.54 for 12 items), so "every cell within
85-99 %" cannot be read off small cells.  :func:`coverage_table` reports each cell's Wilson
95 % interval and whether it is *within* the band (the point value) and *consistent*
with it (the interval meets the band); a cell whose interval lies wholly below 0.85 (or
above 0.99) is a real miscalibration at that size.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math

import numpy as np

from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.fitting import uncertainty
from cinfer_jax.inference import evaluation
from cinfer_jax.fitting.api import fit_many
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.models.base import ConstraintModel, get_model

__all__ = ["BAND", "MIN_WINDOWS", "WINDOWS", "chance_within", "coverage_table", "item_errors", "wilson_interval", "window_coverage",
           "window_label", "windows_of"]

WINDOWS = (40, 120, 360, None)  # samples (None: the whole recording)
MIN_WINDOWS = 6  # windows per recording and length at least (overlapping where the recording is short)
BAND = (0.85, 0.99)  # accepted share of nominal 95 % regions that hold the truth


def windows_of(demo: Demonstration, size: int | None, count: int | None = None) -> list[Demonstration]:
    """Windows of ``size`` samples spread evenly over ``demo`` (the first at its start, the
    last at its end), or ``[demo]`` for ``size=None``.  ``count``: how many; ``None`` tiles
    the recording with as many disjoint windows as fit, at least :data:`MIN_WINDOWS`
    (those overlap).  Slices keep the whole recording's velocities and noise model.

    Why tile: a cell's share is only as exact as its count (a 95 % region reads 12 of 12
    items half the time), and disjoint windows of one recording are nearly independent
    fits, so a short window length gets as many as the recording holds."""
    if size is None:
        return [demo]
    if not 0 < size <= len(demo):
        raise ValueError(f"a window of {size} samples does not fit a recording of {len(demo)}")
    count = max(MIN_WINDOWS, len(demo) // size) if count is None else count
    starts = np.linspace(0, len(demo) - size, count).astype(int)
    return [demo[a:a + size] for a in starts]


def item_errors(model: str | ConstraintModel, truth: Mapping, geometry: Mapping) -> dict[str, float]:
    """Each item's actual error in the unit its standard error is reported in
    (:attr:`~cinfer_jax.models.geometry_types.Quantity.report_unit`: deg, mm, or a pitch's
    own, absolute rather than the evaluation's relative error), for predicted-vs-actual
    comparisons.  Items ``truth`` lacks are left out."""
    model = get_model(model)
    keys = [k for k in model.geometry_types if k in truth]
    errors = evaluation.geometry_errors({k: truth[k] for k in keys} | {k: geometry[k] for k in model.geometry_types
                                                                       if k not in truth}, geometry, model)
    out = {}
    for key in keys:
        kind = model.geometry_types[key]
        if kind.unit == "ratio":  # pitch: the evaluation error is relative; use the absolute one
            out[key] = abs(float(geometry[key]) - float(truth[key]))
        else:
            out[key] = float(errors[key]) * (1e3 if kind.report_unit == "mm" else 1.0)
    return out


def window_coverage(demo: Demonstration, model: str | ConstraintModel, truth: Mapping, *,
                    windows: Sequence[int | None] = WINDOWS, per_length: int | None = None,
                    config: FitConfig | None = None, label: Mapping | None = None) -> list[dict]:
    """One row per (window, item of ``truth``): fit ``model`` to windows of each length in
    ``windows`` (``per_length`` of them, default :func:`windows_of`'s tiling; one batched
    :func:`cinfer_jax.fitting.api.fit_many` per length) and record whether the item's
    nominal 95 % region holds the truth.

    Row keys: ``window`` (samples), ``whole`` (the whole recording), ``item``, ``covered``,
    ``unidentified``, ``predicted`` (the reported standard error) and ``actual`` (the
    error, :func:`item_errors`), both in the item's ``unit``, plus
    ``label``'s entries (e.g. the file).  Items ``truth`` lacks are filled with the fit's own
    value and not counted."""
    model = get_model(model)
    keys = [k for k in model.geometry_types if k in truth]
    rows = []
    for size in windows:
        for fit in fit_many(windows_of(demo, size, per_length), model, config or FitConfig()):
            covered = uncertainty.covers(model, dict(fit.geometry) | {k: truth[k] for k in keys},
                                         fit.geometry, fit.covariance["geometry"])
            actual = item_errors(model, truth, fit.geometry)
            for key in keys:
                kind = model.geometry_types[key]
                rows.append({**(label or {}), "model": model.name, "window": size or len(demo),
                             "whole": size is None, "item": key, "covered": bool(covered[key]),
                             "unidentified": key in fit.uncertainty["unidentified"], "unit": kind.report_unit,
                             "predicted": float(fit.uncertainty[uncertainty.key_name(key, kind)]),
                             "actual": actual[key]})
    return rows


def wilson_interval(k: int, n: int, z: float = uncertainty.Z95) -> tuple[float, float]:
    """The Wilson score interval (95 % for the default ``z``) of a share ``k / n``; ``(0, 1)``
    for ``n = 0``.  Why Wilson: at shares near 1 and small ``n`` the normal interval leaves
    [0, 1] or collapses to a point (``k = n``)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def chance_within(n: int, band: tuple[float, float] = BAND, nominal: float = 0.95) -> float:
    """The probability that a cell of ``n`` regions reads a share inside ``band`` when
    every region covers the truth with probability exactly ``nominal`` (independently):
    ``P(lo <= K / n <= hi)``, ``K ~ Binomial(n, nominal)``.

    Why: what a cell can show depends on its size.  A cell of 6 reads 5/6 = 0.83 or 1.0
    (never inside 0.85-0.99); of 20, it reads 1.0 a third of the time.  Summed over a
    table's cells, this is the share of cells a perfectly calibrated method would have
    inside the band on the same windows (``cells_within_expected``): the yardstick for
    ``cells_within``, whose own reading alone says little on a small set."""
    lo, hi = band
    p = float(nominal)
    return float(sum(math.comb(n, k) * p**k * (1.0 - p) ** (n - k) for k in range(n + 1) if lo <= k / n <= hi))


def window_label(row: Mapping) -> str:
    """A row's column: its window length in samples, or ``"whole"``."""
    return "whole" if row["whole"] else str(row["window"])


def coverage_table(rows: Sequence[Mapping], band: tuple[float, float] = BAND, identified: bool = True) -> dict:
    """Coverage per item and window length, per window length and overall.

    Each cell: ``coverage``, ``n``, ``interval`` (Wilson 95 %), ``within`` (the share lies in
    ``band``) and ``consistent`` (the interval meets ``band``).  Summary: ``overall``,
    ``worst_cell``, ``cells_within`` and ``cells_consistent`` (shares of the cells),
    ``cells_within_expected`` and ``all_within_probability`` (what an exactly calibrated
    method would read on cells of these sizes, :func:`chance_within`), the
    cells ``inconsistent`` with the band (``item@window``), ``unidentified_items`` and, with
    ``identified``, the same table of the rows not flagged ``unidentified`` (``identified``).

    Why both: a flagged item's region is no confidence statement (no bounded region holds
    a weakly identified item's truth 95 % of the time), and ``experiments/calibration.py``
    counts only the identified; every row counts here."""
    lo, hi = band
    table: dict = {}
    for r in rows:
        table.setdefault(r["item"], {}).setdefault(window_label(r), []).append(bool(r["covered"]))
    per_item = {}
    for item, by in table.items():
        per_item[item] = {}
        for w, v in by.items():
            k, n = int(sum(v)), len(v)
            a, b = wilson_interval(k, n)
            per_item[item][w] = {"coverage": k / n, "n": n, "interval": [a, b],
                                 "within": lo <= k / n <= hi, "consistent": a <= hi and b >= lo}
    by_window: dict = {}
    for r in rows:
        by_window.setdefault(window_label(r), []).append(bool(r["covered"]))
    cells = [(f"{item}@{w}", c) for item, by in per_item.items() for w, c in by.items()]
    return {"per_item": per_item, "per_window": {w: float(np.mean(v)) for w, v in by_window.items()},
            "overall": float(np.mean([r["covered"] for r in rows])) if rows else float("nan"),
            "worst_cell": min((c["coverage"] for _, c in cells), default=float("nan")),
            "cells_within": float(np.mean([c["within"] for _, c in cells])) if cells else float("nan"),
            "cells_consistent": float(np.mean([c["consistent"] for _, c in cells])) if cells else float("nan"),
            "cells_within_expected": float(np.mean([chance_within(c["n"], band) for _, c in cells]))
            if cells else float("nan"),
            "all_within_probability": float(np.prod([chance_within(c["n"], band) for _, c in cells])),
            "inconsistent": [name for name, c in cells if not c["consistent"]],
            "unidentified_items": sum(bool(r.get("unidentified")) for r in rows),
            **({"identified": coverage_table([r for r in rows if not r.get("unidentified")], band, identified=False)}
               if identified else {})}

"""Comparing fitted geometry with ground truth (synthetic data, tests, experiments).

Planes and lines have no preferred sign, so directions are compared as lines (the angle
between ``a`` and ``+-b``), plane offsets after aligning the normals, and a line's
``point`` by its distance from the true line.
"""

from __future__ import annotations

import numpy as np

DIRECTION_KEYS = ("normal", "direction", "axis", "body_normal")


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / max(np.linalg.norm(v), 1e-300)


def line_angle_deg(a, b) -> float:
    """Angle between the lines along ``a`` and ``b`` in degrees, in [0, 90]."""
    c = abs(float(_unit(a) @ _unit(b)))
    return float(np.degrees(np.arccos(min(c, 1.0))))


def geometry_errors(truth: dict, fitted: dict) -> dict[str, float]:
    """Per-key error: degrees for directions, metres for everything else."""
    out = {}
    for key, true in truth.items():
        got = np.asarray(fitted[key], dtype=float)
        true = np.asarray(true, dtype=float)
        if key in DIRECTION_KEYS:
            out[key] = line_angle_deg(got, true)
        elif key == "offset":  # plane n . x = d: flip d with the normal
            sign = np.sign(_unit(fitted["normal"]) @ _unit(truth["normal"])) or 1.0
            out[key] = abs(sign * float(got) - float(true))
        elif key == "point" and "direction" in truth:  # distance of the fitted point from the true line
            d = _unit(truth["direction"])
            rel = got - true
            out[key] = float(np.linalg.norm(rel - (rel @ d) * d))
        else:
            out[key] = float(np.linalg.norm(got - true))
    return out


def summarize_errors(truth: dict, fitted: dict) -> dict[str, float]:
    """``{"angle_deg": worst direction error, "distance_m": worst point/offset error}``."""
    errs = geometry_errors(truth, fitted)
    angles = [v for k, v in errs.items() if k in DIRECTION_KEYS]
    dists = [v for k, v in errs.items() if k not in DIRECTION_KEYS]
    return {"angle_deg": max(angles, default=0.0), "distance_m": max(dists, default=0.0)}

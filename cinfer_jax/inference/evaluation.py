"""Comparing fitted geometry with ground truth (synthetic data, tests, experiments).

Each entry is scored by its model-declared type (:mod:`cinfer_jax.models.geometry_types`):
directions as lines in degrees (the angle between ``a`` and ``+-b``), points and lengths
in metres (a line's point by its distance from the true line, a plane offset after
aligning the normals), pitches as relative errors.
"""

from __future__ import annotations

from typing import Mapping

from cinfer_jax.models.base import ConstraintModel, get_model, list_models
from cinfer_jax.models.geometry_types import Quantity, line_angle_deg  # noqa: F401  (re-exported)

UNIT_NAMES = {"deg": "angle_deg", "m": "distance_m", "ratio": "relative"}


def geometry_types(truth: Mapping, model: str | ConstraintModel | None = None) -> dict[str, Quantity]:
    """The types of the entries of ``truth``: the model's, or, with no model given, those
    of the first registered model whose geometry has exactly these keys (plain
    quantities if none has)."""
    if model is not None:
        return dict(get_model(model).geometry_types)
    keys = set(truth)
    for name in list_models():
        types = get_model(name).geometry_types
        if set(types) == keys and get_model(name).geometry_spec is not None:
            return dict(types)
    return {k: Quantity() for k in truth}


def error_units(model: str | ConstraintModel) -> dict[str, str]:
    """``{key: unit}`` of a model's geometry errors: ``"deg"``, ``"m"`` or ``"ratio"``."""
    return {k: t.unit for k, t in get_model(model).geometry_types.items()}


def geometry_errors(truth: Mapping, fitted: Mapping, model: str | ConstraintModel | None = None) -> dict[str, float]:
    """Per-key error, by type: degrees for directions, metres for points and lengths,
    a ratio for pitches."""
    types = geometry_types(truth, model)
    return {key: types[key].error(key, truth, fitted) for key in truth}


def summarize_errors(truth: Mapping, fitted: Mapping, model: str | ConstraintModel | None = None) -> dict[str, float]:
    """``{"angle_deg": worst direction error, "distance_m": worst point/length error}``,
    plus ``"relative"`` (worst pitch error) where the geometry has one."""
    types = geometry_types(truth, model)
    errs = geometry_errors(truth, fitted, model)
    out = {"angle_deg": 0.0, "distance_m": 0.0}
    for key, err in errs.items():
        name = UNIT_NAMES.get(types[key].unit, "other")
        out[name] = max(out.get(name, 0.0), err)
    return out

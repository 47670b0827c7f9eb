"""Constraint models: the registry and the paper's eight built-in models (one per file).

``get_model(name)`` looks one up, ``list_models()`` lists them, ``register_model`` adds one.
"""

from cinfer_jax.models.base import (
    ConstraintModel, DataStats, Param, UnknownModelError, get_model, list_models, register_model, unregister_model)

# Importing each module registers its model, in the paper's table order.
from cinfer_jax.models import (  # noqa: E402,F401  (imported for registration)
    point_on_plane, point_on_line, planar, planar_relaxed, prismatic, prismatic_relaxed, axial, axial_relaxed)

BUILTIN_MODELS = tuple(list_models())

__all__ = ["ConstraintModel", "DataStats", "Param", "UnknownModelError", "get_model", "list_models",
           "register_model", "unregister_model", "BUILTIN_MODELS"]

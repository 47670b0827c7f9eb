"""Layer 4, constraint models: the registry and the built-in models (one complete file each).

``get_model(name)`` looks one up, ``list_models()`` lists them, ``register_model`` adds one
(see :mod:`cinfer_jax.models.base`), ``import_models`` imports user modules that register
more.  The geometry types are in :mod:`cinfer_jax.models.geometry_types`, the samplers'
building blocks in :mod:`cinfer_jax.models.sampling`; :func:`cinfer_jax.testing.check_model`
checks a model.
"""

import importlib
import pkgutil

from cinfer_jax.models import sampling  # noqa: F401

# Parameterisations shared by models (planes, lines and axes as the paper writes them).
from cinfer_jax.models._common import (  # noqa: F401
    CONTACT_BODY, CONTACT_GEOMETRY, LINE_GEOMETRY, LINE_OFFSET, LINE_ROTVEC, NORMAL_ROTVEC, PLANE_GEOMETRY,
    PLANE_OFFSET, across_to_axis, body_vector, line_params, plane_params, true_line, true_plane)
from cinfer_jax.models.base import (
    ConstraintModel, DataStats, ModelDefinitionError, Param, UnknownModelError, default_candidates, direction_starts,
    get_model,
    import_models, list_models, random_direction, register_model, row_scaling, unregister_model)
from cinfer_jax.models.geometry_types import Direction, Length, Pitch, PlaneOffset, Point, Quantity, Radius, Scalar

# Every module of this package is imported, and each model file registers its model: a
# new built-in is a new file, listed nowhere (the support modules import as no-ops).
for _module in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
    if not _module.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_module.name}")

# The paper's eight (Table I order; ``paper_row``): its studies' candidates.  Selection's
# default candidates are the models registered with ``default_candidate=True``, read when
# a selection runs (:func:`default_candidates`), so a user's model can join them.
PAPER_MODELS = tuple(name for name in list_models() if get_model(name).paper_row is not None)

__all__ = ["ConstraintModel", "DataStats", "Param", "UnknownModelError", "get_model", "list_models",
           "register_model", "unregister_model", "import_models", "default_candidates", "direction_starts",
           "random_direction", "row_scaling", "PAPER_MODELS", "sampling",
           "Quantity", "Direction", "Point", "Length", "Radius", "PlaneOffset", "Pitch", "Scalar",
           "CONTACT_BODY", "CONTACT_GEOMETRY", "LINE_GEOMETRY", "LINE_OFFSET", "LINE_ROTVEC", "NORMAL_ROTVEC",
           "PLANE_GEOMETRY", "PLANE_OFFSET", "across_to_axis", "body_vector", "line_params", "plane_params", "true_line", "true_plane"]

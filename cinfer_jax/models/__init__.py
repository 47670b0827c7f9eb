"""Constraint models: the registry and the built-in models (one complete file each).

``get_model(name)`` looks one up, ``list_models()`` lists them, ``register_model`` adds one
(see :mod:`cinfer_jax.models.base`), ``import_models`` imports user modules that register
more.  The geometry types are in :mod:`cinfer_jax.models.geometry_types`, the samplers'
building blocks in :mod:`cinfer_jax.models.sampling`; :func:`cinfer_jax.testing.check_model`
checks a model.
"""

from cinfer_jax.models.base import (
    ConstraintModel, DataStats, Param, UnknownModelError, default_candidates, direction_starts, get_model,
    import_models, list_models, random_direction, register_model, row_scaling, unregister_model)
from cinfer_jax.models.geometry_types import Direction, Length, PlaneOffset, Pitch, Point, Quantity, Radius, Scalar
from cinfer_jax.models import sampling  # noqa: F401
# Parameterisations shared by models (planes, lines and axes as the paper writes them).
from cinfer_jax.models._common import (  # noqa: F401
    CONTACT_BODY, CONTACT_GEOMETRY, LINE_GEOMETRY, LINE_OFFSET, LINE_ROTVEC, NORMAL_ROTVEC, PLANE_GEOMETRY,
    PLANE_OFFSET, body_vector, line_params, plane_params, true_line, true_plane)

# Importing each module registers its model: the paper's eight in its table order, then ours.
from cinfer_jax.models import (  # noqa: E402,F401  (imported for registration)
    point_on_plane, point_on_line, planar, planar_relaxed, prismatic, prismatic_relaxed, axial, axial_relaxed,
    ball_joint, screw, cylindrical)

# The default candidates of selection and the paper's studies: the paper's eight (the
# models registered with default_candidate=True); the others are opt-in via ``models=``.
BUILTIN_MODELS = default_candidates()
PAPER_MODELS = BUILTIN_MODELS

__all__ = ["ConstraintModel", "DataStats", "Param", "UnknownModelError", "get_model", "list_models",
           "register_model", "unregister_model", "import_models", "default_candidates", "direction_starts",
           "random_direction", "row_scaling", "BUILTIN_MODELS", "PAPER_MODELS", "sampling",
           "Quantity", "Direction", "Point", "Length", "Radius", "PlaneOffset", "Pitch", "Scalar",
           "CONTACT_BODY", "CONTACT_GEOMETRY", "LINE_GEOMETRY", "LINE_OFFSET", "LINE_ROTVEC", "NORMAL_ROTVEC",
           "PLANE_GEOMETRY", "PLANE_OFFSET", "body_vector", "line_params", "plane_params", "true_line", "true_plane"]

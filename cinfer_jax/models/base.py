"""What a constraint model is, and the registry that makes a new one usable everywhere.

A model author writes three things:

1. ``phi(r, q, alpha) -> (k,)``: the constraint equations for **one sample**, a pure JAX
   function of the body position ``r`` (3,), the world-from-body scalar-first quaternion
   ``q`` (4,) and a dict of parameters ``alpha``.  ``phi == 0`` on the constraint.
2. The parameters, as a dict of :class:`Param` that says each one's shape, how its
   parameter constraint is kept (unit length, orthogonal to another parameter) and how
   random initial guesses are drawn.
3. A friction rule from :mod:`cinfer_jax.friction` (or one of their own).

and registers them with :func:`register_model`.  Jacobians (``jax.jacfwd``), the wrench
objective, IRLS, batched restarts, selection and the sweeps then work unchanged.

Parameter constraints are kept by **retraction**, not by penalties: before ``phi`` is
called, :meth:`ConstraintModel.constrain` normalises unit vectors and Gram-Schmidts
``t`` against ``s`` where the paper asks ``s^T t = 0``.  The optimiser therefore runs
unconstrained, the paper's ``Phi_p`` equations hold exactly, and (as they do not involve
``(r, q)``) they contribute no Lagrange multiplier to the per-sample wrench problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

import jax
import jax.numpy as jnp

from cinfer_jax.batch import DataStats
from cinfer_jax.geometry import rotvec_xy_from_direction, safe_normalize

Alpha = dict  # str -> jnp.ndarray; a pytree the optimisers work on directly


# DataStats lives with the sample batches it summarises (one batch module).


@dataclass(frozen=True)
class Param:
    """One named model parameter.

    shape: array shape, ``()`` for a scalar.
    unit: keep the vector at unit length (retraction by normalisation).
    orthogonal_to: name of an earlier parameter this one is kept orthogonal to
        (Gram-Schmidt, before normalisation).
    init: how random initial guesses are drawn when the model gives no ``init``:
        ``"direction"`` (uniform unit vector), ``"rotvec_xy"`` (exponential coordinates of
        a uniformly random plane normal / line direction), ``"position"`` (near the data
        centroid), ``"body_vector"`` (a random body-frame offset of the data's size),
        ``"length"`` (a positive length of the data's size), ``"scalar"`` (standard normal).
    doc: what it is, for docstrings and the CLI.
    """

    shape: tuple[int, ...] = ()
    unit: bool = False
    orthogonal_to: str | None = None
    init: str = "scalar"
    doc: str = ""

    @property
    def size(self) -> int:
        return int(math.prod(self.shape))


FrictionRule = Callable[..., tuple]
GeometryFn = Callable[[Alpha], Mapping[str, jnp.ndarray]]
InitFn = Callable[[jax.Array, DataStats], Alpha]
GuessFn = Callable[[DataStats], Alpha]


@dataclass(frozen=True, eq=False)
class ConstraintModel:
    """A registered constraint model.  Instances are compared and hashed by identity, so
    one model is one key of every compiled-program cache."""

    name: str
    phi: Callable[[jnp.ndarray, jnp.ndarray, Alpha], jnp.ndarray]
    params: Mapping[str, Param]
    dof: int
    friction: FrictionRule
    geometry: GeometryFn
    paper_param_count: int | None = None
    init: InitFn | None = None
    guess: GuessFn | None = None
    description: str = ""
    angular_rows: tuple[int, ...] = ()
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    # -- parameters ---------------------------------------------------------------------
    def constrain(self, alpha: Alpha) -> Alpha:
        """Retract raw parameters onto their constraints (unit length, orthogonality)."""
        out = {}
        for name, spec in self.params.items():
            x = jnp.asarray(alpha[name])
            if spec.orthogonal_to is not None:
                other = safe_normalize(out[spec.orthogonal_to])
                x = x - (x @ other) * other
            if spec.unit:
                x = safe_normalize(x)
            out[name] = x
        return out

    @property
    def num_params(self) -> int:
        """Free scalars the optimiser sees (raw parameterisation)."""
        return sum(p.size for p in self.params.values())

    @property
    def num_effective_params(self) -> int:
        """Scalars left after the parameter constraints (each unit or orthogonality
        condition removes one)."""
        removed = sum(int(p.unit) + int(p.orthogonal_to is not None) for p in self.params.values())
        return self.num_params - removed

    @property
    def num_equations(self) -> int:
        """k, the length of ``phi``."""
        if "k" not in self._cache:
            alpha = {n: jnp.zeros(p.shape) for n, p in self.params.items()}
            out = jax.eval_shape(self.phi, jnp.zeros(3), jnp.array([1.0, 0.0, 0.0, 0.0]), alpha)
            if len(out.shape) != 1:
                raise TypeError(f"model {self.name!r}: phi must return a vector (k,), got shape {out.shape}")
            self._cache["k"] = int(out.shape[0])
        return self._cache["k"]

    @property
    def min_samples(self) -> int:
        """Fewest samples whose kinematic equations can determine the parameters."""
        return max(3, math.ceil(self.num_effective_params / self.num_equations))

    def zeros(self) -> Alpha:
        return {n: jnp.zeros(p.shape) for n, p in self.params.items()}

    # -- initial guesses ----------------------------------------------------------------
    def random_init(self, key: jax.Array, stats: DataStats) -> Alpha:
        """A random initial guess: the model's own ``init`` or the spec-driven default."""
        if self.init is not None:
            return self.init(key, stats)
        return default_init(self.params, key, stats)


def default_init(params: Mapping[str, Param], key: jax.Array, stats: DataStats) -> Alpha:
    """Initial guesses drawn from each parameter's ``init`` family (see :class:`Param`)."""
    keys = jax.random.split(key, max(len(params), 1))
    out = {}
    for k, (name, spec) in zip(keys, params.items()):
        z = jax.random.normal(k, spec.shape or (1,))
        if spec.init == "direction":
            x = safe_normalize(z)
        elif spec.init == "rotvec_xy":
            x = rotvec_xy_from_direction(jax.random.normal(k, (3,)))
        elif spec.init == "position":
            x = stats.centroid + 0.5 * stats.scale * z
        elif spec.init == "body_vector":
            x = stats.scale * z
        elif spec.init == "length":
            x = stats.scale * (1.0 + 0.2 * jnp.abs(z))
        elif spec.init == "scalar":
            x = z
        else:
            raise ValueError(f"unknown Param.init {spec.init!r} for parameter {name!r}")
        out[name] = x.reshape(spec.shape)
    return out


_REGISTRY: dict[str, ConstraintModel] = {}


def register_model(
    name: str,
    *,
    params: Mapping[str, Param],
    dof: int,
    friction: FrictionRule,
    geometry: GeometryFn,
    paper_param_count: int | None = None,
    init: InitFn | None = None,
    guess: GuessFn | None = None,
    description: str = "",
    angular_rows: tuple[int, ...] = (),
    overwrite: bool = False,
):
    """Decorator: register ``phi(r, q, alpha)`` as constraint model ``name``.

    ``angular_rows``: indices of the equations of ``phi`` that are dimensionless (a unit
    vector's component, ~ an angle in radians) rather than lengths; the objective scales
    them by an angle, not a length (see :mod:`cinfer_jax.objectives`).

    Returns the :class:`ConstraintModel`, so the decorated name is the model object::

        @register_model("ball_joint", params={...}, dof=3, friction=friction.spinning,
                        geometry=lambda a: {"center": a["center"]})
        def ball_joint(r, q, alpha):
            return r + rotation_matrix(q) @ alpha["contact_body"] - alpha["center"]
    """
    if not name.isidentifier():
        raise ValueError(f"model name must be an identifier, got {name!r}")
    names = list(params)
    for i, (pname, spec) in enumerate(params.items()):
        if spec.orthogonal_to is not None and spec.orthogonal_to not in names[:i]:
            raise ValueError(f"{name}.{pname}: orthogonal_to={spec.orthogonal_to!r} must name an earlier parameter")

    def decorator(phi):
        if name in _REGISTRY and not overwrite:
            raise ValueError(f"a model named {name!r} is already registered (pass overwrite=True to replace it)")
        model = ConstraintModel(
            name=name,
            phi=phi,
            params=dict(params),
            dof=dof,
            friction=friction,
            geometry=geometry,
            paper_param_count=paper_param_count,
            init=init,
            guess=guess,
            description=description or (phi.__doc__ or "").strip().split("\n")[0],
            angular_rows=tuple(int(i) for i in angular_rows),
        )
        _REGISTRY[name] = model
        return model

    return decorator


def get_model(model: str | ConstraintModel) -> ConstraintModel:
    """Look a model up by name (or pass a model through).  Unknown names are a clear error."""
    if isinstance(model, ConstraintModel):
        return model
    try:
        return _REGISTRY[model]
    except (KeyError, TypeError):
        raise UnknownModelError(f"unknown model {model!r}; known models: {', '.join(list_models())}") from None


def list_models() -> list[str]:
    """Names of all registered models, built-in first, in registration order."""
    return list(_REGISTRY)


def unregister_model(name: str) -> None:
    """Remove a model from the registry (tests and notebooks that redefine models)."""
    _REGISTRY.pop(name, None)


class UnknownModelError(ValueError):
    """Raised for a model name that is not registered."""

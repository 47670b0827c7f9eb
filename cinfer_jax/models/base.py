"""What a constraint model is, and the registry that makes a new one usable everywhere.

A model is one file.  Its author writes

1. ``phi(r, q, alpha) -> (k,)``: the constraint equations for **one sample**, a pure JAX
   function of the body position ``r`` (3,), the world-from-body scalar-first quaternion
   ``q`` (4,) and a dict of parameters ``alpha``.  ``phi == 0`` on the constraint.
   Best loop-free, like the friction law: the programs trace both with jit dispatch
   off (:func:`cinfer_jax.jit.programs.inline_calls`), where a ``lax.scan`` or a static
   ``fori_loop`` is unrolled (the same values, a bigger program).
2. The parameters, as a dict of :class:`Param` that says each one's shape, how its
   parameter constraint is kept (unit length, orthogonal to another parameter), whether
   it is a length, and how random initial guesses are drawn.
3. A friction law, a :class:`cinfer_jax.core.friction.Friction` that both removes friction
   for fitting and synthesises it for the generator.
4. The geometry, typed (:mod:`cinfer_jax.models.geometry_types`: ``Direction``,
   ``Point``, ``Length``, ...), so evaluation and plotting know what each entry is.
5. A synthetic trajectory sampler (helpers in :mod:`cinfer_jax.models.sampling`), and
   optionally a ``continuation``: how the constraint starts where another ended, for the
   generator's contiguous composites (:mod:`cinfer_jax.synthetic.composite`).

and registers them with :func:`register_model`.  ``dof`` is ``6 - k`` unless given;
which rows of ``phi`` are angles rather than lengths is found by scaling the world
(unless given, and checked by :func:`cinfer_jax.testing.check_model`).  Jacobians
(``jax.jacfwd``), the wrench objective, IRLS, batched restarts, selection, synthetic
data, the sweeps, evaluation, plotting, the Hydra configs and the CLI then work
unchanged.

Parameter constraints are kept by **retraction**, not by penalties: before ``phi`` is
called, :meth:`ConstraintModel.constrain` normalises unit vectors and Gram-Schmidts
``t`` against ``s`` where the paper asks ``s^T t = 0``.  The optimiser therefore runs
unconstrained, the paper's ``Phi_p`` equations hold exactly, and (as they do not involve
``(r, q)``) they contribute no Lagrange multiplier to the per-sample wrench problem.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.friction import Friction, as_friction
from cinfer_jax.core.geometry import rotvec_xy_from_direction, safe_normalize
from cinfer_jax.data.batch import DataStats
from cinfer_jax.models.geometry_types import Quantity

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
    length: whether the parameter is a length (scales with the world; metres, or metres
        per radian); default: ``init`` is ``"position"``, ``"body_vector"`` or ``"length"``.
    doc: what it is, for docstrings and the CLI.
    gauge: how many of its free scalars are a gauge, i.e. changing them changes no
        prediction because another parameter absorbs it (not counted in
        :attr:`ConstraintModel.num_effective_params`; e.g. the screw's reference vector).
    """

    shape: tuple[int, ...] = ()
    unit: bool = False
    orthogonal_to: str | None = None
    init: str = "scalar"
    doc: str = ""
    length: bool | None = None
    gauge: int = 0  # scalars of it the data cannot determine (another parameter absorbs them)

    @property
    def size(self) -> int:
        return int(math.prod(self.shape))

    @property
    def is_length(self) -> bool:
        return self.length if self.length is not None else self.init in ("position", "body_vector", "length")


FrictionRule = Callable[..., tuple]
GeometryFn = Callable[[Alpha], Mapping[str, jnp.ndarray]]
InitFn = Callable[[jax.Array, DataStats], Alpha]
# One data-driven start, or a tuple of them (restarts 0, 1, ...: cinfer_jax.fitting.starts)
GuessFn = Callable[[DataStats], Alpha | tuple[Alpha, ...]]
SamplerFn = Callable  # (rng, t, cfg) -> (position (N, 3), quat (N, 4), params)
# (previous, rng, t, cfg) -> (position, quat, params) like a sampler, starting at the pose
# where ``previous = (model name, position (3,), quat (4,), params)`` ended
ContinuationFn = Callable


@dataclass(frozen=True, eq=False)
class ConstraintModel:
    """A registered constraint model: everything the library knows about it.  Instances
    are compared and hashed by identity, so one model is one key of every
    compiled-program cache.

    ``geometry(alpha)`` gives the plain arrays; ``geometry_types`` what each entry is.
    ``default_candidate``: selected among by default (the paper's eight);
    ``independent_reference``: the fit-versus-samples sweep scores it on an independent
    recording (its fits need much of a demonstration, paper Section VIII-B).
    """

    name: str
    phi: Callable[[jnp.ndarray, jnp.ndarray, Alpha], jnp.ndarray]
    params: Mapping[str, Param]
    friction: Friction
    geometry: GeometryFn
    geometry_spec: Mapping[str, Quantity] | None = None
    declared_dof: int | None = None
    paper_param_count: int | None = None
    paper_row: int | None = None
    init: InitFn | None = None
    guess: GuessFn | None = None
    sampler: SamplerFn | None = None
    continuation: ContinuationFn | None = None
    description: str = ""
    declared_angular_rows: tuple[int, ...] | None = None
    default_candidate: bool = False
    independent_reference: bool = False
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def program_key(self) -> str | None:
        """The model's name and the hash of the file that defines ``phi``: compiled
        programs persisted across processes are keyed by it (:mod:`cinfer_jax.jit.programs`),
        so editing a model's file recompiles it.  ``None`` (the program stays in memory)
        when the source cannot be read, e.g. a model defined in a notebook."""
        if "program_key" not in self._cache:
            try:
                path = inspect.getsourcefile(self.phi)
                source = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16] if path else None
            except (TypeError, OSError):
                source = None
            self._cache["program_key"] = None if source is None else f"model:{self.name}:{source}"
        return self._cache["program_key"]

    # -- the constraint ---------------------------------------------------------------
    @property
    def uses_turned(self) -> bool:
        """Whether ``phi`` takes a fourth argument ``turned`` (3,): the world-frame
        rotation accumulated since the recording's first sample (``integral omega dt``,
        :attr:`cinfer_jax.data.batch.SampleBatch.turned`).  A pose tells an angle only modulo
        a turn; a model whose equation needs the whole angle (a screw's helix) reads the
        turn count from it."""
        if "turned" not in self._cache:
            try:
                params = list(inspect.signature(self.phi).parameters.values())
            except (TypeError, ValueError):
                params = []
            self._cache["turned"] = len(params) >= 4 and params[3].kind in (
                inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.POSITIONAL_ONLY)
        return self._cache["turned"]

    def phi_at(self, r, q, alpha, turned=None):
        """``phi(r, q, alpha)``, with the sample's accumulated rotation for a model that
        reads it (:attr:`uses_turned`; ``None``: the angle within a half turn)."""
        if turned is not None and self.uses_turned:
            return self.phi(r, q, alpha, turned)
        return self.phi(r, q, alpha)

    # -- derived facts ------------------------------------------------------------------
    @property
    def dof(self) -> int:
        """Degrees of freedom: as declared, else ``6 - k``."""
        return self.declared_dof if self.declared_dof is not None else 6 - self.num_equations

    @property
    def angular_rows(self) -> tuple[int, ...]:
        """Rows of ``phi`` that are dimensionless (~ radians): as declared, else the rows
        that do not scale when the world is scaled (:func:`row_scaling`)."""
        if self.declared_angular_rows is not None:
            return self.declared_angular_rows
        if "angular" not in self._cache:
            self._cache["angular"] = tuple(i for i, kind in enumerate(row_scaling(self)) if kind == "angle")
        return self._cache["angular"]

    @property
    def geometry_types(self) -> Mapping[str, Quantity]:
        """``{key: type}`` of the geometry (untyped geometry functions: plain quantities)."""
        if self.geometry_spec is not None:
            return self.geometry_spec
        if "geometry_types" not in self._cache:
            keys = jax.eval_shape(self.geometry, self.zeros())
            self._cache["geometry_types"] = {k: Quantity() for k in keys}
        return self._cache["geometry_types"]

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
        removed = sum(int(p.unit) + int(p.orthogonal_to is not None) + p.gauge for p in self.params.values())
        return self.num_params - removed

    @property
    def tangent_dim(self) -> int:
        """Dimension of the parameter manifold: the free scalars left after the unit and
        orthogonality conditions, gauges *included*.  The covariance's tangent basis has
        this many directions (:func:`cinfer_jax.fitting.uncertainty.laplace`); a gauge is one
        of them that the data leave undetermined, not a direction removed.  Truncating the
        basis to :attr:`num_effective_params` instead dropped an arbitrary mixture of equally
        valid tangent directions (their singular values are all 1), so the screw's axis and
        point got a direction of near-zero variance their errors did not have."""
        return self.num_params - sum(int(p.unit) + int(p.orthogonal_to is not None) for p in self.params.values())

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


def random_direction(key: jax.Array) -> jnp.ndarray:
    """A uniformly random unit vector."""
    return safe_normalize(jax.random.normal(key, (3,)))


def direction_starts(build: Callable[[DataStats, jnp.ndarray], Alpha], guess: Callable[[DataStats], jnp.ndarray]) -> dict:
    """``{"guess", "init"}`` for a model whose start is built from one direction:
    ``guess(stats) = build(stats, guess(stats))``, ``init(key, stats) = build(stats,
    random_direction(key))``.  Pass as ``register_model(..., **direction_starts(...))``."""
    return {"guess": lambda stats: build(stats, guess(stats)),
            "init": lambda key, stats: build(stats, random_direction(key))}


def row_scaling(model: ConstraintModel, draws: int = 6, seed: int = 0) -> list[str]:
    """Per row of ``phi``: ``"length"`` if it doubles when the world is scaled by 2 about
    the origin (positions and length parameters doubled, orientations kept), ``"angle"``
    if it stays, ``"mixed"`` otherwise (a row mixing both, or a length parameter not
    marked ``Param(length=True)``).  Random configurations, off the constraint."""
    rng = np.random.default_rng(seed)
    r = rng.normal(scale=0.3, size=(draws, 3))
    q = rng.normal(size=(draws, 4))
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    raw = {n: rng.normal(scale=0.2 if p.is_length else 1.0, size=(draws, *p.shape)) for n, p in model.params.items()}
    lengths = {n: 2.0 if p.is_length else 1.0 for n, p in model.params.items()}

    def both(r, q, raw):
        alpha = model.constrain(raw)
        big = {n: lengths[n] * v for n, v in alpha.items()}
        return model.phi(r, q, alpha), model.phi(2.0 * r, q, big)

    # One small program, compiled ahead of time and run on these concrete inputs, so
    # it evaluates now even when asked for inside a trace (eager per-operation dispatch
    # compiled many tiny programs per model; figures: benchmarks/README.md,
    # cinfer_jax.models.base), also inside a function traced with jit
    # dispatch off (cinfer_jax.jit.programs.inline_calls).
    with jax.disable_jit(False):
        compiled = jax.jit(jax.vmap(both)).lower(r, q, raw).compile()
        phi1, phi2 = (np.asarray(x) for x in compiled(r, q, raw))
    ratios = np.where(np.abs(phi1) > 1e-6, phi2 / np.where(np.abs(phi1) > 1e-6, phi1, 1.0), np.nan)
    out = []
    for col in ratios.T:
        col = col[np.isfinite(col)]
        if col.size and np.allclose(col, 2.0, rtol=1e-6, atol=1e-9):
            out.append("length")
        elif col.size and np.allclose(col, 1.0, rtol=1e-6, atol=1e-9):
            out.append("angle")
        else:
            out.append("mixed")
    return out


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


INIT_FAMILIES = ("direction", "rotvec_xy", "position", "body_vector", "length", "scalar")


class ModelDefinitionError(TypeError, ValueError):
    """A model definition that breaks the contract of :func:`register_model`, found when
    the model is defined (not when it is first fitted); one line naming what is wrong."""


def _check_definition(name: str, params, friction, geometry, hooks: dict) -> None:
    """The parts of the contract :func:`register_model` can check before ``phi``:
    parameters are :class:`Param` s with a known ``init`` family, the friction law is a
    :class:`~cinfer_jax.core.friction.Friction` or a rule function, each geometry entry is
    a type and reads a parameter that exists, the hooks are callables."""
    if not isinstance(params, Mapping):
        raise ModelDefinitionError(f"model {name!r}: params must be a {{name: Param}} dict, got {params!r}")
    for pname, spec in params.items():
        if not isinstance(spec, Param):
            raise ModelDefinitionError(f"model {name!r}: params[{pname!r}] must be a Param, got {spec!r}")
        if spec.init not in INIT_FAMILIES:
            raise ModelDefinitionError(f"model {name!r}: params[{pname!r}].init {spec.init!r} is none of "
                                       f"{', '.join(INIT_FAMILIES)}")
    if not (isinstance(friction, Friction) or callable(friction)):
        raise ModelDefinitionError(f"model {name!r}: friction must be a Friction (e.g. cinfer_jax.friction."
                                   f"point_contact) or a rule function, got {friction!r}")
    if not callable(geometry):
        if not isinstance(geometry, Mapping):
            raise ModelDefinitionError(f"model {name!r}: geometry must be {{key: type}} or a function, got {geometry!r}")
        for key, kind in geometry.items():
            if isinstance(kind, Quantity) and not callable(kind.source) and (kind.source or key) not in params:
                raise ModelDefinitionError(f"model {name!r}: geometry[{key!r}] reads parameter "
                                           f"{kind.source or key!r}, which params does not define")
    for hook, fn in hooks.items():
        if fn is not None and not callable(fn):
            raise ModelDefinitionError(f"model {name!r}: {hook} must be a function or None, got {fn!r}")


def _check_phi(name: str, phi) -> None:
    """``phi(r, q, alpha)`` or ``phi(r, q, alpha, turned)``: a function of three or four
    positional arguments."""
    if not callable(phi):
        raise ModelDefinitionError(f"model {name!r}: register_model decorates phi(r, q, alpha), got {phi!r}")
    try:
        positional = [p for p in inspect.signature(phi).parameters.values()
                      if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty]
    except (TypeError, ValueError):  # a builtin or a callable without a signature: fitting will tell
        return
    if len(positional) not in (3, 4):
        raise ModelDefinitionError(f"model {name!r}: phi takes (r, q, alpha) or (r, q, alpha, turned), "
                                   f"not ({', '.join(p.name for p in positional)})")


def register_model(
    name: str,
    *,
    params: Mapping[str, Param],
    friction,
    geometry: Mapping[str, Quantity] | GeometryFn,
    dof: int | None = None,
    sampler: SamplerFn | None = None,
    continuation: ContinuationFn | None = None,
    paper_param_count: int | None = None,
    paper_row: int | None = None,
    init: InitFn | None = None,
    guess: GuessFn | None = None,
    description: str = "",
    angular_rows: tuple[int, ...] | None = None,
    default_candidate: bool = False,
    independent_reference: bool = False,
    overwrite: bool = False,
):
    """Decorator: register ``phi(r, q, alpha)`` as constraint model ``name``.

    ``friction``: a :class:`~cinfer_jax.core.friction.Friction` (or a plain rule function,
    whose synthetic data are then frictionless).  ``geometry``: ``{key: type}`` with the
    types of :mod:`cinfer_jax.models.geometry_types` (or a function ``alpha -> dict``,
    untyped: every entry scored as a point).  ``sampler(rng, t, cfg) -> (position, quat,
    params)``: smooth motions on the constraint for :mod:`cinfer_jax.synthetic.generator`.
    ``continuation(previous, rng, t, cfg)``: the same, starting where ``previous`` ``(model,
    position, quat, params)`` ended, its geometry continuing that piece's (a contiguous
    composite; ``None``: the model can only come first).
    ``dof``: default ``6 - k``.  ``angular_rows``: indices of the dimensionless rows of
    ``phi`` (default: found by scaling the world, :func:`row_scaling`); the objective
    scales them by an angle, not a length (see :mod:`cinfer_jax.fitting.objectives`).

    Returns the :class:`ConstraintModel`, so the decorated name is the model object::

        @register_model("ball_joint", params={"contact_body": Param((3,), init="body_vector"),
                                              "center": Param((3,), init="position")},
                        friction=friction.rotation_work, sampler=_sample,
                        geometry={"center": Point(), "contact_point_body": Point("contact_body", frame="body")})
        def ball_joint(r, q, alpha):
            return r + rotation_matrix(q) @ alpha["contact_body"] - alpha["center"]
    """
    if not name.isidentifier():
        raise ValueError(f"model name must be an identifier, got {name!r}")
    _check_definition(name, params, friction, geometry,
                      {"sampler": sampler, "continuation": continuation, "init": init, "guess": guess})
    names = list(params)
    for i, (pname, spec) in enumerate(params.items()):
        if spec.orthogonal_to is not None and spec.orthogonal_to not in names[:i]:
            raise ValueError(f"{name}.{pname}: orthogonal_to={spec.orthogonal_to!r} must name an earlier parameter")
    if callable(geometry):
        spec, geometry_fn = None, geometry
    else:
        spec = dict(geometry)
        for key, kind in spec.items():
            if not isinstance(kind, Quantity):
                raise TypeError(f"{name}: geometry[{key!r}] must be a geometry type (Direction, Point, ...), got {kind!r}")

        def geometry_fn(alpha, _spec=spec):
            return {key: kind.value(key, alpha) for key, kind in _spec.items()}

    def decorator(phi):
        _check_phi(name, phi)
        if name in _REGISTRY and not overwrite:
            raise ValueError(f"a model named {name!r} is already registered (pass overwrite=True to replace it)")
        model = ConstraintModel(
            name=name,
            phi=phi,
            params=dict(params),
            friction=as_friction(friction),
            geometry=geometry_fn,
            geometry_spec=spec,
            declared_dof=dof,
            paper_param_count=paper_param_count,
            paper_row=paper_row,
            init=init,
            guess=guess,
            sampler=sampler,
            continuation=continuation,
            description=description or " ".join((phi.__doc__ or "").strip().split("\n\n")[0].split()),
            declared_angular_rows=None if angular_rows is None else tuple(int(i) for i in angular_rows),
            default_candidate=default_candidate,
            independent_reference=independent_reference,
        )
        _REGISTRY[name] = model
        return model

    return decorator


def get_model(model: str | ConstraintModel) -> ConstraintModel:
    """Look a model up by name (or pass a model through).  Unknown names are a clear error.

    ``"module:name"`` or ``"path/to/file.py:name"`` first imports the module that
    registers ``name`` (:func:`import_models`), so a config or a command line can name a
    user's model without any code change."""
    if isinstance(model, ConstraintModel):
        return model
    if isinstance(model, str) and ":" in model and model not in _REGISTRY:
        module, _, model = model.rpartition(":")
        import_models([module])
    try:
        return _REGISTRY[model]
    except (KeyError, TypeError):
        raise UnknownModelError(f"unknown model {model!r}; known models: {', '.join(list_models())}") from None


def list_models() -> list[str]:
    """Names of all registered models: the paper's in its table's order (``paper_row``),
    then the others in registration order (the built-ins are registered alphabetically,
    as :mod:`cinfer_jax.models` discovers their files, before any of a user's)."""
    order = {name: i for i, name in enumerate(_REGISTRY)}
    return sorted(_REGISTRY, key=lambda n: (_REGISTRY[n].paper_row is None, _REGISTRY[n].paper_row or 0, order[n]))


def default_candidates() -> tuple[str, ...]:
    """Models selected among when no list is given (``default_candidate=True``: the
    paper's eight); others are opt-in through ``models=``."""
    return tuple(n for n in list_models() if _REGISTRY[n].default_candidate)


def import_models(modules) -> list[str]:
    """Import modules that register models: dotted module names or paths to ``.py``
    files (e.g. a Hydra config's ``models_from``, the CLI's ``--models-from``).  A file
    imported already in this process is not run again.  Returns the names registered.
    Raises ``FileNotFoundError`` for a missing file and whatever the module raises (it
    is then forgotten, so a corrected file can be imported again)."""
    before = set(_REGISTRY)
    for spec in modules or ():
        spec = str(spec)
        if spec.endswith(".py") or "/" in spec or Path(spec).is_file():
            path = Path(spec).expanduser().resolve()
            if not path.is_file():
                raise FileNotFoundError(f"no model module at {path}")
            mod_name = f"cinfer_user_models_{path.stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:10]}"
            if mod_name in sys.modules:
                continue
            module_spec = importlib.util.spec_from_file_location(mod_name, path)
            module = importlib.util.module_from_spec(module_spec)
            sys.modules[mod_name] = module
            try:
                module_spec.loader.exec_module(module)
            except BaseException:
                sys.modules.pop(mod_name, None)
                raise
        else:
            importlib.import_module(spec)
    return [n for n in _REGISTRY if n not in before]


def unregister_model(name: str) -> None:
    """Remove a model from the registry (tests and notebooks that redefine models)."""
    _REGISTRY.pop(name, None)


class UnknownModelError(ValueError):
    """Raised for a model name that is not registered."""

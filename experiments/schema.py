"""Structured configs of the experiment scripts, **generated from the library's dataclasses**.

Defaults live once, in ``cinfer_jax``: every library option node here (``fit``,
``fit.scales``, ``fit.solver``, ``metrics``, ``selection`` with its ``thresholds``,
``beta``, ``gamma``, ``inference``, ``population``, ``data.noise`` ...) is built by
:func:`node` from a library *default instance* (``FitConfig()``,
``SelectionStudyConfig().selection`` ...): one field per dataclass field, the instance's
value as default, a ``_target_`` naming the class.  The YAML groups in ``configs/`` hold
only what differs from those defaults, so a default changed in the library changes the
configs with no second edit.  :func:`make` turns a composed node back into the library
object (``hydra.utils.instantiate`` builds the same object; :func:`make` also turns lists
into the tuples the frozen library dataclasses use).

Hydra validates every composed config against these schemas, so a wrong type or an
unknown key fails at start-up with one line, e.g. ``windows=many`` -> "Value 'many' of
type 'str' could not be converted to Integer; full_key: windows".

:func:`register` (re)generates the schemas from the library's current defaults and stores
them in Hydra's ConfigStore; each primary config in ``configs/`` lists its schema first in
its defaults.  Only the experiment scripts import this module; the library never imports
Hydra.
"""

from __future__ import annotations

import collections.abc
import copy
import dataclasses
import enum
import inspect
import types
import typing
from dataclasses import dataclass, field, make_dataclass
from typing import Any, Dict, List, Optional

import numpy as np
from hydra.core.config_store import ConfigStore
from hydra.utils import get_class
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf

from cinfer_jax.data import io
from cinfer_jax.fitting import solvers
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.studies.paper import Population, SelectionStudyConfig, SituatedStudyConfig
from cinfer_jax.studies.sweep import SweepConfig
from cinfer_jax.synthetic.generator import SyntheticConfig

BOTH = "both"  # fit_vs_samples: fit.method=both compares the kinematic and the wrench fit
BOTH_METHODS = ("kinematic", "wrench")
CSV_OPTIONS = ("wrench_frame", "quat_order", "units", "time_offset")  # of cinfer_jax.load_csv


# -- generation ---------------------------------------------------------------------------

def target(cls) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _plain(value):
    """A library default as an OmegaConf value (enums by value, tuples as lists)."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, collections.abc.Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


_SCALARS = (bool, int, float, str)


def _omega_type(hint, value):
    """The OmegaConf type for a library field (annotation first, else the default's type)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return Optional[_omega_type(rest[0], value)] if len(rest) == 1 else Any
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return str if issubclass(hint, str) else hint
    if hint in _SCALARS:
        return hint
    if origin in (tuple, list, collections.abc.Sequence):
        items = {a for a in args if a is not Ellipsis}
        return List[items.pop() if len(items) == 1 and items <= set(_SCALARS) else Any]
    if origin in (dict, collections.abc.Mapping, typing.Mapping):
        return Dict[str, args[1] if len(args) == 2 and args[1] in _SCALARS else Any]
    if isinstance(value, _SCALARS):
        return type(value)
    if isinstance(value, (tuple, list)):
        return List[Any]
    return Any


def _hints(obj) -> dict:
    try:
        return typing.get_type_hints(obj)
    except Exception:  # noqa: BLE001  (an unresolvable annotation: type from the default)
        return {}


def _spec(name: str, hint, value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        sub = node(value)
        return name, sub, field(default_factory=sub)
    value = _plain(value)
    kind = _omega_type(hint, value)
    if isinstance(value, (list, dict)):
        return name, kind, field(default_factory=lambda v=value: copy.deepcopy(v))
    return name, kind, field(default=value)


def fields_of(obj, exclude=(), choices=(), values=None) -> list:
    """``make_dataclass`` specs of a library dataclass instance's init fields: its values
    as defaults (nested dataclasses as nested nodes).  ``choices``: fields filled by a
    config group (``Any``, no default here); ``values``: defaults to use instead."""
    hints, values = _hints(type(obj)), values or {}
    specs = []
    for f in dataclasses.fields(obj):
        if not f.init or f.name in exclude:
            continue
        if f.name in choices:
            specs.append((f.name, Any, field(default=None)))
        else:
            specs.append(_spec(f.name, hints.get(f.name), values.get(f.name, getattr(obj, f.name))))
    return specs


def node(obj, exclude=(), choices=(), values=None, name=None) -> type:
    """A structured config of a library dataclass instance, with ``_target_`` its class."""
    cls = type(obj)
    return make_dataclass(name or f"{cls.__name__}Conf",
                          [("_target_", str, field(default=target(cls)))] + fields_of(obj, exclude, choices, values))


def signature_fields(function, names) -> list:
    """Specs of some keyword parameters of a library function, its defaults as defaults."""
    params, hints = inspect.signature(function).parameters, _hints(function)
    return [_spec(n, hints.get(n), params[n].default) for n in names]


# -- composed config -> library objects ----------------------------------------------------

def _value(value):
    if isinstance(value, DictConfig):
        return make(value) if "_target_" in value else OmegaConf.to_container(value, resolve=True)
    if isinstance(value, ListConfig):
        return tuple(OmegaConf.to_container(value, resolve=True))
    return value


def build(cls, cfg: DictConfig, **kwargs):
    """``cls(...)`` from the keys of ``cfg`` that are ``cls``'s init fields (nested
    ``_target_`` nodes built too, lists as tuples); ``kwargs`` win."""
    names = [f.name for f in dataclasses.fields(cls) if f.init and f.name not in kwargs and f.name in cfg]
    return cls(**{n: _value(cfg[n]) for n in names}, **kwargs)


def make(cfg: DictConfig, **kwargs):
    """The library object of a ``_target_`` node (see :func:`build`)."""
    return build(get_class(cfg._target_), cfg, **kwargs)


# -- the experiment schemas ----------------------------------------------------------------

@dataclass
class ModelConf:
    name: str = MISSING


def fit_node(fit: FitConfig, method: str) -> type:
    """``fit``: a FitConfig node; ``fit.solver`` comes from the ``fit/solver`` group
    (``default``: the library's; ``lm``, ``bfgs``), ``fit.method`` is a string
    (``both`` too, in fit_vs_samples)."""
    return node(fit, choices=("solver",), values={"method": str(method)}, name="FitConf")


def data_node() -> type:
    """``data``: synthetic generator options (SyntheticConfig) or CSV options (load_csv)."""
    return make_dataclass("DataConf", [
        ("kind", str, field(default="synthetic")),  # synthetic | csv
        ("seed", int, field(default=0)),  # synthetic: the demonstration's seed (+ population.seed)
        ("path", Optional[str], field(default=None)),  # csv: a file (fit_one) or <path>/<model>/*.csv
        *signature_fields(io.load_csv, CSV_OPTIONS),
        *fields_of(SyntheticConfig())])


def population_node(population: Population) -> type:
    return node(population, exclude=("synthetic",), name="PopulationConf")


def selection_node(selection) -> type:
    """``selection``: thresholds, beta, gamma (candidates: ``models``, fitting: ``fit``,
    metrics: ``metrics``)."""
    return node(selection, exclude=("models", "methods", "default_method", "fit", "metrics"), name="SelectionConf")


def _sub(name: str, kind: type):
    return name, kind, field(default_factory=kind)


def schemas() -> dict:
    """The four primary schemas, from the library's defaults as they are now."""
    fit_one = make_dataclass("FitOneConf", [_sub("model", ModelConf), _sub("fit", fit_node(FitConfig(), FitConfig().method)),
                                            _sub("data", data_node())])

    def study(name, fit, method, metrics, population, *specs):
        parts = {"fit": fit_node(fit, method), "metrics": node(metrics), "data": data_node(),
                 "population": population_node(population)}
        return make_dataclass(name, [*specs, *[_sub(k, t) for k, t in parts.items()],
                                     ("figures", bool, field(default=True))])

    sweep = SweepConfig()
    fit_vs_samples = study(
        "FitVsSamplesConf", sweep.fit, BOTH if set(sweep.methods) == set(BOTH_METHODS) else sweep.methods[0],
        sweep.metric, Population(),
        _sub("model", ModelConf),
        ("models", Optional[List[str]], field(default=None)),  # several models in one process; null: [model.name]
        ("n_samples", Optional[int], field(default=None)),  # one N (a multirun job); null: all of sample_counts
        *fields_of(sweep, exclude=("methods", "fit", "metric")))

    sel_study = SelectionStudyConfig()
    sel = sel_study.selection
    model_selection = study(
        "ModelSelectionConf", sel.fit, sel.default_method, sel.metrics, sel_study.population,
        *fields_of(sel_study, exclude=("population", "selection")),
        _sub("selection", selection_node(sel)))

    situated_study = SituatedStudyConfig()
    sel = situated_study.inference.selection
    kinematic = [m for m, method in sel.methods.items() if str(method) == "kinematic"]
    situated = study(
        "SituatedConf", sel.fit, sel.default_method, sel.metrics, situated_study.population,
        ("models", List[str], field(default_factory=lambda: list(sel.models))),
        ("kinematic_models", List[str], field(default_factory=lambda: list(kinematic))),  # fitted kinematically
        *fields_of(situated_study, exclude=("population", "inference")),
        _sub("inference", node(situated_study.inference, exclude=("selection",), name="InferenceConf")),
        _sub("selection", selection_node(sel)))

    return {"fit_one_schema": fit_one, "fit_vs_samples_schema": fit_vs_samples,
            "model_selection_schema": model_selection, "situated_schema": situated}


def register() -> None:
    """Store the schemas and the ``fit/solver`` options (regenerated on every call, so
    they follow the library's defaults as they are now)."""
    cs = ConfigStore.instance()
    for name, schema in schemas().items():
        cs.store(name=name, node=schema)
    cs.store(group="fit/solver", name="default", node=node(FitConfig().solver))
    for name, solver in solvers.SOLVERS.items():
        cs.store(group="fit/solver", name=name, node=node(solver()))

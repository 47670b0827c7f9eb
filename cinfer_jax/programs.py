"""The one cache of compiled programs.

Every jitted program of the package is obtained here, keyed by the function that builds
its computation and the static values it is specialised on (a model, a config)::

    program = programs.get(fit_lanes, model, config)   # jax.jit(partial(fit_lanes, model, config))
    out = program(keys, batch)                          # data as arguments, never closed over

``jax.jit`` then keeps one executable per argument shape (padding bucket) inside that
program.  The cache is bounded (least recently used programs are dropped beyond
:data:`MAX_PROGRAMS`): each live XLA:CPU executable keeps its machine code mapped, and a
paper-size sweep once held ~200 of them until LLVM failed with "Cannot allocate memory"
(the kernel's map-count limit).  :func:`clear` drops everything, including JAX's own
caches.  With the persistent compilation cache on (the CLI turns it on), a program
needed again loads from disk instead of recompiling.

Static values must be hashable; models hash by identity, configs are frozen dataclasses.
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from typing import Callable

import jax

MAX_PROGRAMS = 48

_CACHE: "OrderedDict[tuple, Callable]" = OrderedDict()
_STATS = {"built": 0, "evicted": 0}


def get(fn: Callable, *static, **jit_options) -> Callable:
    """``jax.jit(functools.partial(fn, *static), **jit_options)``, built once per key."""
    key = (fn, static, tuple(sorted(jit_options.items())))
    program = _CACHE.get(key)
    if program is None:
        program = jax.jit(functools.partial(fn, *static), **jit_options)
        _CACHE[key] = program
        _STATS["built"] += 1
        while len(_CACHE) > MAX_PROGRAMS:
            _CACHE.popitem(last=False)
            _STATS["evicted"] += 1
    else:
        _CACHE.move_to_end(key)
    return program


def put(key: tuple, program: Callable) -> Callable:
    """Store a program built elsewhere (e.g. a ``shard_map`` wrapper) under ``key``."""
    _CACHE[key] = program
    _CACHE.move_to_end(key)
    _STATS["built"] += 1
    while len(_CACHE) > MAX_PROGRAMS:
        _CACHE.popitem(last=False)
        _STATS["evicted"] += 1
    return program


def lookup(key: tuple) -> Callable | None:
    program = _CACHE.get(key)
    if program is not None:
        _CACHE.move_to_end(key)
    return program


def clear() -> None:
    """Drop every compiled program this package and JAX hold in memory."""
    _CACHE.clear()
    jax.clear_caches()


def info() -> dict:
    """``{"live": programs held, "built": ever built, "evicted": dropped by the bound}``."""
    return {"live": len(_CACHE), **_STATS}

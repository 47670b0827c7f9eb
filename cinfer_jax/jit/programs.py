"""The one cache of compiled programs, in memory and (optionally) across processes.

Every jitted program of the package is obtained here, keyed by the function that builds
its computation and the static values it is specialised on (a model, a config)::

    program = programs.get(fit_lanes, model, config)   # jit(partial(fit_lanes, model, config))
    out = program(keys, batch)                          # data as arguments, never closed over

A program holds one compiled executable per argument signature (shapes and dtypes: a
padding bucket), compiled ahead of time on its first call.
The cache is bounded twice.  Least recently used programs are dropped beyond
:data:`MAX_PROGRAMS`.  And each XLA:CPU executable keeps every kernel's machine code in
its own mapped pages (many memory maps per fitting program; figures:
benchmarks/README.md, cinfer_jax.jit.programs), while a process may hold only
``vm.max_map_count`` maps (65,530 by default): a paper-size sweep once failed in LLVM
with "Cannot allocate memory", and a long slow test aborted inside XLA.  Dropping a
program does not unmap it (JAX's own caches still hold the executable), so before each
new executable the process's map count is read and, above :data:`MAP_BUDGET` of the
limit, everything is cleared first (:func:`clear`: this cache and JAX's); programs in
use are rebuilt on their next call, from the persistent cache when it is on.
:func:`clear` drops everything at any time.

**Compiled for what they do.**  A program that runs once per call (initial guesses, a
fit's summary and covariance, metrics: functions marked :func:`one_shot`) compiles at
XLA's backend optimisation level 0; loops (IRLS, the solvers) at the default level.

**Across processes** (:func:`enable_persistent_cache`, on by default from the first
program built, in the CLI and the Python API alike; ``CINFER_CACHE_DIR=off`` or
:func:`disable_persistent_cache` turn it off): JAX's persistent
compilation cache skips only XLA compilation; tracing and lowering (seconds per program
on CPU) would still be paid by every process.  So each traced and lowered program is
also saved with :mod:`jax.export`, keyed by the function, the static values (a model by
its name and the hash of the source file that defines it), the argument shapes and
dtypes, and the versions of jax, jaxlib and cinfer_jax (with a hash of the package's
own sources, so an edited checkout never loads a stale program).  A later process
deserialises it in milliseconds and compiles it from the XLA cache.  Stale, corrupt or
unreadable entries are ignored and rebuilt, never an error.

Static values must be hashable; models hash by identity, configs are frozen dataclasses.
"""

from __future__ import annotations

import functools
import gc
import hashlib
import logging
import os
import tempfile
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from cinfer_jax._version import __version__
from cinfer_jax.core import progress

MAX_PROGRAMS = 48
MAP_BUDGET = 0.5  # fraction of vm.max_map_count the process may map before a clear()

_CACHE: "OrderedDict[tuple, Program]" = OrderedDict()
_STATS = {"built": 0, "executables": 0, "evicted": 0, "exported": 0, "loaded": 0, "load_failed": 0, "cleared": 0}
_TRACES: dict = {}
_PERSIST = {"dir": None, "configured": False}  # configured: a caller chose (else the default at first use)
# XLA compilations (and the compilation-cache writes that follow them) run one at a
# time: a cache write serialising one executable while another thread compiled aborted
# the process (seen once in the slow tests, select's two worker threads).  Tracing
# and exporting, the Python half of a new program, stay outside the lock, so one thread
# still traces while the other compiles.
_COMPILE_LOCK = threading.RLock()  # re-entrant: a program built while building another
_NOTE = {"shown": False, "lock": threading.Lock()}  # the first-compile note, once per process
# The cache's look-up-then-update steps, from several threads (map_threads): without it
# one thread's LRU eviction could drop a key between another's look-up and move_to_end.
_CACHE_LOCK = threading.RLock()


def traced(name: str) -> None:
    """Count one trace of a program body (call it from inside the traced function: it
    runs once per trace, never when a compiled program is reused)."""
    _TRACES[name] = _TRACES.get(name, 0) + 1


def traces() -> dict:
    """``{program body name: times traced}`` in this process."""
    return dict(_TRACES)


class Program:
    """A jitted function, compiled once per argument signature (its exported form
    loaded or saved first when persistent)."""

    def __init__(self, fn: Callable, static: tuple, jit_options: dict):
        self.fn, self.static = fn, static
        self._jit_options = jit_options
        self.jitted = jax.jit(functools.partial(fn, *static), **jit_options)
        self._key = _static_key(fn, static) if not jit_options else None
        self.compiler_options = compiler_options(fn)
        self._ready: dict = {}  # signature -> compiled executable

    def __call__(self, *args):
        signature = _signature(args)
        compiled = self._ready.get(signature)
        if compiled is None:
            compiled, out = self._compile(signature, args)
            self._ready[signature] = compiled
            return out
        return compiled(*args)

    def _compile(self, signature: str, args):
        """Trace and lower (Python, outside the lock: one thread traces while another
        compiles), then compile (or load from the XLA cache) and run once, under the
        lock.  All XLA work of a first call is serial, as it was when CI last passed:
        with the cache load and the first run outside the lock (a warm select somewhat
        faster; figures: benchmarks/README.md, cinfer_jax.jit.programs) a CI slow-test
        run stopped making progress, in a worker whose other thread could be compiling,
        and never finished.  Not reproduced locally, so
        the conservative order stays."""
        directory = _PERSIST["dir"]
        # An exported program runs on one device: with several (sharded fits) the traced
        # programs stay in memory; XLA's own cache still serves the compilation.
        if directory is None or self._key is None or jax.device_count() > 1:
            lowered, save = self.jitted.lower(*args), None
        else:
            program, save = self._load_or_export(Path(directory), signature, args)
            lowered = program.lower(*args)
        with _COMPILE_LOCK:
            _guard_maps(keep=self)
            compiled = lowered.compile(compiler_options=self.compiler_options)
            _STATS["executables"] += 1
            out = compiled(*args)  # dispatched here (asynchronous), as before
        if save is not None:
            save()
        return compiled, out

    def _forget(self) -> None:
        """Drop this program's executables (it rebuilds them on its next call)."""
        self.jitted = jax.jit(functools.partial(self.fn, *self.static), **self._jit_options)
        self._ready.clear()

    def trace(self, *args):
        """``jax.jit(...).trace`` of the in-memory program (ahead-of-time use, timing)."""
        return self.jitted.trace(*args)

    def lower(self, *args):
        return self.jitted.lower(*args)

    def _cache_size(self) -> int:
        """Compiled executables held (one per argument signature)."""
        return len(self._ready)

    def _load_or_export(self, directory: Path, signature: str, args) -> tuple[Callable, Callable | None]:
        """``(program, save)``: the exported program read from ``directory``, or traced
        and exported now with ``save()`` writing it there (called once it is compiled,
        so a saved program always has its executable cached); ``save`` is ``None`` when
        there is nothing to write (loaded, or not exportable: in memory only)."""
        digest = hashlib.sha256((self._key + signature + _environment_key()).encode()).hexdigest()[:32]
        path = directory / f"{self.fn.__name__}-{digest}.jaxexport"
        if path.is_file():
            try:
                exported = jax.export.deserialize(bytearray(path.read_bytes()))
                _STATS["loaded"] += 1
                return jax.jit(exported.call), None
            except Exception:  # noqa: BLE001  (stale or corrupt: rebuild below)
                _STATS["load_failed"] += 1
        _note_first_compile(directory)
        try:
            exported = jax.export.export(self.jitted)(*args)
            data = exported.serialize()
        except Exception:  # noqa: BLE001  (not exportable here: stay in memory)
            return self.jitted, None
        _log_build(self._key, signature)

        def save():
            try:
                directory.mkdir(parents=True, exist_ok=True)
                with tempfile.NamedTemporaryFile(dir=directory, delete=False, suffix=".tmp") as fh:
                    fh.write(data)
                os.replace(fh.name, path)  # atomic: concurrent processes never read half a file
                _STATS["exported"] += 1
            except OSError:
                pass  # a read-only cache still works in memory

        return jax.jit(exported.call), save


def _note_first_compile(directory: Path) -> None:
    """Say once per process that programs are being built, not loaded: a first run
    compiles for a minute or so, which looked like a hang."""
    with _NOTE["lock"]:
        if _NOTE["shown"]:
            return
        _NOTE["shown"] = True
    home, where = os.path.expanduser("~"), str(directory)
    shown = "~" + where[len(home):] if home not in ("", "/") and where.startswith(home + os.sep) else where
    progress.note(f"compiling programs (first run; later runs load them from {shown})")


# Threads of :func:`map_threads`.  With two, each thread traced its next program while
# the other compiled, and whenever a compilation ended before the other thread's trace
# the compiler sat idle.  Four keep a traced program waiting.  The gain is small against
# the machine's noise (README, "Candidates on four threads"; figures:
# benchmarks/README.md, cinfer_jax.jit.programs).
WORKERS = 4


def map_threads(fn: Callable, items) -> list:
    """``[fn(item) for item in items]``, on up to :data:`WORKERS` threads, in order.

    For independent calls that each build programs (a ``select``'s candidates, the
    changepoint costs' models): while one thread compiles or runs (XLA, outside the GIL)
    the others trace, so a traced program is waiting whenever the compiler is free.
    Compilations themselves still run one at a time (see :meth:`Program._compile`).
    Results do not depend on the thread count."""
    items = list(items)
    if len(items) <= 1:
        return [fn(item) for item in items]
    with ThreadPoolExecutor(max_workers=min(WORKERS, len(items))) as pool:
        return list(pool.map(fn, items))


def count_bucket(n: int) -> int:
    """Padded recording count of a call for ``n`` recordings: ``n`` up to 4, then the
    next of 6, 8, 12, 16, 24, ... (powers of two and 1.5 times them), as samples are
    padded (:func:`cinfer_jax.data.batch.bucket_size`)."""
    size = max(int(n), 1)
    if size <= 4:
        return size
    size = 4
    while size < n:
        size = size * 3 // 2 if (size & (size - 1)) == 0 else (size // 3) * 4
    return size


def call_padded(program: Callable, *args):
    """``program(*args)`` with every argument's leading (recording) axis padded to
    :func:`count_bucket` by repeating recording 0, the outputs (numpy) cut back to the
    real recordings.  For programs whose recordings are independent lanes (fits,
    summaries, metrics, guesses).

    Why: every recording count is an executable of its own, so a segmentation whose
    rounds select 9, 8, then 7 pieces, or a test suite whose tests fit a few recordings
    each, compiled one per count (figures: docs/performance.md)."""
    leaves = jax.tree_util.tree_leaves(args)
    n = int(np.shape(leaves[0])[0])
    size = count_bucket(n)
    if size != n:
        idx = np.where(np.arange(size) < n, np.arange(size), 0)
        args = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], args)
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], program(*args))


ONE_SHOT_OPTIONS = {"xla_backend_optimization_level": 0}


def one_shot(fn: Callable) -> Callable:
    """Mark ``fn`` as a program that runs once per call, never in a loop (guesses, a
    fit's summary, metrics): XLA compiles its programs at backend (LLVM) optimisation
    level 0.  Why: those programs run for milliseconds but were more than half of the
    fitting programs' compile time; at level 0 they compile faster and run a little
    longer, while the IRLS loop, run ~100 times per fit, stays at the default level (at
    level 0 it ran several times slower; figures: benchmarks/README.md,
    cinfer_jax.jit.programs).  Results agree to ~1e-8 relative or better (same
    operations, other machine code)."""
    fn._cinfer_compiler_options = dict(ONE_SHOT_OPTIONS)
    return fn


def inline_calls(fn: Callable) -> Callable:
    """Run ``fn`` with JAX's jit dispatch off (``jax.disable_jit``), so the jitted helpers
    of ``jax.numpy`` it calls (``where``, ``linalg.norm``, ``clip``, ...) are traced as
    their primitives, not as nested ``jit`` calls.  For the single-sample functions that
    programs vmap (a sample's residual rows, errors, metrics).

    Why: the fitting program traces a model's ``phi`` under ``jacfwd`` (``Phi_r``,
    ``Phi_pi``), ``vmap`` over samples, ``jacfwd`` again (the residual Jacobian) and
    ``vmap`` over lanes, and every transformation re-traces each nested ``jit`` call's
    body by its rule for ``jit`` (``_pjit_batcher``, the JVP of a jaxpr), and planar's
    fitting program makes many nested calls.  Inlined, the same primitives are traced once
    per transformation; XLA inlines the calls anyway, so the compiled program computes
    the same (``tests/test_programs.py``).  A process's first fitting program then
    traces and lowers in about half the time; later programs gain less, as JAX reuses
    the nested calls' traces across programs (figures: benchmarks/README.md,
    cinfer_jax.jit.programs).

    Only for **loop-free** functions: with jit dispatch off, ``lax.scan`` and
    ``fori_loop`` with static bounds run as Python loops, i.e. they would be unrolled
    into the program (``while_loop`` stays a loop).  A model's ``phi`` and friction law
    are meant to be loop-free single-sample functions (:mod:`cinfer_jax.models.base`);
    a loop in them is unrolled: the same values, a bigger program.
    """

    @functools.wraps(fn)
    def inlined(*args, **kwargs):
        with jax.disable_jit():
            return fn(*args, **kwargs)

    return inlined


def compiler_options(fn: Callable | None) -> dict | None:
    """The XLA options ``fn``'s programs compile with (``None``: XLA's defaults)."""
    return getattr(fn, "_cinfer_compiler_options", None)


def get(fn: Callable, *static, **jit_options) -> Program:
    """The program ``jit(partial(fn, *static), **jit_options)``, built once per key."""
    key = (fn, static, tuple(sorted(jit_options.items())))
    if not _PERSIST["configured"]:
        _default_persistence()
    with _CACHE_LOCK:
        program = _CACHE.get(key)
        if program is None:
            program = _CACHE[key] = Program(fn, static, jit_options)
            program._cache_key = key
            _STATS["built"] += 1
            _bound()
        else:
            _CACHE.move_to_end(key)
        return program


def put(key: tuple, program: Callable) -> Callable:
    """Store a program built elsewhere (e.g. a ``shard_map`` wrapper) under ``key``."""
    with _CACHE_LOCK:
        _CACHE[key] = program
        _CACHE.move_to_end(key)
        _STATS["built"] += 1
        _bound()
        return program


def lookup(key: tuple) -> Callable | None:
    with _CACHE_LOCK:
        program = _CACHE.get(key)
        if program is not None:
            _CACHE.move_to_end(key)
        return program


def _bound() -> None:
    while len(_CACHE) > MAX_PROGRAMS:
        _CACHE.popitem(last=False)
        _STATS["evicted"] += 1


def clear() -> None:
    """Drop every compiled program this package and JAX hold in memory (programs that
    callers still hold rebuild on their next call)."""
    with _CACHE_LOCK:
        for program in list(_CACHE.values()):
            if isinstance(program, Program):
                program._forget()
        _CACHE.clear()
    jax.clear_caches()
    gc.collect()  # the executables' maps go with their last reference


def map_count() -> int:
    """Memory maps this process holds (``/proc/self/maps``; 0 where there is none)."""
    try:
        with open("/proc/self/maps", "rb") as fh:
            return fh.read().count(b"\n")
    except OSError:
        return 0


@functools.lru_cache(maxsize=None)
def map_limit() -> int:
    """The kernel's per-process map limit (``vm.max_map_count``; 65,530 if unreadable)."""
    try:
        return int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return 65530


def _guard_maps(keep: "Program") -> None:
    """Before a new executable: :func:`clear` when the process maps over its budget (a
    new program adds far fewer maps than the budget, so it leaves room for many; figures:
    benchmarks/README.md, cinfer_jax.jit.programs)."""
    if map_count() > MAP_BUDGET * map_limit():
        clear()
        _STATS["cleared"] += 1
        key = getattr(keep, "_cache_key", None)
        if key is not None:  # the program being built stays cached (it lost nothing)
            _CACHE[key] = keep


def info() -> dict:
    """``{"live": programs held, "built", "executables" (compiled or read from XLA's
    cache, one per program and argument signature), "evicted", "exported", "loaded",
    "load_failed", "cleared" (times the map budget cleared everything)}``."""
    return {"live": len(_CACHE), **_STATS}


# -- across processes ----------------------------------------------------------------------

def default_cache_root() -> Path | None:
    """``$CINFER_CACHE_DIR`` or ``~/.cache/cinfer_jax``; ``None`` when set to off/0/none."""
    root = os.environ.get("CINFER_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "cinfer_jax"))
    return None if root.strip().lower() in ("", "off", "0", "none") else Path(root)


def _default_persistence() -> None:
    """On first use, unless a caller chose: the persistent caches at
    :func:`default_cache_root` (off with ``CINFER_CACHE_DIR=off`` or
    :func:`disable_persistent_cache`).  Why on by default: a script's ``cj.select`` traced
    and compiled every program again in every process, many times a warm CLI's time
    (figures: benchmarks/README.md, cinfer_jax.jit.programs); the cache's keys hold
    jax's and cinfer_jax's versions and sources, so a stale entry is never loaded."""
    with _CACHE_LOCK:
        if _PERSIST["configured"]:
            return
        _PERSIST["configured"] = True
    if default_cache_root() is not None:
        enable_persistent_cache()


def enable_persistent_cache(root: str | os.PathLike | None = None, xla: bool = True) -> Path | None:
    """Persist compiled programs under ``root`` (default :func:`default_cache_root`):
    XLA executables in ``root/xla`` (JAX's compilation cache; ``xla=False`` leaves that
    setting alone) and traced programs in ``root/programs``.  Returns the root, or
    ``None`` if disabled or not writable.  Call it before the first compilation: JAX
    fixes its compilation cache directory then."""
    _PERSIST["configured"] = True
    root = Path(root) if root is not None else default_cache_root()
    if root is None:
        return None
    try:
        (root / "programs").mkdir(parents=True, exist_ok=True)
        if xla:
            (root / "xla").mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if xla:
        jax.config.update("jax_compilation_cache_dir", str(root / "xla"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        _recheck_xla_cache()
    _PERSIST["dir"] = str(root / "programs")
    return root


def _recheck_xla_cache() -> None:
    """JAX decides once, at its first compilation, whether its compilation cache is on;
    a program compiled before (an eager ``jnp`` call at import) fixed it off.  Resetting
    makes the next compilation read the setting again."""
    try:
        from jax._src import compilation_cache
        if compilation_cache._cache_checked or compilation_cache.is_initialized():  # else nothing was fixed yet

            log = logging.getLogger(compilation_cache.__name__)  # its INFO line reached a Hydra job's stdout
            level = log.level
            log.setLevel(logging.WARNING)
            try:
                compilation_cache.reset_cache()
            finally:
                log.setLevel(level)
    except (ImportError, AttributeError):  # another jax: the setting holds from the next process
        pass


def disable_persistent_cache(xla: bool = False) -> str | None:
    """Stop saving and loading traced programs (and, with ``xla``, XLA executables);
    returns the directory that was in use (for :func:`use_program_dir`).  Call it before
    the first fit to keep a process off disk entirely (or set ``CINFER_CACHE_DIR=off``)."""
    if xla:
        jax.config.update("jax_compilation_cache_dir", None)
        _recheck_xla_cache()
    return use_program_dir(None)


def use_program_dir(directory: str | os.PathLike | None) -> str | None:
    """Save and load traced programs in ``directory`` (``None``: in memory only) and
    return the previous one, so a caller can restore it."""
    previous = _PERSIST["dir"]
    _PERSIST["configured"] = True
    _PERSIST["dir"] = None if directory is None else str(directory)
    return previous


def _log_build(key: str, signature: str) -> None:
    """Append one line per program traced to ``$CINFER_PROGRAM_LOG`` (if set): which
    programs a run builds, e.g. to find tests that could share one."""
    path = os.environ.get("CINFER_PROGRAM_LOG")
    if path:
        with open(path, "a") as fh:
            fh.write(f"{key}\t{signature}\n")


def _signature(args) -> str:
    leaves, treedef = jax.tree_util.tree_flatten(args)
    return str(treedef) + "|" + ";".join(f"{np.shape(x)}:{_dtype(x)}{'w' if _weak(x) else ''}" for x in leaves)


def _weak(x) -> bool:
    """Weakly typed (a Python scalar, or an array made from one): compiled separately."""
    return isinstance(x, (bool, int, float, complex)) or bool(getattr(x, "weak_type", False))


def _dtype(x):
    dtype = getattr(x, "dtype", None)
    return np.result_type(x) if dtype is None else dtype


def source_files() -> list[tuple[str, Path]]:
    """``(relative name, path)`` of every ``.py`` file of the package, every subpackage
    included, in a fixed order: what the persistent cache's key hashes.  (When this module
    moved into ``jit/`` it hashed ``jit/`` alone, and an edited model or objective loaded
    the stale program.)"""
    package = Path(__file__).resolve().parents[1]
    return [(path.relative_to(package).as_posix(), path) for path in sorted(package.rglob("*.py"))]


@functools.lru_cache(maxsize=None)
def _environment_key() -> str:
    """Versions and the hash of cinfer_jax's own sources."""
    import jaxlib  # noqa: PLC0415

    digest = hashlib.sha256()
    for name, path in source_files():
        digest.update(name.encode())
        digest.update(path.read_bytes())
    return (f"jax={jax.__version__};jaxlib={jaxlib.__version__};cinfer_jax={__version__};"
            f"src={digest.hexdigest()};x64={jax.config.jax_enable_x64};backend={jax.default_backend()}")


def _static_key(fn: Callable, static: tuple) -> str | None:
    """A process-independent key of ``fn`` and its static values, or ``None`` when one of
    them cannot be identified across processes (then the program stays in memory)."""
    parts = [f"{fn.__module__}.{fn.__qualname__}"]
    for value in static:
        part = _value_key(value)
        if part is None:
            return None
        parts.append(part)
    return "|".join(parts)


def _value_key(value) -> str | None:
    # A value that names itself across processes (a constraint model: its name and the
    # hash of its equation's source, ``ConstraintModel.program_key``) is keyed by that.
    if hasattr(value, "program_key"):
        return value.program_key
    if isinstance(value, tuple) and any(hasattr(v, "program_key") for v in value):
        parts = [_value_key(v) for v in value]
        return None if None in parts else "(" + ",".join(parts) + ")"
    if isinstance(value, (int, float, str, bool, type(None), tuple)) or hasattr(value, "__dataclass_fields__"):
        text = repr(value)
        return None if " at 0x" in text else text  # an object without a stable repr
    return None

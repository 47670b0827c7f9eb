"""Shared fixtures.  Synthetic demonstrations are cached per session so each compiled
fitting program (one per model, method and padded size) is built once.

One program cache (``cinfer_jax.jit.programs``: XLA executables and traced programs) per
state of the sources, in ``.pytest_cache/cinfer-programs/<key>`` of the checkout, shared
by the xdist workers, by the ``cinfer`` subprocesses the CLI tests start (through
``CINFER_CACHE_DIR``) and by the next run of the same sources: CI's ``-m slow`` run
loads what the default run compiled instead of compiling it again.  The key is the
programs' own environment key (jax, jaxlib, the hash of cinfer_jax's sources), so an
edit starts a new cache and the run deletes the others.  ``CINFER_TEST_CACHE=fresh``
gives a run a cache of its own in the temp directory, deleted at its end (timing a
cold suite); ``CINFER_TEST_CACHE=0`` none.  Tests that count traces or compare cold
and warm processes set up caches of their own.
"""

import functools
import hashlib
import sys
import types
import weakref
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import uuid
from dataclasses import replace

import pytest

import cinfer_jax  # noqa: F401  (enables float64 before any test builds arrays)
from cinfer_jax.fitting import solvers
from cinfer_jax.inference import selection
from cinfer_jax.jit import programs
from cinfer_jax.studies.paper import espresso_inference
from cinfer_jax.synthetic import generator as synthetic

# Set by the first process of the run (the xdist controller, loaded before it starts
# the workers, which inherit it).
_FIRST_PROCESS = "CINFER_TEST_RUN" not in os.environ
os.environ.setdefault("CINFER_TEST_RUN", f"{os.getpid()}-{uuid.uuid4().hex[:8]}")
_CACHE_MODE = os.environ.get("CINFER_TEST_CACHE", "1")
_SHARED_CACHES = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, ".pytest_cache",
                              "cinfer-programs")


def _cache_root() -> str:
    if _CACHE_MODE == "fresh":
        return os.path.join(tempfile.gettempdir(), f"cinfer-test-cache-{os.environ['CINFER_TEST_RUN']}")
    key = hashlib.sha256(programs._environment_key().encode()).hexdigest()[:16]
    if _FIRST_PROCESS and os.path.isdir(_SHARED_CACHES):  # older sources' caches are never loaded again
        for name in os.listdir(_SHARED_CACHES):
            if name != key:
                shutil.rmtree(os.path.join(_SHARED_CACHES, name), ignore_errors=True)
    return os.path.normpath(os.path.join(_SHARED_CACHES, key))


if _CACHE_MODE != "0":
    _CACHE_ROOT = _cache_root()
    if programs.enable_persistent_cache(_CACHE_ROOT) is None:  # a read-only checkout: a run's own cache
        _CACHE_MODE = "fresh"
        _CACHE_ROOT = _cache_root()
        programs.enable_persistent_cache(_CACHE_ROOT)
    os.environ["CINFER_CACHE_DIR"] = _CACHE_ROOT
else:  # no cache at all (the library's default would use ~/.cache/cinfer_jax)
    programs.disable_persistent_cache(xla=True)
    os.environ["CINFER_CACHE_DIR"] = "off"


# A test still running after this long is hung (the longest, the slow calibration, takes
# 12-13 min here): pytest's faulthandler has printed its Python stacks at 20 min; at 25 min
# gdb prints every thread's native stack (a wait inside XLA or LAPACK, which Python's
# stacks cannot show), to stderr and to /tmp/cinfer-hang-PID.txt.  The test goes on
# (an xdist worker that exits mid-test has its file rescheduled, over and over).
HANG_AFTER_S = float(os.environ.get("CINFER_TEST_HANG_AFTER_S", 1500))


def _expected_s(item) -> float:
    mark = item.get_closest_marker("slow")
    return float(mark.kwargs.get("expected_s", 0.0)) if mark is not None else 0.0


def pytest_collection_modifyitems(config, items):
    """Longest first: files by the sum of their tests' ``slow(expected_s=...)``, and
    inside a file the longest test first (stable otherwise).  ``--dist loadfile`` hands
    files out in this order and a worker takes more only when <= 2 of its tests are
    left, so the slow calibration starts at once on one worker while the other works
    through the rest; in collection order it once came last on a worker and the slow
    run took the sum of both workers' files."""
    per_file, first = {}, {}
    for index, item in enumerate(items):
        per_file[item.path] = per_file.get(item.path, 0.0) + _expected_s(item)
        first.setdefault(item.path, index)
    items.sort(key=lambda item: (-per_file[item.path], first[item.path], -_expected_s(item)))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    timer = threading.Timer(HANG_AFTER_S, _report_hang, args=(item.nodeid, item.config))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def native_stacks(pid: int) -> str:
    """Every thread's native stack of process ``pid`` (gdb), or why there are none."""
    gdb = shutil.which("gdb")
    if gdb is None:
        return "(gdb not found)\n"
    try:
        out = subprocess.run([gdb, "-p", str(pid), "-batch", "-nx", "-ex", "thread apply all bt 40"],
                             capture_output=True, text=True, timeout=600)
        return out.stdout + out.stderr[-2000:]
    except (OSError, subprocess.SubprocessError) as exc:
        return f"(gdb failed: {exc})\n"


def run_watched(args: list, timeout_s: float, **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run(args, capture_output=True, text=True)``; a command still running
    after ``timeout_s`` fails the test with its native stacks and (``PYTHONFAULTHANDLER``:
    SIGABRT prints them) its Python stacks, instead of hanging the run."""
    env = dict(kwargs.pop("env", None) or os.environ, PYTHONFAULTHANDLER="1")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, **kwargs)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stacks = native_stacks(proc.pid)
        proc.send_signal(signal.SIGABRT)
        out, err = proc.communicate()
        pytest.fail(f"{' '.join(map(str, args))} still running after {timeout_s:.0f} s\n--- stderr (Python stacks "
                    f"at the end) ---\n{err[-20000:]}\n--- native stacks ---\n{stacks}", pytrace=False)
    return subprocess.CompletedProcess(args, proc.returncode, out, err)


def _report_hang(nodeid: str, config) -> None:
    text = f"\n=== {nodeid} still running after {HANG_AFTER_S:.0f} s: native stacks of process {os.getpid()} ===\n"
    text += native_stacks(os.getpid())
    try:
        with open(os.path.join(tempfile.gettempdir(), f"cinfer-hang-{os.getpid()}.txt"), "w") as fh:
            fh.write(text)
    except OSError:
        pass
    try:  # the stderr that pytest's faulthandler writes to (fd 2 is captured during a test)
        from _pytest.faulthandler import fault_handler_stderr_fd_key  # noqa: PLC0415

        fd = config.stash.get(fault_handler_stderr_fd_key, 2)
    except ImportError:
        fd = 2
    os.write(fd, text.encode(errors="replace"))


# The default suite may use at most this many programs (built, or loaded from the cache,
# summed over the worker processes; the CLI's subprocesses not counted), so the count of
# compiled programs cannot creep back up unnoticed (issue 27).  Measured on 2026-12-22:
# 444 (364 built, 80 loaded, 138 of them rebuilt after the LRU evicted them); on
# 2026-12-23 (b2ca17b, recording counts padded to a ladder): 430 (353 built, 77 loaded,
# 141 evicted; 396 executables); on 2026-12-23 (38e0acb, changepoint decisions on all
# samples, one more test): 447 (363 built, 84 loaded, 149 evicted; 408 executables); on
# 2026-12-24 (90ba061, the changepoint pair search and its test): 451 (370 built, 81
# loaded, 156 evicted; 414 executables).  Then the heavier reproduction tests moved to the
# slow tier (the default suite a few-minute loop, README): 128 (117 built, 11 loaded, 22
# evicted; 84 executables), 343 passed in 194 s on a fresh clone.  The budget leaves room
# for the spread of xdist's file scheduling.  A change that needs more says so
# here.  CINFER_TEST_PROGRAM_BUDGET overrides it (0: no budget).
PROGRAM_BUDGET = int(os.environ.get("CINFER_TEST_PROGRAM_BUDGET", 200)) or None
_WORKER_PROGRAMS: list = []


@pytest.hookimpl(optionalhook=True)  # xdist's hook: a run without xdist has no workers
def pytest_testnodedown(node, error):  # the xdist controller: what each worker used
    info = getattr(node, "workeroutput", {}).get("cinfer_programs")
    if info:
        _WORKER_PROGRAMS.append(info)


def _whole_default_suite(config) -> bool:
    return (config.getoption("markexpr") == "not slow" and not config.getoption("keyword")
            and all(os.path.basename(os.path.normpath(a)) == "tests" for a in config.args))


def pytest_sessionfinish(session, exitstatus):
    worker_output = getattr(session.config, "workeroutput", None)
    if worker_output is not None:  # an xdist worker: report to the controller
        worker_output["cinfer_programs"] = programs.info()
        return
    used = _WORKER_PROGRAMS or [programs.info()]
    total = sum(i["built"] + i["loaded"] for i in used)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.ensure_newline()
        reporter.write_line(f"cinfer programs: {total} used by {len(used)} process(es) "
                            f"({sum(i['built'] for i in used)} built, {sum(i['loaded'] for i in used)} loaded from "
                            f"the cache, {sum(i['evicted'] for i in used)} evicted; "
                            f"{sum(i.get('executables', 0) for i in used)} executables)")
    if PROGRAM_BUDGET and _whole_default_suite(session.config) and total > PROGRAM_BUDGET:
        if reporter is not None:
            reporter.write_line(f"FAILED: the default suite used {total} programs, over its budget of "
                                f"{PROGRAM_BUDGET} (tests/conftest.py PROGRAM_BUDGET)", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    # The controller (or a run without xdist) deletes a run's own cache; the shared one stays.
    if _CACHE_MODE == "fresh":
        shutil.rmtree(_CACHE_ROOT, ignore_errors=True)


def slow_beyond(values, keep, expected_s: float) -> list:
    """``values`` for ``parametrize``, those not in ``keep`` marked ``slow(expected_s=...)``.

    Why: the default suite is a developer's few-minute loop (README, Tests), so a check
    run over every model keeps a representative or two there and runs the rest in CI's
    slow run, every assertion still made.  A tuple value is one case of a multi-name
    ``parametrize``."""
    return [value if value in keep else
            pytest.param(*(value if isinstance(value, tuple) else (value,)), marks=pytest.mark.slow(expected_s=expected_s))
            for value in values]


# Selection's own settings (one polished restart, no uncertainty) with less fitting effort,
# which keeps the selection tests fast (the data-driven restart does most of the work);
# test_configs' tiny situated run fits with the same programs as the espresso tests.
FAST_FIT = replace(selection.selection_fit(), restarts=2, irls_iterations=3,
                   solver=solvers.LevenbergMarquardt(maxiter=15))
FAST_ESPRESSO = espresso_inference(fit=FAST_FIT)


@functools.lru_cache(maxsize=None)
def demo_and_truth(model: str, seed: int = 0, duration: float = 10.0):
    return synthetic.generate(model, seed=seed, config=synthetic.SyntheticConfig(duration=duration))


@functools.lru_cache(maxsize=None)
def clean_demo_and_truth(model: str, seed: int = 0):
    cfg = synthetic.SyntheticConfig(noise=synthetic.NoiseConfig(0.0, 0.0, 0.0, 0.0), friction=0.0, spin_friction=0.0)
    return synthetic.generate(model, seed=seed, config=cfg)


@pytest.fixture
def demo_cache():
    return demo_and_truth


@pytest.fixture
def steady_programs(monkeypatch):
    """Tests that count traces or compiled executables: the map budget of
    :mod:`cinfer_jax.jit.programs` must not clear compiled programs in the middle of the
    count (it can, in a worker that has already compiled many programs).  The budget is
    raised for the test; a test adds a few thousand maps, far from the kernel's limit."""
    monkeypatch.setattr(programs, "MAP_BUDGET", 0.9)


def module_state() -> dict:
    """``{module.attr: a fingerprint}`` of every mutable module-level container of the
    library (dicts, lists, sets, weak dictionaries), the program cache aside."""
    out = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("cinfer_jax") or name.startswith("cinfer_jax.jit") or module is None:
            continue
        for attr, value in vars(module).items():
            if isinstance(value, (types.ModuleType, type, types.FunctionType)):
                continue
            if isinstance(value, (weakref.WeakKeyDictionary, weakref.WeakValueDictionary)):
                out[f"{name}.{attr}"] = ("weak", len(value))
            elif isinstance(value, (dict, list, set)):
                out[f"{name}.{attr}"] = (type(value).__name__, len(value), repr(sorted(map(repr, value)))[:2000])
    return out

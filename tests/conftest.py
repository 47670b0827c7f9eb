"""Shared fixtures.  Synthetic demonstrations are cached per session so each compiled
fitting program (one per model, method and padded size) is built once.

One program cache per test run (``cinfer_jax.programs``: XLA executables and traced
programs), fresh for every run and shared by the xdist workers and by the ``cinfer``
subprocesses the CLI tests start (through ``CINFER_CACHE_DIR``): a program that one
process compiled is loaded, not rebuilt, by the others.  Nothing outlives the run.
"""

import functools
import os
import shutil
import tempfile
import uuid

import pytest

import cinfer_jax  # noqa: F401  (enables float64 before any test builds arrays)
from cinfer_jax import programs, synthetic

# Set by the first process of the run (the xdist controller, loaded before it starts
# the workers, which inherit it).
os.environ.setdefault("CINFER_TEST_RUN", f"{os.getpid()}-{uuid.uuid4().hex[:8]}")
_CACHE_ROOT = os.path.join(tempfile.gettempdir(), f"cinfer-test-cache-{os.environ['CINFER_TEST_RUN']}")
if os.environ.get("CINFER_TEST_CACHE", "1") != "0":
    os.environ["CINFER_CACHE_DIR"] = _CACHE_ROOT
    programs.enable_persistent_cache(_CACHE_ROOT)


def pytest_sessionfinish(session, exitstatus):
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller (or a run without xdist) cleans up
        shutil.rmtree(_CACHE_ROOT, ignore_errors=True)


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
    :mod:`cinfer_jax.programs` must not clear compiled programs in the middle of the
    count (it can, in a worker that has already compiled many programs).  The budget is
    raised for the test; a test adds a few thousand maps, far from the kernel's limit."""
    monkeypatch.setattr(programs, "MAP_BUDGET", 0.9)

"""Shared fixtures.  Synthetic demonstrations are cached per session so each compiled
fitting program (one per model, method and padded size) is built once."""

import functools

import pytest

import cinfer_jax  # noqa: F401  (enables float64 before any test builds arrays)
from cinfer_jax import synthetic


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

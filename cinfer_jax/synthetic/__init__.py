"""Layer 5, the project's own generator of demonstrations with ground truth.

* :mod:`~cinfer_jax.synthetic.generator`: one constraint, any registered model (its
  sampler), noise and friction from :class:`~cinfer_jax.synthetic.generator.SyntheticConfig`.
* :mod:`~cinfer_jax.synthetic.composite`: several constraints joined by free motion and
  loaded carries (the espresso task, contiguous pieces), with their true spans.
"""

from cinfer_jax.synthetic.generator import NoiseConfig, SyntheticConfig, SyntheticTruth, generate

__all__ = ["NoiseConfig", "SyntheticConfig", "SyntheticTruth", "generate"]

"""Layer 7, which constraint and when (paper Section VII and beyond).

* :mod:`~cinfer_jax.inference.metrics`: the per-sample errors ``D_r``, ``D_q``, ``E_F``,
  ``E_N`` and the tallies.
* :mod:`~cinfer_jax.inference.tallying`: the paper's selectors (tallies, likelihoods,
  the penalised choice, the tie-break); :mod:`~cinfer_jax.inference.bic`: the BIC's.
* :mod:`~cinfer_jax.inference.selection`: :func:`select` (every candidate fitted in one
  go, scored under one noise model) and :class:`Selection`.
* :mod:`~cinfer_jax.inference.changepoint`, :mod:`~cinfer_jax.inference.segmentation`:
  pieces of a recording, the null hypothesis per piece, :func:`infer`.
* :mod:`~cinfer_jax.inference.evaluation`: fitted geometry against ground truth.
* :mod:`~cinfer_jax.inference.warmup`: the programs of ``select`` and ``fit`` compiled and
  saved ahead of the first recording (``cinfer warmup``).
"""

from cinfer_jax.inference.segmentation import Inference, InferenceConfig, infer
from cinfer_jax.inference.selection import Selection, SelectionConfig, select

__all__ = ["Inference", "InferenceConfig", "infer", "Selection", "SelectionConfig", "select"]

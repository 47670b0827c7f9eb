"""Layer 8, the paper's evaluation (Section VIII) as library calls that Hydra scripts wrap.

* :mod:`~cinfer_jax.studies.sweep`: fit accuracy against the number of samples (Figs. 6, 8).
* :mod:`~cinfer_jax.studies.paper`: demonstrator populations, model selection (Fig. 9), the
  espresso task (Fig. 10), the contiguous study.
* :mod:`~cinfer_jax.studies.calibration`: how often the 95 % regions hold the truth, per
  item type and window length, with binomial intervals (``experiments/window_calibration.py``).
"""

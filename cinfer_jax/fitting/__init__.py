"""Layer 6, fitting one model to one recording (paper Sections V-VI, Algorithm 1).

* :mod:`~cinfer_jax.fitting.objectives`: the kinematic and wrench residual rows, the
  scales that make them dimensionless, the friction removal.
* :mod:`~cinfer_jax.fitting.solvers`: BFGS / Gauss-Newton behind one interface (jaxopt and
  optax stay behind it).
* :mod:`~cinfer_jax.fitting.uncertainty`: the sandwich covariance inside the program.
* :mod:`~cinfer_jax.fitting.api`: IRLS over lanes of restarts, starts, program assembly,
  :class:`FitResult` and :func:`fit`.
"""

from cinfer_jax.fitting.api import FitConfig, FitError, FitResult, fit, fit_many

__all__ = ["FitConfig", "FitError", "FitResult", "fit", "fit_many"]

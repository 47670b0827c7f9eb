"""Layer 6, fitting one model to recordings (paper Sections V-VI, Algorithm 1).

Modules, in the order a fit passes through them:

* :mod:`~cinfer_jax.fitting.config`: :class:`FitConfig`, where every fit default lives.
* :mod:`~cinfer_jax.fitting.objectives`: the kinematic, wrench and twist residual rows,
  the scales that make them dimensionless, the friction removal.
* :mod:`~cinfer_jax.fitting.solvers`: Levenberg-Marquardt, BFGS, L-BFGS on one interface
  (jaxopt and optax stay behind it).
* :mod:`~cinfer_jax.fitting.starts`: initial guesses (data-driven and random restarts).
* :mod:`~cinfer_jax.fitting.irls`: IRLS over lanes of recordings x restarts.
* :mod:`~cinfer_jax.fitting.assembly`: the jitted programs (one per model and config).
* :mod:`~cinfer_jax.fitting.uncertainty`: the sandwich covariance inside the program.
* :mod:`~cinfer_jax.fitting.results`: :class:`FitResult`, the best restart, summaries.
* :mod:`~cinfer_jax.fitting.api`: :func:`fit`, :func:`fit_many`, :func:`run_many`.

The names below are the layer's public API (``from cinfer_jax import fitting``); the
helpers the other layers share are imported from their modules.
"""

from cinfer_jax.fitting.api import DEFAULT_MAX_LANE_SAMPLES, fit, fit_many, run_many
from cinfer_jax.fitting.config import FitConfig, FitError, configured
from cinfer_jax.fitting.irls import IRLSResult
from cinfer_jax.fitting.results import FitResult

__all__ = ["FitError", "FitConfig", "configured", "FitResult", "fit", "fit_many", "run_many", "IRLSResult", "DEFAULT_MAX_LANE_SAMPLES"]

"""What shapes a fitting program: :class:`FitConfig` (hashable; one program each), its
errors, and :func:`configured` (a config with fields replaced), where every fit default lives."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cinfer_jax.fitting import solvers
from cinfer_jax.fitting.objectives import Method, ObjectiveScales


class FitError(ValueError):
    """A fit that cannot be attempted (too few samples, bad options), with a one-line reason."""


@dataclass(frozen=True)
class FitConfig:
    """Everything that shapes the compiled fitting program (hashable; one program each).

    method: :class:`~cinfer_jax.fitting.objectives.Method` (or its name): ``"wrench"``
        (kinematic + wrench, the paper's method) or ``"kinematic"``.
    restarts: initial guesses fitted in parallel (restart 0 is data-driven).
    irls_iterations: Algorithm 1's N (1 = plain weighted least squares).
    irls_exponent: ``a`` in the reweighting ``w = 1 / (1 + E^a)``.  The paper uses 0.1 on
        its error in SI units; our ``E`` is the squared, noise-normalised error, for which
        ``a = 1`` is exactly the IRLS weight of the Cauchy M-estimator.  Why ``a = 1``:
        it keeps the plane of a planar-relaxed segment with 30 % free-space samples (the
        chess-style test), where with ``a = 0.1`` ten iterations do no better than one
        (figures: benchmarks/README.md, cinfer_jax.fitting.config).  ``a = 0.1`` remains
        available.
    solver: a minimiser from :mod:`cinfer_jax.fitting.solvers` (default Levenberg-Marquardt;
        ``solvers.BFGS()`` is the paper's BFGS).
    scales: objective noise scales, see :mod:`cinfer_jax.fitting.objectives`.
    explore_samples: recordings padded to more samples than this explore their restarts
        on this many evenly spread samples first (0: never); also the length of the
        pieces the polish fits' samples are cut into (:class:`PieceLayout`).
    polish: how many of the explored restarts are then refitted on all samples.
    uncertainty: compute each fit's covariance and standard errors in the fitting program
        (:mod:`cinfer_jax.fitting.uncertainty`).  Costs noticeably more compile time
        per program and a little more time per fit (figures: benchmarks/README.md,
        cinfer_jax.fitting.config); ``False`` leaves ``FitResult.uncertainty`` and
        ``covariance`` empty.
    """

    method: Method = Method.WRENCH
    restarts: int = 8
    irls_iterations: int = 10
    irls_exponent: float = 1.0
    solver: object = field(default_factory=solvers.LevenbergMarquardt)
    scales: ObjectiveScales = field(default_factory=ObjectiveScales)
    explore_samples: int = 256
    polish: int = 2
    uncertainty: bool = True

    def __post_init__(self):
        try:
            object.__setattr__(self, "method", Method.parse(self.method))
        except ValueError as exc:
            raise FitError(str(exc)) from None
        if self.restarts < 1:
            raise FitError(f"restarts must be at least 1, got {self.restarts}")
        if self.irls_iterations < 1:
            raise FitError(f"irls_iterations must be at least 1, got {self.irls_iterations}")
        if self.polish < 1 or self.explore_samples < 0:
            raise FitError(f"polish must be at least 1 and explore_samples non-negative, got "
                           f"{self.polish} and {self.explore_samples}")

    def program_config(self) -> tuple["FitConfig", np.ndarray]:
        """``(static, limits)``: the config a compiled program is specialised on, and the
        iteration limits ``[irls_iterations, solver maxiter]`` (int32) it takes as an
        argument instead.  Loop bounds are opaque ``while_loop`` conditions anyway, so
        configs that differ only in them share one program (a sweep over iteration
        counts compiles once).  Solvers without lanes (jaxopt BFGS) keep theirs static."""
        lane_solver = hasattr(self.solver, "step") and hasattr(self.solver, "maxiter")
        maxiter = int(self.solver.maxiter) if lane_solver else 0
        # irls_iterations stays 1 or 2 in the key: whether the fit is robust at all
        # decides its covariance (see _robust_exponent).
        solver = replace(self.solver, maxiter=1) if lane_solver else self.solver
        static = replace(self, irls_iterations=min(self.irls_iterations, 2), solver=solver)
        return static, np.asarray([self.irls_iterations, maxiter], dtype=np.int32)

    def explores(self, padded_samples: int) -> bool:
        """Whether a recording padded to this many samples explores on a subsample."""
        return 0 < self.explore_samples < padded_samples and self.polish < self.restarts



def configured(config: FitConfig | None = None, **overrides) -> FitConfig:
    """``config`` (default :class:`FitConfig`) with the given fields replaced; ``None``
    values leave a field as it is.  An unknown field is a :class:`FitError` naming the
    known ones."""
    config = config or FitConfig()
    overrides = {k: v for k, v in overrides.items() if v is not None}
    unknown = sorted(set(overrides) - set(FitConfig.__dataclass_fields__))
    if unknown:
        raise FitError(f"unknown fit option(s) {', '.join(unknown)}; known: "
                       f"{', '.join(f for f in FitConfig.__dataclass_fields__)}")
    return replace(config, **overrides) if overrides else config

# The library's fitting defaults for this script (cinfer_jax.fitting.api.FitConfig, or the
# study's own FitConfig, e.g. SelectionStudyConfig().selection.fit).  Every field is
# reachable: fit.restarts=4, fit.scales.force=0.5, fit.explore_samples=0, fit.solver.maxiter=20;
# another solver: fit/solver=bfgs (options: default, lm, bfgs; generated from cinfer_jax.fitting.solvers).
defaults:
  - solver: default

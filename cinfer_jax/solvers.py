"""Our small minimiser interface, so the fitting code does not depend on jaxopt directly.

A minimiser is a frozen (hashable) dataclass with one method::

    minimize(fun, residual_fun, x0, *args) -> MinimizeResult

``fun(x, *args)`` is the scalar objective of a pytree ``x`` and ``residual_fun(x, *args)``
a vector whose squared norm equals it (every objective here is a sum of squares); a
solver uses whichever it needs.  ``args`` carry the data, so one compiled program serves
every dataset.  Solvers are traceable: the fitting code calls them inside ``jax.jit`` and
``jax.vmap``.  Failures come back as a status code per lane, never as exceptions.

Two solvers:

* :class:`BFGS` (``"bfgs"``), the paper's choice, from jaxopt (no longer maintained
  upstream; it is used only here).  Under ``vmap`` its while-loops and zoom line search
  run every lane until the slowest stops; measured on this project's 2-core CPU, 8
  restarts of a planar-relaxed wrench fit took 16-50 s (issue notes, ``benchmarks/``).
* :class:`LevenbergMarquardt` (``"lm"``, the default): a fixed number of damped
  Gauss-Newton steps on the residual form, no inner loops, so every lane does the same
  work and ``vmap`` costs what the arithmetic costs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from cinfer_jax.linalg import spd_solve

# Status codes (int32 arrays under vmap).
SUCCESS = 0  # gradient norm below tolerance
MAX_ITERATIONS = 1  # stopped at maxiter, gradient still above tolerance
NONFINITE = 2  # objective or parameters became NaN/inf

STATUS_NAMES = {SUCCESS: "success", MAX_ITERATIONS: "max_iterations", NONFINITE: "nonfinite"}


class MinimizeResult(NamedTuple):
    params: object  # pytree like x0
    value: jnp.ndarray  # () objective at params
    num_steps: jnp.ndarray  # () iterations taken
    status: jnp.ndarray  # () int32, see the codes above


def _finite(tree) -> jnp.ndarray:
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


@dataclass(frozen=True)
class BFGS:
    """BFGS with a zoom (strong Wolfe) line search, from jaxopt.

    ``tol`` bounds the gradient norm; objectives here are scaled to be O(1) at noise
    level, so an absolute tolerance is meaningful.
    """

    maxiter: int = 200
    tol: float = 1e-9
    maxls: int = 30
    linesearch: str = "zoom"

    def minimize(self, fun: Callable, residual_fun: Callable, x0, *args) -> MinimizeResult:
        import jaxopt  # noqa: PLC0415  (only place jaxopt is used)

        solver = jaxopt.BFGS(fun=fun, maxiter=self.maxiter, tol=self.tol, maxls=self.maxls, linesearch=self.linesearch,
                             implicit_diff=False, jit=True)
        params, state = solver.run(x0, *args)
        ok = _finite(params) & jnp.isfinite(state.value)
        converged = state.error <= self.tol
        status = jnp.where(ok, jnp.where(converged, SUCCESS, MAX_ITERATIONS), NONFINITE).astype(jnp.int32)
        # A lane that went non-finite returns its start point, so downstream code stays finite.
        params = jax.tree_util.tree_map(lambda p, p0: jnp.where(ok, p, p0), params, x0)
        value = jnp.where(ok, state.value, jnp.inf)
        return MinimizeResult(params, value, state.iter_num, status)


@dataclass(frozen=True)
class LevenbergMarquardt:
    """Levenberg-Marquardt with Marquardt's diagonal scaling and a fixed iteration count.

    Each iteration solves ``(J^T J + mu D) dx = -J^T r`` (``D = diag(J^T J)``, floored so
    directions the residual ignores, e.g. the length of a vector that is normalised,
    stay regular), accepts the step if the cost drops (then ``mu /= 3``) and otherwise
    keeps ``x`` and raises ``mu`` tenfold.  Converged (status 0) when the gradient's
    max-norm is below ``tol`` or the last accepted step changed the cost by less than
    ``rtol`` relatively.

    ``maxiter = 10`` is per call, i.e. per IRLS iteration, each warm-started from the
    last, so a default fit takes 100 steps in all.  Measured on the recovery set (8
    models x 2 methods x 2 seeds, 10 s recordings): 10 gives the same worst-case errors
    as 30 (all <= 0.07 deg, <= 0.8 mm) at a third of the run time.
    """

    maxiter: int = 10
    tol: float = 1e-8
    rtol: float = 1e-10
    initial_damping: float = 1e-3

    def minimize(self, fun: Callable, residual_fun: Callable, x0, *args) -> MinimizeResult:
        from jax.flatten_util import ravel_pytree  # noqa: PLC0415

        flat0, unravel = ravel_pytree(x0)

        def res(flat):
            return residual_fun(unravel(flat), *args)

        def cost_of(r):
            c = r @ r
            return jnp.where(jnp.isfinite(c), c, jnp.inf)

        r0 = res(flat0)

        def step(_, carry):
            x, r, cost, mu, last_drop, grad_norm = carry
            jac = jax.jacfwd(res)(x)
            grad = jac.T @ r
            hess = jac.T @ jac
            diag = jnp.diag(hess)
            diag = jnp.maximum(diag, 1e-9 * jnp.max(diag) + 1e-30)
            dx = spd_solve(hess + mu * jnp.diag(diag), -grad)  # SPD: J^T J plus a positive diagonal
            x_new = x + dx
            r_new = res(x_new)
            cost_new = cost_of(r_new)
            accept = cost_new < cost
            drop = jnp.where(accept, (cost - cost_new) / jnp.maximum(cost, 1e-300), last_drop)
            return (jnp.where(accept, x_new, x), jnp.where(accept, r_new, r), jnp.where(accept, cost_new, cost),
                    jnp.clip(jnp.where(accept, mu / 3.0, mu * 10.0), 1e-12, 1e12), drop, jnp.max(jnp.abs(grad)))

        init = (flat0, r0, cost_of(r0), jnp.asarray(self.initial_damping, flat0.dtype), jnp.asarray(jnp.inf, flat0.dtype),
                jnp.asarray(jnp.inf, flat0.dtype))
        x, r, cost, mu, drop, grad_norm = jax.lax.fori_loop(0, self.maxiter, step, init)
        ok = jnp.isfinite(cost) & jnp.all(jnp.isfinite(x))
        converged = (grad_norm <= self.tol) | (drop <= self.rtol)
        status = jnp.where(ok, jnp.where(converged, SUCCESS, MAX_ITERATIONS), NONFINITE).astype(jnp.int32)
        x = jnp.where(ok, x, flat0)
        return MinimizeResult(unravel(x), jnp.where(ok, cost, jnp.inf), jnp.asarray(self.maxiter), status)


SOLVERS: dict[str, Callable[..., object]] = {"bfgs": BFGS, "lm": LevenbergMarquardt}


def make_solver(name: str = "bfgs", **options):
    """A minimiser by name; unknown names are a clear error."""
    try:
        return SOLVERS[name](**options)
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; known solvers: {', '.join(SOLVERS)}") from None

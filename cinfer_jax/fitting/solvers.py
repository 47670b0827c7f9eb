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
  run every lane until the slowest stops, which makes batched restarts slow (figures:
  benchmarks/README.md, cinfer_jax.fitting.solvers).
* :class:`LevenbergMarquardt` (``"lm"``, the default): at most ``maxiter`` damped
  Gauss-Newton steps on the residual form, written as a loop-free step for one lane so
  batched fits iterate one vmapped step over all lanes (:func:`run_lanes`): tracing
  stays small and every lane does the same work.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from cinfer_jax.core.linalg import spd_solve
from cinfer_jax.jit import programs

# Status codes (int32 arrays under vmap).
SUCCESS = 0  # converged: gradient (or the last step's relative drop) below tolerance
MAX_ITERATIONS = 1  # stopped at maxiter, and a further step would still lower the cost
NONFINITE = 2  # objective or parameters became NaN/inf
NEAR_OPTIMUM = 3  # stopped at maxiter with the gradient small: the optimum within 0.1 standard errors

STATUS_NAMES = {SUCCESS: "converged", MAX_ITERATIONS: "iteration_limit", NONFINITE: "nonfinite",
                NEAR_OPTIMUM: "iteration_limit_small_gradient"}
# "Small": the cost a Gauss-Newton step would still remove, in units of the residual's
# variance per row (cost / (rows - parameters)), i.e. a chi-square change: 0.01 is the
# optimum 0.1 standard errors away.  Why: a fit can stop at the iteration limit short of
# its optimum with its geometry within tolerance all the same (a point-on-line fit with 5
# IRLS iterations; figures: benchmarks/README.md, cinfer_jax.fitting.solvers), and
# "iteration_limit" alone did not say how far.
NEAR_OPTIMUM_CHI2 = 0.01


def limit_status(ok, converged, predicted_gain, row_variance) -> jnp.ndarray:
    """The int32 status of a lane from whether it is finite, converged, and the cost a
    Gauss-Newton step would still remove (``predicted_gain``; NaN where not known) over
    the residual's variance per row."""
    near = predicted_gain <= NEAR_OPTIMUM_CHI2 * row_variance
    stopped = jnp.where(near, NEAR_OPTIMUM, MAX_ITERATIONS)
    return jnp.where(ok, jnp.where(converged, SUCCESS, stopped), NONFINITE).astype(jnp.int32)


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


class LMState(NamedTuple):
    """One lane's Levenberg-Marquardt state (flat parameters)."""

    x: jnp.ndarray  # (P,)
    residual: jnp.ndarray  # (M,) at x
    cost: jnp.ndarray  # () |residual|^2
    gradient: jnp.ndarray  # (P,) J^T r at x
    gauss_newton: jnp.ndarray  # (P, P) J^T J at x
    damping: jnp.ndarray  # () mu
    last_drop: jnp.ndarray  # () relative cost drop of the last accepted step
    grad_norm: jnp.ndarray  # () max-norm of the gradient at the last step
    num_steps: jnp.ndarray  # () int32 steps taken while active
    fresh: jnp.ndarray  # () bool: x not evaluated yet (the first step evaluates it)


class LMTrial(NamedTuple):
    """A Levenberg-Marquardt trial point and what was evaluated there (one lane)."""

    x: jnp.ndarray  # (P,)
    residual: jnp.ndarray  # (M,)
    gradient: jnp.ndarray  # (P,) J^T r
    gauss_newton: jnp.ndarray  # (P, P) J^T J
    cost: jnp.ndarray  # () |r|^2 (inf if not finite)

    def summed(self, total: Callable) -> "LMTrial":
        """The trial with ``total`` applied to its additive parts (over lanes that hold
        pieces of one fit's samples): gradient, Gauss-Newton matrix and cost."""
        return self._replace(gradient=total(self.gradient), gauss_newton=total(self.gauss_newton),
                             cost=total(self.cost))


def _residual_and_normal_equations(residual_fun: Callable, x: jnp.ndarray, *args):
    """``(r, J^T r, J^T J)`` at ``x``: one forward-mode pass gives ``r`` and ``J``."""
    jac, r = jax.jacfwd(lambda z: (residual_fun(z, *args),) * 2, has_aux=True)(x)
    return r, jac.T @ r, jac.T @ jac


@dataclass(frozen=True)
class LevenbergMarquardt:
    """Levenberg-Marquardt with Marquardt's diagonal scaling and at most ``maxiter`` steps.

    Each iteration solves ``(J^T J + mu D) dx = -J^T r`` (``D = diag(J^T J)``, floored so
    directions the residual ignores, e.g. the length of a vector that is normalised,
    stay regular), accepts the step if the cost drops (then ``mu /= 3``) and otherwise
    keeps ``x`` and raises ``mu`` tenfold.  Converged (status 0) when the gradient's
    max-norm is below ``tol`` or the last accepted step changed the cost by less than
    ``rtol`` relatively; a converged lane stops moving.

    Written for **one lane** as :meth:`init` and a loop-free :meth:`step`, so batched
    callers put the loop outside and ``vmap`` inside (:func:`run_lanes`): the step is
    traced once, not once per ``vmap`` level by the loop batching rule, and the loop
    ends as soon as every lane has converged.  Each step evaluates the residual and its
    Jacobian at the trial point in one forward-mode pass and keeps ``J^T r`` and
    ``J^T J`` of the accepted point, so a rejected step costs no new Jacobian.
    :meth:`init` evaluates nothing: the state starts ``fresh`` and the first step
    evaluates the start point instead of a trial (so ``maxiter`` steps take
    ``maxiter + 1`` loop iterations, as many evaluations as before).  The residual
    Jacobian is then traced and compiled once per loop, not twice (init and step),
    which leaves a fitting program with fewer operations (figures: benchmarks/README.md,
    cinfer_jax.fitting.solvers).

    ``maxiter = 10`` is per call, i.e. per IRLS iteration, each warm-started from the
    last, so a default fit takes at most 100 steps.  Why 10: on the recovery set it
    gives the same worst-case errors as 30 in a fraction of the run time (figures:
    benchmarks/README.md, cinfer_jax.fitting.solvers).
    """

    maxiter: int = 10
    tol: float = 1e-8
    rtol: float = 1e-10
    initial_damping: float = 1e-3
    evaluation_steps = 1  # loop iterations run_lanes adds to maxiter (the fresh state's evaluation)

    # -- one lane ---------------------------------------------------------------------
    def init(self, residual_fun: Callable, x0: jnp.ndarray, *args) -> LMState:
        """A fresh state at ``x0`` (nothing evaluated: only the residual's shape is traced)."""
        shape = jax.eval_shape(residual_fun, x0, *args)
        p = x0.shape[0]
        inf = jnp.asarray(jnp.inf, x0.dtype)
        return LMState(x0, jnp.zeros(shape.shape, shape.dtype), inf, jnp.zeros(p, x0.dtype),
                       jnp.zeros((p, p), x0.dtype), jnp.asarray(self.initial_damping, x0.dtype), inf, inf,
                       jnp.int32(0), jnp.asarray(True))

    @programs.inline_calls
    def active(self, state: LMState) -> jnp.ndarray:
        """() bool: the lane has not converged (and is finite), or is still fresh."""
        converged = (state.grad_norm <= self.tol) | (state.last_drop <= self.rtol)
        return state.fresh | (~converged & jnp.isfinite(state.cost))

    def step(self, residual_fun: Callable, state: LMState, *args) -> LMState:
        """One damped Gauss-Newton step (loop-free); a converged lane is returned as is.
        A fresh state's step evaluates its ``x`` and accepts it (not counted as a step)."""
        return self.update(state, self.evaluate(residual_fun, state, *args))

    @programs.inline_calls
    def evaluate(self, residual_fun: Callable, state: LMState, *args) -> "LMTrial":
        """The trial point of one step and the residual, normal equations and cost there
        (a fresh state's trial is its own ``x``).  :meth:`update` decides from them; in
        between, lanes that share parameters may sum their normal equations and costs
        (``run_lanes(..., total=...)``: one fit's samples split over several lanes)."""
        x, mu, grad, hess = state.x, state.damping, state.gradient, state.gauss_newton
        diag = jnp.diag(hess)
        diag = jnp.maximum(diag, 1e-9 * jnp.max(diag) + 1e-30)
        dx = spd_solve(hess + mu * jnp.diag(diag), -grad)  # SPD: J^T J plus a positive diagonal
        x_new = jnp.where(state.fresh, x, x + dx)
        r_new, g_new, h_new = _residual_and_normal_equations(residual_fun, x_new, *args)
        return LMTrial(x_new, r_new, g_new, h_new, _cost(r_new))

    @programs.inline_calls
    def update(self, state: LMState, trial: "LMTrial") -> LMState:
        """Accept or reject a trial (loop-free); a converged lane is returned as is."""
        x, cost, mu, grad, hess, fresh = (state.x, state.cost, state.damping, state.gradient, state.gauss_newton,
                                          state.fresh)
        cost_new = trial.cost
        accept = fresh | (cost_new < cost)
        drop = jnp.where(fresh, state.last_drop,
                         jnp.where(accept, (cost - cost_new) / jnp.maximum(cost, 1e-300), state.last_drop))

        def pick(new, old):
            return jnp.where(accept, new, old)

        damping = jnp.where(fresh, mu, jnp.clip(jnp.where(accept, mu / 3.0, mu * 10.0), 1e-12, 1e12))
        moved = LMState(pick(trial.x, x), pick(trial.residual, state.residual), pick(cost_new, cost),
                        pick(trial.gradient, grad), pick(trial.gauss_newton, hess), damping, drop,
                        jnp.where(fresh, state.grad_norm, jnp.max(jnp.abs(grad))),
                        state.num_steps + jnp.where(fresh, 0, 1).astype(jnp.int32), jnp.asarray(False))
        keep = self.active(state)
        return jax.tree_util.tree_map(lambda new, old: jnp.where(keep, new, old), moved, state)

    @programs.inline_calls
    def finish(self, state: LMState, x0: jnp.ndarray) -> MinimizeResult:
        """Status and the non-finite fallback (the start point) for one lane."""
        ok = jnp.isfinite(state.cost) & jnp.all(jnp.isfinite(state.x))
        converged = (state.grad_norm <= self.tol) | (state.last_drop <= self.rtol)
        # The Gauss-Newton step's gain on |r|^2, g^T (J^T J)^-1 g (g = J^T r), with the
        # steps' floored diagonal (directions the residual ignores stay regular).
        diag = jnp.diag(state.gauss_newton)
        diag = jnp.maximum(diag, 1e-9 * jnp.max(diag) + 1e-30)
        gain = state.gradient @ spd_solve(state.gauss_newton + 1e-9 * jnp.diag(diag), state.gradient)
        rows = jnp.sum(state.residual != 0.0)  # padded samples' rows are zero
        status = limit_status(ok, converged, gain, state.cost / jnp.maximum(rows - state.x.shape[0], 1))
        return MinimizeResult(jnp.where(ok, state.x, x0), jnp.where(ok, state.cost, jnp.inf), state.num_steps, status)

    def minimize(self, fun: Callable, residual_fun: Callable, x0, *args) -> MinimizeResult:
        """One lane, any pytree ``x0`` (the generic interface; batched code uses :func:`run_lanes`)."""
        return _minimize_one_lane(self, residual_fun, x0, args)


def _cost(r: jnp.ndarray) -> jnp.ndarray:
    c = r @ r
    return jnp.where(jnp.isfinite(c), c, jnp.inf)


def _minimize_one_lane(solver, residual_fun: Callable, x0, args: tuple) -> MinimizeResult:
    """``minimize`` of a lane solver for one pytree ``x0``: ravel, iterate, finish, unravel."""
    from jax.flatten_util import ravel_pytree  # noqa: PLC0415

    flat0, unravel = ravel_pytree(x0)

    def res(flat, *a):
        return residual_fun(unravel(flat), *a)

    out = solver.finish(run_lanes(solver, res, flat0, args, lanes=lambda f: f), flat0)
    return out._replace(params=unravel(out.params))


def run_lanes(solver, residual_fun: Callable, x0, args: tuple, lanes: Callable, maxiter=None,
              total: Callable | None = None) -> LMState:
    """Iterate ``solver.step`` over many independent lanes: the loop outside, ``vmap`` inside.

    ``residual_fun(x, *args)`` and ``x0`` are per lane; ``lanes(f)`` maps a per-lane
    function ``f(x_or_state, *args)`` to the batched one (compositions of ``jax.vmap``
    with the caller's axes; the identity for a single lane).  The loop stops after
    ``maxiter`` steps (default ``solver.maxiter``; may be a traced value, so one
    program serves every step limit) or once no lane is active.  Returns the batched
    :class:`LMState`.

    ``total``: for lanes that each hold a piece of one fit's samples (and the same
    parameters), a function of a batched array that replaces each lane's value by the
    sum over its fit's lanes; each step's normal equations and cost are summed by it
    between :meth:`LevenbergMarquardt.evaluate` and ``update``, so the pieces take the
    same steps as one lane holding every sample would.
    """
    limit = solver.maxiter if maxiter is None else maxiter
    state = lanes(lambda x, *a: solver.init(residual_fun, x, *a))(x0, *args)
    limit = limit + getattr(solver, "evaluation_steps", 0)  # a fresh state's first step evaluates x0
    if total is None:
        step = lanes(lambda s, *a: solver.step(residual_fun, s, *a))
    else:
        evaluate = lanes(lambda s, *a: solver.evaluate(residual_fun, s, *a))
        update = lanes(lambda state_trial, *a: solver.update(*state_trial))  # batched like the state

        def step(st, *a):
            return update((st, evaluate(st, *a).summed(total)), *a)
    active = lanes(lambda s, *a: solver.active(s))

    def cond(carry):
        k, st = carry
        return (k < limit) & jnp.any(active(st, *args))

    def body(carry):
        k, st = carry
        return k + 1, step(st, *args)

    _, state = jax.lax.while_loop(cond, body, (jnp.int32(0), state))
    return state


class LBFGSState(NamedTuple):
    """One lane's L-BFGS state (flat parameters)."""

    x: jnp.ndarray  # (P,)
    opt_state: object  # optax's L-BFGS memory and line-search state
    cost: jnp.ndarray  # () objective at x
    grad_norm: jnp.ndarray  # () max-norm of the gradient at x
    num_steps: jnp.ndarray  # () int32


@dataclass(frozen=True)
class LBFGS:
    """L-BFGS from optax with its zoom line search, at most ``maxiter`` steps per call.

    For objectives that are not naturally least squares (it uses only the scalar
    ``|r|^2``); on ours Levenberg-Marquardt converges in far fewer steps, so LM stays
    the default.  Same lane interface as :class:`LevenbergMarquardt` (``init``, a
    loop-free ``step`` apart from the line search's own bounded loop, ``active``,
    ``finish``), so batched fits iterate it over all lanes the same way.
    """

    maxiter: int = 30
    tol: float = 1e-8
    memory_size: int = 10
    max_linesearch_steps: int = 15

    def _optimizer(self):
        import optax  # noqa: PLC0415

        return optax.lbfgs(memory_size=self.memory_size,
                           linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=self.max_linesearch_steps))

    def init(self, residual_fun: Callable, x0: jnp.ndarray, *args) -> LBFGSState:
        value, grad = jax.value_and_grad(lambda x: _cost(residual_fun(x, *args)))(x0)
        inf = jnp.asarray(jnp.inf, x0.dtype)
        return LBFGSState(x0, self._optimizer().init(x0), value, jnp.where(jnp.isfinite(value), jnp.max(jnp.abs(grad)), inf),
                          jnp.int32(0))

    def active(self, state: LBFGSState) -> jnp.ndarray:
        return (state.grad_norm > self.tol) & jnp.isfinite(state.cost)

    def step(self, residual_fun: Callable, state: LBFGSState, *args) -> LBFGSState:
        import optax  # noqa: PLC0415

        def fun(x):
            return _cost(residual_fun(x, *args))

        optimizer = self._optimizer()
        value, grad = optax.value_and_grad_from_state(fun)(state.x, state=state.opt_state)
        updates, opt_state = optimizer.update(grad, state.opt_state, state.x, value=value, grad=grad, value_fn=fun)
        x = optax.apply_updates(state.x, updates)
        new_value, new_grad = jax.value_and_grad(fun)(x)
        moved = LBFGSState(x, opt_state, new_value, jnp.max(jnp.abs(new_grad)), state.num_steps + 1)
        keep = self.active(state)
        return jax.tree_util.tree_map(lambda new, old: jnp.where(keep, new, old), moved, state)

    def finish(self, state: LBFGSState, x0: jnp.ndarray) -> MinimizeResult:
        ok = jnp.isfinite(state.cost) & jnp.all(jnp.isfinite(state.x))
        status = jnp.where(ok, jnp.where(state.grad_norm <= self.tol, SUCCESS, MAX_ITERATIONS), NONFINITE)
        return MinimizeResult(jnp.where(ok, state.x, x0), jnp.where(ok, state.cost, jnp.inf), state.num_steps,
                              status.astype(jnp.int32))

    def minimize(self, fun: Callable, residual_fun: Callable, x0, *args) -> MinimizeResult:
        return _minimize_one_lane(self, residual_fun, x0, args)


SOLVERS: dict[str, Callable[..., object]] = {"bfgs": BFGS, "lm": LevenbergMarquardt, "lbfgs": LBFGS}

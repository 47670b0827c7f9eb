"""Virtual work: constraint Jacobians and the per-sample Lagrange-multiplier least squares.

Paper Section III-B and Appendix B.  For one sample, with ``k`` constraint equations:

* ``Phi_r`` (k, 3) is ``jax.jacfwd`` of ``phi`` with respect to ``r``;
* ``Phi_pi`` (k, 3), the Jacobian with respect to a world-frame virtual rotation, is
  ``jax.jacfwd`` with respect to ``q`` mapped by ``Phi_pi = Phi_q (1/2) G^T A^T``;
* admissible reaction wrenches satisfy ``Phi_r^T lam + F_r = 0`` and
  ``Phi_pi^T lam + N_r = 0``; :func:`multiplier_lsq` finds the best ``lam`` and the
  squared residual ``LSQ(A, b) = min_lam |A lam - b|^2``.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from cinfer_jax.core.geometry import g_matrix, rotation_matrix
from cinfer_jax.core.linalg import spd_solve

# Relative ridge on the k x k normal equations: keeps rank-deficient Jacobians (a
# degenerate parameter guess, a constraint equation that vanishes) finite without
# measurably biasing well-posed ones.
_RIDGE = 1e-10


def phi_and_jacobians(phi: Callable, r: jnp.ndarray, q: jnp.ndarray, alpha) -> tuple[jnp.ndarray, ...]:
    """``(Phi, Phi_r, Phi_pi)`` for one sample: ``(k,)``, ``(k, 3)``, ``(k, 3)``.

    ``Phi`` comes with ``Phi_r`` from one ``jacfwd`` (``has_aux``), so ``phi`` is traced
    twice rather than three times (tracing dominated a fit program's build time on
    CPU).  The ``r`` and ``q`` Jacobians stay separate passes: one ``jacfwd`` over the
    stacked ``[r, q]`` pushes 7 tangents through every operation, r-independent ones
    included, and ran the residual Jacobian slower (figures: benchmarks/README.md,
    cinfer_jax.core.jacobians).
    """
    def with_value(position):
        value = phi(position, q, alpha)
        return value, value

    phi_r, value = jax.jacfwd(with_value, has_aux=True)(r)
    phi_q = jax.jacfwd(phi, argnums=1)(r, q, alpha)
    phi_pi = phi_q @ (0.5 * g_matrix(q).T @ rotation_matrix(q).T)
    return value, phi_r, phi_pi


def constraint_jacobians(phi: Callable, r: jnp.ndarray, q: jnp.ndarray, alpha) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(Phi_r, Phi_pi)``, each (k, 3), for one sample."""
    _, phi_r, phi_pi = phi_and_jacobians(phi, r, q, alpha)
    return phi_r, phi_pi


class MultiplierFit(NamedTuple):
    """Per-sample solution of the virtual-work least squares.

    multipliers: (k,) lam.
    force_residual, moment_residual: (3,) ``Phi_r^T lam + F_r`` and ``Phi_pi^T lam + N_r``.
    """

    multipliers: jnp.ndarray
    force_residual: jnp.ndarray
    moment_residual: jnp.ndarray

    @property
    def squared_error(self) -> jnp.ndarray:
        return self.force_residual @ self.force_residual + self.moment_residual @ self.moment_residual


def multiplier_lsq(phi_r: jnp.ndarray, phi_pi: jnp.ndarray, force: jnp.ndarray, moment: jnp.ndarray,
                   moment_weight=1.0) -> MultiplierFit:
    """Solve ``min_lam |Phi_r^T lam + F|^2 + c^2 |Phi_pi^T lam + N|^2`` for one sample,
    ``c = moment_weight`` (force scale / moment scale: moments in their own units; 1 is
    the paper's unweighted least squares).  The residuals returned are unweighted.

    Closed form through the k x k normal equations (k <= 5 for the built-in models),
    solved by an unrolled Cholesky (:func:`cinfer_jax.core.linalg.spd_solve`): under ``vmap``
    far cheaper than a batched SVD or LU such as ``jnp.linalg.solve`` (figures:
    benchmarks/README.md, cinfer_jax.core.jacobians).
    """
    a = jnp.concatenate([phi_r.T, moment_weight * phi_pi.T], axis=0)  # (6, k)
    b = -jnp.concatenate([force, moment_weight * moment])
    ata = a.T @ a
    k = ata.shape[0]
    ridge = _RIDGE * (jnp.trace(ata) / k + 1e-12)
    lam = spd_solve(ata + ridge * jnp.eye(k, dtype=ata.dtype), a.T @ b)
    return MultiplierFit(lam, phi_r.T @ lam + force, phi_pi.T @ lam + moment)

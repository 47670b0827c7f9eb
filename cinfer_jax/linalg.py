"""Small dense linear algebra written as elementwise arithmetic.

Why: the per-sample systems here are tiny (the k x k multiplier normal equations,
k <= 5; the P x P Levenberg-Marquardt step, P <= 12).  ``jnp.linalg.solve`` on a batch of
them becomes one LAPACK call per matrix on CPU, so under ``vmap`` over samples and
restarts it dominated the fit.  An unrolled Cholesky factorisation over a static size
is a few dozen fused elementwise operations instead, which XLA vectorises across the
whole batch.  Only for symmetric positive definite matrices (callers add a ridge).
"""

from __future__ import annotations

import jax.numpy as jnp


def spd_solve(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Solve ``a x = b`` for one SPD ``a`` (k, k) and ``b`` (k,) by unrolled Cholesky.

    ``k`` is static (read from the shape), so this traces to straight-line code; ``vmap``
    it over samples.  Pivots are floored at a tiny positive value, so a singular ``a``
    gives a large but finite ``x`` rather than NaN.
    """
    k = a.shape[-1]
    tiny = jnp.finfo(a.dtype).tiny ** 0.5
    chol = [[None] * k for _ in range(k)]
    for j in range(k):
        diag = a[j, j] - sum((chol[j][m] * chol[j][m] for m in range(j)), jnp.zeros((), a.dtype))
        ljj = jnp.sqrt(jnp.maximum(diag, tiny))
        chol[j][j] = ljj
        for i in range(j + 1, k):
            off = a[i, j] - sum((chol[i][m] * chol[j][m] for m in range(j)), jnp.zeros((), a.dtype))
            chol[i][j] = off / ljj
    y = [None] * k  # forward substitution: L y = b
    for i in range(k):
        y[i] = (b[i] - sum((chol[i][m] * y[m] for m in range(i)), jnp.zeros((), a.dtype))) / chol[i][i]
    x = [None] * k  # back substitution: L^T x = y
    for i in reversed(range(k)):
        x[i] = (y[i] - sum((chol[m][i] * x[m] for m in range(i + 1, k)), jnp.zeros((), a.dtype))) / chol[i][i]
    return jnp.stack(x)



def finite_or_identity(a: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(a, ok)``: ``a`` (m, n) if every entry is finite, else the identity, and whether it was.

    Why: LAPACK's SVD and symmetric eigensolvers can loop forever on an Inf or NaN
    entry (Reference-LAPACK issue 1409: xBDSQR under xGESDD never returns for a 3x3
    matrix holding one Inf; numpy and OpenBLAS report the same), and XLA calls them
    inside a compiled program, so one diverged restart lane would stall the whole
    program.  Call it on every matrix a traced program hands to ``jnp.linalg.svd`` or
    ``eigh`` that is not finite by construction, and mark what comes out with ``ok``.
    """
    ok = jnp.all(jnp.isfinite(a))
    return jnp.where(ok, a, jnp.eye(a.shape[-2], a.shape[-1], dtype=a.dtype)), ok

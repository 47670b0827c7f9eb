"""Small dense linear algebra written as elementwise arithmetic.

Why: the per-sample systems here are tiny (the k x k multiplier normal equations,
k <= 5; the P x P Levenberg-Marquardt step, P <= 12).  ``jnp.linalg.solve`` on a batch of
them becomes one LAPACK call per matrix on CPU, so under ``vmap`` over samples and
restarts it dominated the fit.  An unrolled Cholesky factorisation over a static size
is a few dozen fused elementwise operations instead, which XLA vectorises across the
whole batch.  Only for symmetric positive definite matrices (callers add a ridge).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _cholesky(a: jnp.ndarray) -> list:
    """The lower Cholesky factor of ``a`` (k, k) as a k x k list of scalars (unrolled;
    pivots floored at a tiny positive value)."""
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
    return chol


def _cholesky_solve(chol: list, b: jnp.ndarray) -> jnp.ndarray:
    """``x`` with ``L L^T x = b`` for the unrolled factor of :func:`_cholesky`."""
    k = len(chol)
    y = [None] * k  # forward substitution: L y = b
    for i in range(k):
        y[i] = (b[i] - sum((chol[i][m] * y[m] for m in range(i)), jnp.zeros((), b.dtype))) / chol[i][i]
    x = [None] * k  # back substitution: L^T x = y
    for i in reversed(range(k)):
        x[i] = (y[i] - sum((chol[m][i] * x[m] for m in range(i + 1, k)), jnp.zeros((), b.dtype))) / chol[i][i]
    return jnp.stack(x)


@jax.custom_jvp
def spd_solve(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Solve ``a x = b`` for one SPD ``a`` (k, k) and ``b`` (k,) by unrolled Cholesky.

    ``k`` is static (read from the shape), so this traces to straight-line code; ``vmap``
    it over samples.  Pivots are floored at a tiny positive value, so a singular ``a``
    gives a large but finite ``x`` rather than NaN.

    Differentiated implicitly, ``dx = a^{-1} (db - da x)`` with the primal's factor
    (:func:`_spd_solve_jvp`), not through the factorisation: a tangent then costs two
    triangular solves, and no tangent passes through the square roots and pivots (the
    friction rule's differentiated projection and the multiplier least squares use it;
    figures: benchmarks/README.md, cinfer_jax.core.linalg).
    """
    return _cholesky_solve(_cholesky(a), b)


@spd_solve.defjvp
def _spd_solve_jvp(primals, tangents):
    a, b = primals
    da, db = tangents
    chol = _cholesky(a)
    x = _cholesky_solve(chol, b)
    return x, _cholesky_solve(chol, db - da @ x)


def finite_or_identity(a: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(a, ok)``: ``a`` (m, n) if every entry is finite, else the identity, and whether it was.

    Why: LAPACK's SVD and symmetric eigensolvers can loop forever on an Inf or NaN
    entry (Reference-LAPACK issue 1409: xBDSQR under xGESDD never returns for a 3x3
    matrix holding one Inf; numpy and OpenBLAS report the same), and XLA calls them
    inside a compiled program, so one diverged restart lane could stall the whole
    program; :func:`symmetric_eigh` would only carry the NaN along.  Call it on every
    matrix a traced program decomposes that is not finite by construction, and mark
    what comes out with ``ok``.
    """
    ok = jnp.all(jnp.isfinite(a))
    return jnp.where(ok, a, jnp.eye(a.shape[-2], a.shape[-1], dtype=a.dtype)), ok


def _round_robin(m: int) -> tuple[np.ndarray, np.ndarray]:
    """``(p, q)``, each (m - 1, m / 2): the round-robin ("chess tournament") schedule of
    an even ``m``: in each of the ``m - 1`` rounds every index meets one other, and over
    all rounds every pair meets exactly once (one Jacobi sweep)."""
    players = list(range(m))
    p, q = [], []
    for _ in range(m - 1):
        pairs = [(players[i], players[m - 1 - i]) for i in range(m // 2)]
        p.append([min(a, b) for a, b in pairs])
        q.append([max(a, b) for a, b in pairs])
        players = [players[0], players[-1]] + players[1:-1]
    return np.asarray(p, np.int32), np.asarray(q, np.int32)


def symmetric_eigh(a: jnp.ndarray, sweeps: int = 10) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(eigenvalues (n,) ascending, eigenvectors (n, n) as columns)`` of one symmetric
    ``a`` (n, n), by Jacobi rotations in parallel (round-robin) order: ``sweeps`` passes,
    each of ``n - 1`` rounds (``n`` padded to even) that rotate ``n / 2`` disjoint pairs at
    once.

    Why not ``jnp.linalg.eigh``: on CPU a batch of them is one LAPACK call that splits the
    batch over XLA's intra-op thread pool and blocks until the pieces are done.  Two such
    calls running at once on a 2-core pool (two independent ``eigh`` in one program, each
    vmapped over lanes) left both workers waiting for pieces that no worker was free to
    run: the fitting program never returned (seen in CI, and here, with gdb:
    ``lapack_dsyevd_ffi -> ParallelBatchMap -> BlockingCounter::Wait`` on both workers).
    Elementwise rotations have no such call.  Jacobi converges quadratically; for the
    n <= 12 matrices here 10 sweeps reach double precision (tested against LAPACK), and
    it is accurate for the small eigenvalues the identifiability test reads.

    Why round-robin: disjoint rotations commute, so a round is one rotation matrix
    ``J`` and ``A <- J^T A J`` (exact: ``J`` has two entries per column), and the loop body
    is one round whatever ``n``.  Unrolling a cyclic sweep's ``n (n - 1) / 2`` rotations
    instead made the fitting programs compile slower (figures: benchmarks/README.md,
    cinfer_jax.core.linalg).
    Needs a finite ``a`` (see :func:`finite_or_identity`).
    """
    n = a.shape[-1]
    m = n + n % 2  # an odd size gets one decoupled padding index (never rotated: a_pq = 0)
    a = jnp.zeros((m, m), a.dtype).at[:n, :n].set(0.5 * (a + a.T))
    tiny = jnp.finfo(a.dtype).tiny
    p_table, q_table = (jnp.asarray(t) for t in _round_robin(m))
    rounds = m - 1

    def one_round(i, carry):
        a, v = carry
        p, q = p_table[i % rounds], q_table[i % rounds]  # constant tables, one row per round
        apq, app, aqq = a[p, q], a[p, p], a[q, q]
        rotate = jnp.abs(apq) > tiny
        tau = (aqq - app) / (2.0 * jnp.where(rotate, apq, 1.0))
        t = jnp.where(tau >= 0.0, 1.0, -1.0) / (jnp.abs(tau) + jnp.sqrt(1.0 + tau * tau))
        t = jnp.where(rotate & jnp.isfinite(t), t, 0.0)
        c = 1.0 / jnp.sqrt(1.0 + t * t)
        s = t * c
        rot = jnp.eye(m, dtype=a.dtype).at[p, p].set(c).at[q, q].set(c).at[p, q].set(s).at[q, p].set(-s)
        a = rot.T @ a @ rot
        return 0.5 * (a + a.T), v @ rot

    a, v = jax.lax.fori_loop(0, sweeps * rounds, one_round, (a, jnp.eye(m, dtype=a.dtype)))
    lam = jnp.diagonal(a)[:n]
    order = jnp.argsort(lam)
    return lam[order], v[:n, :n][:, order]

"""Fixed-b critical values of the Bartlett-kernel HAC Wald statistic, by simulation.

    python experiments/fixed_b_table.py [--samples 500] [--reps 40000] [--seed 0]

For ``q`` = 1, 2, 3 and each bandwidth share ``b`` of :data:`GRID`, the 95 % quantile of

    W = n xbar^T Omega^-1 xbar,   Omega = the Bartlett HAC (Newey-West) of the demeaned
                                          series, bandwidth L = b n - 1 (weights vanish at b n)

over ``reps`` series of ``n`` iid ``N(0, I_q)`` samples: Kiefer and Vogelsang's (2005)
fixed-b limit (the HAC estimate's bias and noise at a bandwidth that is a fixed share of
the samples), which the chi-square values ignore.  For ``q = 1`` it reproduces their
published polynomial ``c(b)^2`` (``tests/test_uncertainty.py`` checks the table against
it); ``q = 2, 3`` grow faster, which the polynomial's square does not give.  The printed
table is :data:`cinfer_jax.fitting.uncertainty.FIXED_B_95`.
"""

from __future__ import annotations

import argparse

import numpy as np

GRID = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)


def bartlett_hac(u: np.ndarray, lag: int) -> np.ndarray:
    """(R, q, q) Bartlett HAC of demeaned series ``u (R, n, q)`` (window sums, as
    :func:`cinfer_jax.fitting.uncertainty.hac_meat`), divided by ``n``."""
    reps, n, q = u.shape
    csum = np.concatenate([np.zeros((reps, 1, q)), np.cumsum(u, axis=1)], axis=1)
    starts = np.arange(-n, n)
    sums = csum[:, np.clip(starts + lag + 1, 0, n)] - csum[:, np.clip(starts, 0, n)]
    return np.einsum("rti,rtj->rij", sums, sums) / (lag + 1) / n


def critical_value(q: int, b: float, n: int, reps: int, rng: np.random.Generator, chunk: int = 2000) -> float:
    lag = max(int(round(b * n)) - 1, 0)
    stats = []
    for start in range(0, reps, chunk):
        x = rng.standard_normal((min(chunk, reps - start), n, q))
        mean = x.mean(axis=1, keepdims=True)
        omega = bartlett_hac(x - mean, lag)
        z = np.sqrt(n) * mean[:, 0, :]
        stats.append(np.einsum("ri,rij,rj->r", z, np.linalg.inv(omega), z))
    return float(np.quantile(np.concatenate(stats), 0.95))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--reps", type=int, default=40000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    print(f"GRID = {GRID}")
    for q in (1, 2, 3):
        row = [critical_value(q, b, args.samples, args.reps, rng) for b in GRID]
        print(f"{q}: ({', '.join(f'{v:.3f}' for v in row)}),", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Velocities from recorded poses (NumPy; runs once per recording, outside jit).

Recordings carry no velocities, and finite differences of 120 Hz motion capture are
mostly noise (0.3 mm at 120 Hz is ~50 mm/s).  We fit a local quadratic to each window of
``window`` samples (a Savitzky-Golay filter on the actual time stamps, so uneven sampling
is handled) and take its slope; windows are shifted inward at the ends.  The default
window of 0.2 s (25 samples at 120 Hz) reduces 0.3 mm / 0.3 deg noise to about 1 mm/s
and 0.02 rad/s while keeping hand motions of a few hertz.

Angular velocity (world frame) is ``omega = 2 (q_dot (x) conj(q))_vec`` after the quaternion
signs have been made continuous (``q`` and ``-q`` are one rotation; a recording may flip
between them).
"""

from __future__ import annotations

import numpy as np

DEFAULT_WINDOW_S = 0.2


def continuous_quaternions(quat: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions have a non-negative dot product (N, 4)."""
    quat = np.array(quat, dtype=float, copy=True)
    if len(quat) == 0:
        return quat
    dots = np.einsum("ij,ij->i", quat[1:], quat[:-1])
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))])
    return quat * flips[:, None]


def window_samples(time: np.ndarray, window_s: float = DEFAULT_WINDOW_S) -> int:
    """Odd window length in samples for a window of ``window_s`` seconds."""
    if len(time) < 2:
        return 1
    dt = float(np.median(np.diff(time)))
    n = int(round(window_s / dt)) if dt > 0 else 3
    n = max(3, n | 1)  # odd, at least 3
    return min(n, len(time) if len(time) % 2 else len(time) - 1)


UNIFORM_TOLERANCE = 1e-3  # steps within this fraction of the median: one kernel for all interior samples
_CHUNK = 8192  # samples per vectorised block (bounded memory, cache-friendly)


def _savgol_at(time: np.ndarray, values: np.ndarray, window: int, order: int, ev: np.ndarray,
               deriv: int = 1) -> np.ndarray:
    """Local-polynomial ``deriv``-th derivatives (0: the value, 1: the slope) at the sample
    indices ``ev``, windows shifted inward at the ends."""
    n, half = len(time), window // 2
    starts = np.clip(ev - half, 0, n - window)
    idx = starts[:, None] + np.arange(window)[None, :]  # (E, W)
    dt = time[idx] - time[ev][:, None]  # (E, W), centred on the evaluation sample
    scale = np.maximum(np.abs(dt).max(axis=1, keepdims=True), 1e-12)
    x = dt / scale  # conditioned design
    design = x[:, :, None] ** np.arange(order + 1)[None, None, :]  # (E, W, P)
    gram = np.einsum("nwp,nwq->npq", design, design)
    rhs = np.einsum("nwp,nwd->npd", design, values[idx])
    coef = np.linalg.solve(gram, rhs)  # (E, P, D)
    return coef[:, deriv, :] / scale**deriv


def savgol_derivative(time: np.ndarray, values: np.ndarray, window: int, order: int = 2,
                      deriv: int = 1) -> np.ndarray:
    """Slope (``deriv=1``) or value (``deriv=0``) of a local polynomial fit at every
    sample: (N,), (N, D) -> (N, D).

    Evaluated in blocks of samples; where the sampling is uniform (every step within
    ``UNIFORM_TOLERANCE`` of the median) the interior samples share one kernel and the
    fit is a convolution (10^6 samples in well under a second)."""
    n = len(time)
    values = np.asarray(values, dtype=float).reshape(n, -1)
    if n < 2:
        return np.zeros_like(values)
    window = max(2, min(window, n))
    order = min(order, window - 1)
    half = window // 2
    out = np.empty_like(values)
    steps = np.diff(time)
    step = float(np.median(steps))
    if n > 2 * window and step > 0 and float(np.abs(steps - step).max()) <= UNIFORM_TOLERANCE * step:
        grid = (np.arange(window) - half) * step
        kernel = _savgol_at(grid, np.eye(window), window, order, np.array([half]), deriv)[0]  # weights (W,)
        for d in range(values.shape[1]):
            out[half:n - (window - 1 - half), d] = np.convolve(values[:, d], kernel[::-1], mode="valid")
        edges = np.concatenate([np.arange(half), np.arange(n - (window - 1 - half), n)])
        out[edges] = _savgol_at(time, values, window, order, edges, deriv)
        return out
    for a in range(0, n, _CHUNK):
        ev = np.arange(a, min(n, a + _CHUNK))
        out[ev] = _savgol_at(time, values, window, order, ev, deriv)
    return out


def estimate_velocities(time: np.ndarray, position: np.ndarray, quat: np.ndarray,
                        window_s: float = DEFAULT_WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """``(v, omega)`` (N, 3) world frame from positions (N, 3) and scalar-first unit
    quaternions (N, 4)."""
    window = window_samples(time, window_s)
    quat = continuous_quaternions(quat)
    velocity = savgol_derivative(time, position, window)
    return velocity, angular_velocity_from_rates(quat, savgol_derivative(time, quat, window))


def smooth_poses(time: np.ndarray, position: np.ndarray, quat: np.ndarray,
                 window_s: float = DEFAULT_WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """The poses of the same local quadratic fits the velocities are the slopes of:
    positions (N, 3) and unit scalar-first quaternions (N, 4), each with the sign of the
    input quaternion at its sample (fitted on sign-continuous quaternions).

    Used where a pose is a *regressor* of the wrench (the constraint Jacobians, the
    friction rule; :mod:`cinfer_jax.fitting.objectives`): there, measurement noise in the pose
    biases the fit (errors in variables), and the fit's value has ~0.3x the noise of one
    sample (0.2 s window at 120 Hz) while following hand motion of a few hertz."""
    quat = np.asarray(quat, dtype=float)
    if len(time) < 2:
        return np.asarray(position, dtype=float).copy(), quat.copy()
    window = window_samples(time, window_s)
    q = savgol_derivative(time, continuous_quaternions(quat), window, deriv=0)
    q /= np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    q *= np.where(np.einsum("ij,ij->i", q, quat) < 0.0, -1.0, 1.0)[:, None]  # a model's Phi may read q's sign
    return savgol_derivative(time, position, window, deriv=0), q


def angular_velocity_from_rates(quat: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """World-frame ``omega = 2 vec(q_dot (x) conj(q))`` (N, 3) from quaternions and their rates (N, 4)."""
    w, e = quat[:, :1], quat[:, 1:]
    wd, ed = qdot[:, :1], qdot[:, 1:]
    return 2.0 * (w * ed - wd * e - np.cross(ed, e))

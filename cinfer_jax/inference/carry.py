r"""A loaded carry as a wrench hypothesis: free motion while holding a load.

The paper's null hypothesis rejects a force run that no constraint explains, "e.g.
carrying an object while accelerating" (Section VII).  Where the changepoint search
(:mod:`cinfer_jax.inference.changepoint`) cuts a force run, that is not enough: a carry
has no constraint behind it, so over a short piece *some* candidate fits least badly
(any smooth path is locally a circle, and a load's weight is a force along its axis),
and the search cuts the carry where different models fit its parts least badly.  Those
fragments then pass the null hypothesis one by one (on the espresso study, 0.6-1 s
pieces of a lifted cup's carry kept as axial-relaxed; figures: benchmarks/README.md,
cinfer_jax.inference.carry).

So the search also scores every window by this hypothesis, in the same unit as the
constraint models' costs.  In world axes, about the tracked origin (the recording's
wrench, :class:`cinfer_jax.data.demonstration.Demonstration`)::

    F_i = f_0 + m a_i                  (a load's weight and inertia: f_0 = m g, any direction)
    N_i = (R_i c) x F_i                (the load hangs at body point c from the origin)

with ``a_i`` the acceleration of the tracked origin (second derivative of the same local
quadratic fits the velocities are the slopes of, :mod:`cinfer_jax.data.velocity`),
``R_i`` the body-to-world rotation.  Neither the gravity direction nor the sign
convention of the sensor is assumed: ``f_0`` (3) and ``m`` (1) are free, and ``c`` (3)
in body axes.  Both parts are linear in their parameters given the other, so the fit is
closed form: weighted least squares, reweighted by the same Cauchy weights
``1 / (1 + E_i)`` as the constraint fits' IRLS, with the per-sample error
``E_i = |F_i - F^_i|^2 / s_F^2 + |N_i - N^_i|^2 / s_M^2`` in the recording's effective
force and moment scales (:func:`cinfer_jax.fitting.objectives.effective_scales`), and no
kinematic term: a carry constrains no motion.

Why this does not explain a constraint away: a sliding contact's friction turns with the
velocity and its reaction with the pose, and a hand's push is neither constant nor
proportional to the acceleration, so a constraint's wrench is not one constant force
plus inertia (a frictionless contact pushed with a constant force would be, and is
indeed indistinguishable from a load by its wrench).  It is only a *segmentation* cost:
whether a piece is a constraint is still decided by the selection and the null
hypothesis (:mod:`cinfer_jax.inference.segmentation`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cinfer_jax.data.velocity import savgol_derivative, window_samples

__all__ = ["CarryFit", "CarryData", "fit_carry", "fit_carry_windows", "carry_errors"]


@dataclass(frozen=True)
class CarryData:
    """What the carry hypothesis reads of a recording, world axes: force (N, 3) N,
    moment (N, 3) N m about the tracked origin, acceleration (N, 3) m/s^2 of the origin,
    rotation (N, 3, 3) body to world."""

    force: np.ndarray
    moment: np.ndarray
    acceleration: np.ndarray
    rotation: np.ndarray

    @classmethod
    def of(cls, demo) -> "CarryData":
        """From a :class:`~cinfer_jax.data.demonstration.Demonstration` (computed once per
        recording; slice with ``data[a:b]``)."""
        window = window_samples(demo.time)
        # The local quadratic's second coefficient is half the second derivative (a
        # recording too short for a quadratic has no acceleration to speak of).
        accel = (2.0 * savgol_derivative(demo.time, demo.position, max(window, 3), order=2, deriv=2)
                 if len(demo) >= 3 else np.zeros_like(np.asarray(demo.position, float)))
        return cls(np.asarray(demo.force, float), np.asarray(demo.moment, float), accel, _rotations(demo.quat))

    def __getitem__(self, index) -> "CarryData":
        return CarryData(self.force[index], self.moment[index], self.acceleration[index], self.rotation[index])

    def __len__(self) -> int:
        return len(self.force)


def _rotations(quat) -> np.ndarray:
    """(N, 3, 3) body-to-world rotations of scalar-first quaternions (N, 4) ``(w, x, y, z)``,
    :func:`cinfer_jax.core.geometry.rotation_matrix`'s formula in numpy.  Why not that
    function under ``jax.vmap``: called eagerly it built its small programs in every
    process, ~0.7 s of a warm espresso ``infer`` (figures: docs/performance.md)."""
    q = np.asarray(quat, float)
    e0, e = q[:, 0], q[:, 1:]
    skew = np.zeros((len(q), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -e[:, 2], e[:, 1], -e[:, 0]
    skew -= np.swapaxes(skew, 1, 2)
    return ((e0 * e0 - np.sum(e * e, axis=1))[:, None, None] * np.eye(3) + 2.0 * e[:, :, None] * e[:, None, :]
            + 2.0 * e0[:, None, None] * skew)


@dataclass(frozen=True)
class CarryFit:
    """``force0`` (3,) N world, ``mass`` kg (signed: the sensor's convention is not
    assumed), ``load_body`` (3,) m, the load's point in body axes."""

    force0: np.ndarray
    mass: float
    load_body: np.ndarray


def _errors(force0, mass, load_body, data: CarryData, force_scale: float, moment_scale: float) -> np.ndarray:
    """``(..., N)`` errors ``E_i`` of carry parameters ``force0 (..., 3)``, ``mass (...)``,
    ``load_body (..., 3)`` on ``data`` whose arrays lead with the same ``...``."""
    force = force0[..., None, :] + np.asarray(mass)[..., None, None] * data.acceleration
    moment = np.cross(np.einsum("...nij,...j->...ni", data.rotation, load_body), force)
    return (np.sum((data.force - force) ** 2, axis=-1) / force_scale**2
            + np.sum((data.moment - moment) ** 2, axis=-1) / moment_scale**2)


def carry_errors(fit: CarryFit, data: CarryData, force_scale: float, moment_scale: float) -> np.ndarray:
    """(N,) per-sample errors ``E_i`` of the carry hypothesis (module docstring)."""
    return _errors(fit.force0, fit.mass, fit.load_body, data, force_scale, moment_scale)


def _weighted_lstsq(design: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """argmin sum_i w_i |A_i x - b_i|^2 for ``design`` (W, N, 3, P), ``target`` (W, N, 3),
    ``weights`` (W, N), per leading ``W``: the normal equations with their columns
    equilibrated, solved by a batched eigen-decomposition; directions with a singular
    value under 1e-7 of the largest (``lstsq``'s cut-off, squared at float precision)
    are left out, the minimum-norm solution where the window is degenerate (no load, no
    motion).  Why not a batched SVD of the stacked rows: it cost several times as much
    for the same solution (figures: docs/performance.md)."""
    root = np.sqrt(weights)[..., None, None]
    a = (root * design).reshape(design.shape[0], -1, design.shape[-1])
    b = (root[..., 0] * target).reshape(design.shape[0], -1, 1)
    at = np.swapaxes(a, 1, 2)
    normal, rhs = at @ a, (at @ b)[..., 0]
    cols = np.sqrt(np.einsum("wpp->wp", normal))
    cols = np.where(cols > 1e-12 * np.max(cols, axis=1, keepdims=True), cols, 1.0)
    lam, vec = np.linalg.eigh(normal / (cols[:, :, None] * cols[:, None, :]))
    keep = lam > 1e-14 * np.max(lam, axis=1, keepdims=True)
    inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
    return np.einsum("wpk,wk,wqk,wq->wp", vec, inv, vec, rhs / cols) / cols


def _fit_batched(data: CarryData, mask: np.ndarray, force_scale: float, moment_scale: float, iterations: int):
    """``(force0 (W, 3), mass (W,), load_body (W, 3), errors (W, N))`` of windows padded
    to one length (``data`` arrays ``(W, N, ...)``, ``mask (W, N)`` 1 on real samples)."""
    shape = data.acceleration.shape[:2]
    force_design = np.concatenate([np.broadcast_to(np.eye(3), shape + (3, 3)), data.acceleration[..., None]], axis=-1)
    weights = mask.astype(float)
    for _ in range(iterations + 1):
        coef = _weighted_lstsq(force_design, data.force, weights)
        force0, mass = coef[:, :3], coef[:, 3]
        predicted = force0[:, None, :] + mass[:, None, None] * data.acceleration
        # N_i = (R_i c) x F_i = sum_j c_j (R_i e_j) x F_i: linear in c.
        design = np.stack([np.cross(data.rotation[..., :, j], predicted) for j in range(3)], axis=-1)
        load = _weighted_lstsq(design, data.moment, weights)
        errors = _errors(force0, mass, load, data, force_scale, moment_scale)
        weights = mask / (1.0 + errors)
    return force0, mass, load, errors


def fit_carry(data: CarryData, force_scale: float, moment_scale: float, iterations: int = 3) -> CarryFit:
    """The robust closed-form fit of the carry hypothesis to ``data`` (module docstring):
    ``iterations`` reweightings with Cauchy weights ``1 / (1 + E_i)``."""
    batched = CarryData(*(x[None] for x in (data.force, data.moment, data.acceleration, data.rotation)))
    force0, mass, load, _ = _fit_batched(batched, np.ones((1, len(data))), force_scale, moment_scale, iterations)
    return CarryFit(force0[0], float(mass[0]), load[0])


def fit_carry_windows(data: CarryData, windows, force_scale: float, moment_scale: float, iterations: int = 3,
                      chunk: int = 64) -> tuple[list[CarryFit], np.ndarray]:
    """:func:`fit_carry` of many windows ``[a, b)`` of one recording's ``data`` and each
    fit's mean Cauchy loss ``mean_i log(1 + E_i)`` over its window, in batched numpy
    (windows of similar length padded together, ``chunk`` at a time).

    Why: the changepoint search scores thousands of windows of a long recording by this
    hypothesis, and one at a time the Python and LAPACK call overhead was ~3 ms a window
    (figures: docs/performance.md)."""
    windows = [(int(a), int(b)) for a, b in windows]
    fits: list = [None] * len(windows)
    losses = np.zeros(len(windows))
    order = sorted(range(len(windows)), key=lambda w: windows[w][1] - windows[w][0])
    for start in range(0, len(order), chunk):
        part = order[start:start + chunk]
        size = max(windows[w][1] - windows[w][0] for w in part)
        offsets = np.arange(size)
        lo = np.array([windows[w][0] for w in part])
        hi = np.array([windows[w][1] for w in part])
        mask = (lo[:, None] + offsets[None, :] < hi[:, None]).astype(float)
        idx = np.minimum(lo[:, None] + offsets[None, :], hi[:, None] - 1)
        force0, mass, load, errors = _fit_batched(data[idx], mask, force_scale, moment_scale, iterations)
        mean = np.sum(mask * np.log1p(errors), axis=1) / np.sum(mask, axis=1)
        for j, w in enumerate(part):
            fits[w], losses[w] = CarryFit(force0[j], float(mass[j]), load[j]), mean[j]
    return fits, losses

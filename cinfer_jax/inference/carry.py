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

import jax
import numpy as np

from cinfer_jax.core.geometry import rotation_matrix
from cinfer_jax.data.velocity import savgol_derivative, window_samples

__all__ = ["CarryFit", "CarryData", "fit_carry", "carry_errors"]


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
        rot = np.asarray(jax.vmap(rotation_matrix)(np.asarray(demo.quat)))
        return cls(np.asarray(demo.force, float), np.asarray(demo.moment, float), accel, rot)

    def __getitem__(self, index) -> "CarryData":
        return CarryData(self.force[index], self.moment[index], self.acceleration[index], self.rotation[index])

    def __len__(self) -> int:
        return len(self.force)


@dataclass(frozen=True)
class CarryFit:
    """``force0`` (3,) N world, ``mass`` kg (signed: the sensor's convention is not
    assumed), ``load_body`` (3,) m, the load's point in body axes."""

    force0: np.ndarray
    mass: float
    load_body: np.ndarray


def _predict(fit: CarryFit, data: CarryData) -> tuple[np.ndarray, np.ndarray]:
    force = fit.force0[None, :] + fit.mass * data.acceleration
    return force, np.cross(data.rotation @ fit.load_body, force)


def carry_errors(fit: CarryFit, data: CarryData, force_scale: float, moment_scale: float) -> np.ndarray:
    """(N,) per-sample errors ``E_i`` of the carry hypothesis (module docstring)."""
    force, moment = _predict(fit, data)
    return (np.sum((data.force - force) ** 2, axis=1) / force_scale**2
            + np.sum((data.moment - moment) ** 2, axis=1) / moment_scale**2)


def _weighted_lstsq(design: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """argmin sum_i w_i |A_i x - b_i|^2 for ``design`` (N, 3, P), ``target`` (N, 3)."""
    root = np.sqrt(weights)[:, None, None]
    a = (root * design).reshape(-1, design.shape[-1])
    b = (root[..., 0] * target).reshape(-1)
    return np.linalg.lstsq(a, b, rcond=1e-10)[0]  # minimum norm where degenerate (no load, no motion)


def fit_carry(data: CarryData, force_scale: float, moment_scale: float, iterations: int = 3) -> CarryFit:
    """The robust closed-form fit of the carry hypothesis to ``data`` (module docstring):
    ``iterations`` reweightings with Cauchy weights ``1 / (1 + E_i)``."""
    n = len(data)
    force_design = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), data.acceleration[:, :, None]], axis=2)
    weights = np.ones(n)
    for _ in range(iterations + 1):
        coef = _weighted_lstsq(force_design, data.force, weights)
        force0, mass = coef[:3], float(coef[3])
        predicted = force0[None, :] + mass * data.acceleration
        # N_i = (R_i c) x F_i = sum_j c_j (R_i e_j) x F_i: linear in c.
        design = np.stack([np.cross(data.rotation[:, :, j], predicted) for j in range(3)], axis=2)
        load = _weighted_lstsq(design, data.moment, weights)
        fit = CarryFit(force0, mass, load)
        weights = 1.0 / (1.0 + carry_errors(fit, data, force_scale, moment_scale))
    return fit

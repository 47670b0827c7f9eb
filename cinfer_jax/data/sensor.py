"""Wrench sensor compensation: a sensor not at the tracked origin, a constant bias and the
tool's weight (NumPy, once per recording, before fitting).

A force/torque sensor reports ``(F_s, N_s)`` in its own axes about its own origin.  With
the sensor's fixed pose in the body frame ``sensor_pose = (p, q_s)`` (position and
scalar-first quaternion, the sensor's origin and axes in the body frame), a constant
bias ``b = (b_F, b_N)`` (sensor axes) and a tool of mass ``m`` with centre of mass ``c``
(sensor frame) hanging below it::

    F_s = F_c + b_F + m g_s,            g_s = A(q_s)^T A(q)^T g,   g = (0, 0, -9.81)
    N_s = N_c + b_N + c x (m g_s)

where ``(F_c, N_c)`` is the contact wrench in sensor axes about the sensor origin.  The
compensated wrench at the body origin in body axes is ``F = A(q_s) F_c`` and
``N = A(q_s) N_c + p x F`` (``N_body = N_sensor + p x F``), then rotated to world axes.

``bias="auto"`` estimates ``b_F`` and ``m`` (when not given) by least squares from the
free-space samples, then ``b_N`` and ``c``: the standard F/T calibration, which needs
several orientations (the gravity direction in sensor axes must span 3-D for ``c`` and
must vary for ``m`` to be told from ``b_F``).  Free-space samples are found
iteratively: the samples whose residual under the current estimate is below
``max(0.5 N, 3 x median)`` (contact forces are large and orientation-independent).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from cinfer_jax.data.demonstration import rotate_wrench

GRAVITY = np.array([0.0, 0.0, -9.81])


class CompensationWarning(UserWarning):
    """The free-space samples cannot determine the requested estimate."""


def _rot(q: np.ndarray) -> np.ndarray:
    """(..., 4) scalar-first quaternions -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def parse_pose(text: str) -> tuple:
    """``"x,y,z,qw,qx,qy,qz"`` -> a 7-tuple (one-line ValueError otherwise)."""
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        raise ValueError(f"sensor pose must be x,y,z,qw,qx,qy,qz numbers, got {text!r}") from None
    if len(values) != 7 or not np.all(np.isfinite(values)) or abs(np.linalg.norm(values[3:]) - 1.0) > 1e-3:
        raise ValueError(f"sensor pose must be 7 finite numbers x,y,z,qw,qx,qy,qz with a unit quaternion, got {text!r}")
    return values


def parse_vector(text: str, name: str = "vector") -> tuple:
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not np.all(np.isfinite(values)):
        raise ValueError(f"{name} must be three numbers x,y,z, got {text!r}")
    return values


@dataclass(frozen=True)
class SensorSetup:
    """How the wrench was measured.  ``sensor_pose``: (x, y, z, qw, qx, qy, qz), the sensor
    in the body frame (None: at the body origin, body axes).  ``bias``: None/"none", a
    6-tuple (sensor axes), or "auto".  ``tool_mass`` (kg) and ``tool_com`` (m, sensor
    frame): the tool's weight (None with ``bias="auto"``: estimated)."""

    sensor_pose: tuple | None = None
    bias: object = None
    tool_mass: float | None = 0.0
    tool_com: tuple | None = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.sensor_pose is not None:
            object.__setattr__(self, "sensor_pose", parse_pose(",".join(str(v) for v in self.sensor_pose)))
        if isinstance(self.bias, str):
            if self.bias not in ("auto", "none"):
                raise ValueError(f"bias must be 'auto', 'none' or six numbers, got {self.bias!r}")
        elif self.bias is not None:
            b = tuple(float(v) for v in self.bias)
            if len(b) != 6:
                raise ValueError(f"bias must have six values (fx, fy, fz, mx, my, mz), got {len(b)}")
            object.__setattr__(self, "bias", b)

    @property
    def identity(self) -> bool:
        return self.sensor_pose is None and self.bias in (None, "none") and not self.tool_mass

    def _sensor(self):
        if self.sensor_pose is None:
            return np.zeros(3), np.eye(3)
        return np.asarray(self.sensor_pose[:3]), _rot(np.asarray(self.sensor_pose[3:]))

    def gravity_sensor(self, quat: np.ndarray) -> np.ndarray:
        """(N, 3) gravity (per kg) in sensor axes."""
        _, rs = self._sensor()
        g_body = np.einsum("nji,j->ni", _rot(quat), GRAVITY)
        return g_body @ rs  # rs^T g_body, row-wise

    def measure(self, quat, force_world, moment_world):
        """What the sensor reports (sensor axes, about its origin, biased, with the tool
        weight) for a contact wrench at the body origin in world axes (synthetic data)."""
        p, rs = self._sensor()
        rot = _rot(quat)
        f_body = np.einsum("nji,nj->ni", rot, force_world)
        n_body = np.einsum("nji,nj->ni", rot, moment_world)
        f_s = f_body @ rs
        n_s = (n_body - np.cross(p, f_body)) @ rs
        bias = np.zeros(6) if self.bias in (None, "none", "auto") else np.asarray(self.bias)
        w = (self.tool_mass or 0.0) * self.gravity_sensor(quat)
        return f_s + bias[:3] + w, n_s + bias[3:] + np.cross(np.asarray(self.tool_com or (0, 0, 0)), w)

    def compensate(self, quat, force_s, moment_s, free=None):
        """``(force_world, moment_world, report)``: the contact wrench at the body origin
        in world axes from sensor readings (N, 3) x 2; ``report`` has the bias and tool
        weight used (estimated with ``bias="auto"``)."""
        force_s, moment_s = np.asarray(force_s, dtype=float), np.asarray(moment_s, dtype=float)
        g = self.gravity_sensor(quat)
        report = {}
        if self.bias == "auto":
            b, mass, com, report = estimate_bias_weight(g, force_s, moment_s, self.tool_mass, self.tool_com, free)
        else:
            b = np.zeros(6) if self.bias in (None, "none") else np.asarray(self.bias)
            mass, com = float(self.tool_mass or 0.0), np.asarray(self.tool_com or (0.0, 0.0, 0.0), dtype=float)
        report.update({"bias": [float(x) for x in b], "tool_mass": float(mass), "tool_com": [float(x) for x in com],
                       "sensor_pose": None if self.sensor_pose is None else list(self.sensor_pose)})
        w = mass * g
        f_c = force_s - b[:3] - w
        n_c = moment_s - b[3:] - np.cross(com, w)
        p, rs = self._sensor()
        f_b = f_c @ rs.T
        n_b = n_c @ rs.T + np.cross(p, f_b)
        rot = _rot(quat)
        return np.einsum("nij,nj->ni", rot, f_b), np.einsum("nij,nj->ni", rot, n_b), report


def _lstsq(a, b):
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    return sol


def estimate_bias_weight(g, force_s, moment_s, mass=None, com=None, free=None, iterations: int = 4):
    """Least-squares bias ``(b_F, b_N)``, tool mass and centre of mass from free-space
    samples (see module docstring).  ``g`` (N, 3): gravity per kg in sensor axes.
    Returns ``(bias (6,), mass, com (3,), report)``; warns (:class:`CompensationWarning`)
    when the orientations cannot determine the estimate."""
    n = len(g)
    use = np.ones(n, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    report = {"determinable": True}
    est_mass = mass is None
    est_com = com is None or est_mass
    spread = np.linalg.svd(g[use] - g[use].mean(0), compute_uv=False) / np.sqrt(max(use.sum(), 1)) \
        if use.sum() > 3 else np.zeros(3)
    if est_mass and spread[0] < 0.5:  # gravity direction must vary (m/s^2)
        warnings.warn("bias auto: the free-space samples barely change orientation; the tool mass cannot be told "
                      "from the force bias (give --tool-mass)", CompensationWarning, stacklevel=3)
        report["determinable"] = False
    if est_com and spread[1] < 0.5:
        warnings.warn("bias auto: free-space orientations do not span enough directions to locate the tool's centre "
                      "of mass (give --tool-com)", CompensationWarning, stacklevel=3)
        report["determinable"] = False
    for _ in range(iterations):
        if est_mass:
            a = np.concatenate([np.tile(np.eye(3), (use.sum(), 1)), g[use].reshape(-1, 1)], axis=1)
            sol = _lstsq(a, force_s[use].reshape(-1))
            b_f, m = sol[:3], float(sol[3])
        else:
            m = float(mass)
            b_f = np.mean(force_s[use] - m * g[use], axis=0)
        w = m * g
        if est_com:
            # N_s = b_N + c x w = b_N - skew(w) c
            sk = np.zeros((n, 3, 3))
            sk[:, 0, 1], sk[:, 0, 2], sk[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
            sk[:, 1, 0], sk[:, 2, 0], sk[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
            a = np.concatenate([np.tile(np.eye(3), (use.sum(), 1)), -sk[use].reshape(-1, 3)], axis=1)
            sol = _lstsq(a, moment_s[use].reshape(-1))
            b_n, c = sol[:3], sol[3:]
        else:
            c = np.asarray(com, dtype=float)
            b_n = np.mean(moment_s[use] - np.cross(c, w[use]), axis=0)
        resid = np.linalg.norm(force_s - b_f - w, axis=1)
        cut = max(0.5, 3.0 * float(np.median(resid)))
        new = resid < cut if free is None else use
        if new.sum() < 8 or np.array_equal(new, use):
            break
        use = new
    report["free_samples"] = int(use.sum())
    return np.concatenate([b_f, b_n]), m, np.asarray(c), report


def compensate(demo, setup: SensorSetup):
    """``(Demonstration, report)``: ``demo``'s wrench read as the sensor's raw output (the
    demo loaded with ``wrench_frame="body"``: sensor axes about the sensor origin) and
    compensated by ``setup``; velocities kept."""

    f_s, n_s = rotate_wrench(demo.quat, demo.force, demo.moment, to="body")
    force, moment, report = setup.compensate(demo.quat, f_s, n_s)
    return replace(demo, force=force, moment=moment), report

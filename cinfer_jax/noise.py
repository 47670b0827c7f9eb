"""A noise model per recording: robust estimates of the measurement noise (NumPy, once
per recording, outside jit).

A recording mixes contact, free space and pauses, and the motion is slow compared with
the sampling rate.  Each estimate is therefore taken from **fourth differences** of the
samples, ``x[i-2] - 4 x[i-1] + 6 x[i] - 4 x[i+1] + x[i+2]``: white noise of standard
deviation ``s`` gives ``sqrt(70) s`` there, while a smooth signal (a hand motion of a few
hertz at 120 Hz, a slowly varying contact force) contributes almost nothing; the scale
of the differences is the median absolute deviation (x 1.4826), so the occasional jump
(contact made or broken, a tracking glitch) does not count.

* position (m) and orientation (rad, a rotation-vector component) per axis;
* force (N) and moment (N m) per axis;
* linear and angular **velocity** noise per axis: the position/orientation noise through
  the velocity estimator's own filter (:mod:`cinfer_jax.velocity`, the local-quadratic
  slope kernel at the recording's median sampling step), i.e. what the estimated
  velocity of a body at rest scatters by.

From it follow the objective scales, metric floors, tally thresholds and the friction
rest gate, each ``max(paper value, multiple x estimate)`` (see :data:`MULTIPLES`), so
data at the synthetic default noise (0.3 mm, 0.3 deg, 0.05 N, 0.005 N m) behaves exactly
as with the paper's constants and noisier data gets proportionally wider ones.  The
estimate travels to compiled programs as an **array inside the sample batch**
(``SampleBatch.noise``), so a second recording with other noise reuses the program.
"""

from __future__ import annotations

import weakref
from dataclasses import asdict, dataclass

import numpy as np

from cinfer_jax.velocity import DEFAULT_WINDOW_S, _savgol_at, continuous_quaternions, window_samples

_D4 = np.array([1.0, -4.0, 6.0, -4.0, 1.0])
_D4_NORM = float(np.sqrt(np.sum(_D4**2)))  # sqrt(70)
MAD_TO_SIGMA = 1.4826

# Multiples of the per-axis noise estimate, each used as max(paper constant, multiple x sigma).
MULTIPLES = {
    # length/angle: the kinematic rows' scales without the effective-variance form; with it
    # (ObjectiveScales.adaptive) the rows are whitened by the pose noise itself
    # (cinfer_jax.objectives.kinematic_rows) and these only convert angular rows to metres
    # in the reported K_error.
    "length_scale": 2.5,  # objective: 1 mm is ~3.3 x the synthetic 0.3 mm
    "angle_scale": 2.5,  # objective: 1 deg
    "force_scale": 4.0,  # objective: 0.3 N (sensor noise plus friction-direction error)
    "moment_scale": 4.0,  # objective: 0.03 N m
    "force_floor": 2.0,  # metrics: 0.15 N
    "moment_floor": 2.0,  # metrics: 0.015 N m
    "position_threshold": 5.0,  # tally: 2 mm
    "orientation_threshold": 5.0,  # tally: 2 deg
    "rest_speed": 6.0,  # friction rest gate: 2 mm/s, 0.03 rad/s (|v| of 3-D noise stays below ~3.4 sigma)
}
# Column order of SampleBatch.noise.
COLUMNS = ("position", "orientation", "force", "moment", "linear_speed", "angular_speed")


@dataclass(frozen=True)
class NoiseModel:
    """Estimated per-axis noise standard deviations of one recording (SI units)."""

    position: float = 0.0  # m
    orientation: float = 0.0  # rad
    force: float = 0.0  # N
    moment: float = 0.0  # N m
    linear_speed: float = 0.0  # m/s, of the estimated velocity
    angular_speed: float = 0.0  # rad/s, of the estimated angular velocity
    wrench: bool = True  # False: the recording has no wrench (pose only)

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, c) for c in COLUMNS], dtype=float)

    def to_dict(self) -> dict:
        return {k: (float(v) if not isinstance(v, bool) else v) for k, v in asdict(self).items()}


PAPER = NoiseModel()  # zeros: every derived constant is the paper's


def _robust_sigma(values: np.ndarray) -> float:
    """Per-axis noise sigma (RMS over axes) of (N, D) samples from their fourth differences."""
    values = np.asarray(values, dtype=float)
    if len(values) < 8:
        return 0.0
    d4 = np.stack([np.convolve(values[:, j], _D4, mode="valid") for j in range(values.shape[1])], axis=1)
    mad = np.median(np.abs(d4 - np.median(d4, axis=0)), axis=0) * MAD_TO_SIGMA / _D4_NORM
    return float(np.sqrt(np.mean(mad**2)))


def velocity_gain(time: np.ndarray, window_s: float = DEFAULT_WINDOW_S) -> float:
    """Standard deviation of the estimated velocity per unit white position noise: the
    norm of the local-quadratic slope kernel at the median sampling step."""
    if len(time) < 3:
        return 0.0
    window = window_samples(time, window_s)
    step = float(np.median(np.diff(time)))
    grid = (np.arange(window) - window // 2) * step
    kernel = _savgol_at(grid, np.eye(window), window, min(2, window - 1), np.array([window // 2]))[0]
    return float(np.linalg.norm(kernel))


def has_wrench(demo) -> bool:
    """Whether a demonstration carries a wrench at all (False: all zero, pose only)."""
    return bool(np.any(demo.force != 0.0) or np.any(demo.moment != 0.0))


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def estimate_noise(demo) -> NoiseModel:
    """The :class:`NoiseModel` of a demonstration (cached per Demonstration object)."""
    try:
        return _CACHE[demo]
    except (KeyError, TypeError):
        pass
    quat = continuous_quaternions(demo.quat)
    position = _robust_sigma(demo.position)
    # Quaternion components carry half the rotation-vector noise; 4 components share 3 DOF.
    orientation = 2.0 * _robust_sigma(quat) * np.sqrt(4.0 / 3.0)
    gain = velocity_gain(demo.time)
    wrench = has_wrench(demo)
    model = NoiseModel(position=position, orientation=float(orientation),
                       force=_robust_sigma(demo.force) if wrench else 0.0,
                       moment=_robust_sigma(demo.moment) if wrench else 0.0,
                       linear_speed=position * gain, angular_speed=float(orientation) * gain, wrench=wrench)
    try:
        _CACHE[demo] = model
    except TypeError:
        pass
    return model


def inherit_noise(piece, noise: NoiseModel):
    """Give a slice of a recording the whole recording's estimate (more samples, every
    regime); returns ``piece``."""
    _CACHE[piece] = noise
    return piece


def derived(noise: NoiseModel, scales=None, metric_floors=(0.15, 0.015), thresholds=(2e-3, 2.0)) -> dict:
    """What follows from a noise model: the objective scales, metric floors, tally
    thresholds and rest-gate speeds actually used (each ``max(paper, multiple x sigma)``)."""
    from cinfer_jax.friction import ANGULAR_SPEED_FLOOR, LINEAR_SPEED_FLOOR  # noqa: PLC0415
    from cinfer_jax.objectives import ObjectiveScales  # noqa: PLC0415

    s = scales or ObjectiveScales()
    k = MULTIPLES
    return {
        "length_scale": max(s.length, k["length_scale"] * noise.position),
        "angle_scale": max(s.angle, k["angle_scale"] * noise.orientation),
        "force_scale": max(s.force, k["force_scale"] * noise.force),
        "moment_scale": max(s.moment, k["moment_scale"] * noise.moment),
        "force_floor": max(metric_floors[0], k["force_floor"] * noise.force),
        "moment_floor": max(metric_floors[1], k["moment_floor"] * noise.moment),
        "position_threshold": max(thresholds[0], k["position_threshold"] * noise.position),
        "orientation_threshold_deg": max(thresholds[1], np.rad2deg(k["orientation_threshold"] * noise.orientation)),
        "rest_linear_speed": max(LINEAR_SPEED_FLOOR, k["rest_speed"] * noise.linear_speed),
        "rest_angular_speed": max(ANGULAR_SPEED_FLOOR, k["rest_speed"] * noise.angular_speed),
    }


def report(noise: NoiseModel, adaptive: bool = True, **kwargs) -> dict:
    """JSON-ready ``{"estimate": {...}, "used": {...}, "adaptive": bool}``."""
    used = derived(noise if adaptive else PAPER, **kwargs)
    return {"adaptive": adaptive, "estimate": noise.to_dict(), "used": {k: float(v) for k, v in used.items()}}

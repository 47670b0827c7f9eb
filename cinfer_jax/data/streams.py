"""Two clocks: a pose stream and a wrench stream at different rates and start times, put
on one clock (NumPy only; runs once per recording).

Motion capture gives poses at e.g. 120 Hz, a force/torque sensor wrenches at e.g. 1 kHz,
each with its own time stamps.  :func:`align` puts both on the **pose clock** (or, with
``rate=``, on a uniform clock, the poses interpolated: positions linearly, orientations
by slerp):

1. ``time_offset`` (s) is added to the wrench stamps (a known synchronisation delay:
   positive when the wrench stamps are early, i.e. the wrench clock is behind).
2. The wrench is low-passed before it is sampled (anti-aliasing): a zero-phase triangular
   filter (a centred moving average of one output period, applied twice; -7.8 dB at the
   output's Nyquist frequency, zeros at its multiples of the output rate) on the wrench's
   own clock, only when the wrench is faster than the output clock.
3. It is interpolated linearly onto the output clock, in the frame it was recorded in
   (a sensor-frame wrench is rotated to world axes with the pose *at that instant*).
4. Output samples outside the wrench's time span or inside a wrench gap are dropped; gaps
   (steps longer than :data:`~cinfer_jax.data.demonstration.GAP_FACTOR` sample periods) split the
   recording: velocities are estimated per piece and segmentation never bridges a gap.
   Each gap and each trimmed stretch is reported (a :class:`~cinfer_jax.data.demonstration.RecordingWarning`
   and the returned :class:`AlignReport`).

Quaternions are scalar-first ``(w, x, y, z)``, world-from-body; their signs are made
continuous before any interpolation (``q`` and ``-q`` are one rotation).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from cinfer_jax.data.demonstration import (
    GAP_FACTOR, Demonstration, DemonstrationError, RecordingWarning, find_gaps, from_arrays_split, gap_spans,
    rotate_wrench, split_runs)
from cinfer_jax.data.velocity import continuous_quaternions


@dataclass
class AlignReport:
    """What :func:`align` did: rates (Hz), samples kept and dropped, gaps ``(t0, t1)`` in seconds."""

    pose_rate: float
    wrench_rate: float
    output_rate: float
    filter_samples: int  # wrench samples per moving-average pass (1: not filtered)
    samples: int
    dropped_outside_wrench: int = 0
    dropped_in_wrench_gaps: int = 0
    gaps: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"pose_rate_hz": self.pose_rate, "wrench_rate_hz": self.wrench_rate, "output_rate_hz": self.output_rate,
                "filter_samples": self.filter_samples, "samples": self.samples,
                "dropped_outside_wrench": self.dropped_outside_wrench,
                "dropped_in_wrench_gaps": self.dropped_in_wrench_gaps,
                "gaps": [list(g) for g in self.gaps], "notes": list(self.notes)}


def median_rate(time: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(time))) if len(time) > 1 else float("nan")


def moving_average(values: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average of odd ``width`` samples along axis 0 (edges: the samples
    there are), vectorised with a cumulative sum."""
    values = np.asarray(values, dtype=float)
    n = len(values)
    if width <= 1 or n < 2:
        return values.copy()
    half = width // 2
    mean = values.mean(axis=0)
    csum = np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(values - mean, axis=0)])
    idx = np.arange(n)
    lo, hi = np.clip(idx - half, 0, n), np.clip(idx + half + 1, 0, n)
    count = (hi - lo).reshape((n,) + (1,) * (values.ndim - 1))
    return (csum[hi] - csum[lo]) / count + mean


def lowpass(time: np.ndarray, values: np.ndarray, output_rate: float, gap_factor: float = GAP_FACTOR) -> tuple[np.ndarray, int]:
    """Zero-phase anti-aliasing filter for resampling at ``output_rate`` Hz: a moving
    average of one output period applied twice (a triangle), per run between gaps.
    Returns the filtered values and the moving-average width in samples."""
    rate = median_rate(time)
    width = int(round(rate / output_rate)) if np.isfinite(rate) and output_rate > 0 else 1
    if width < 2:
        return np.asarray(values, dtype=float), 1
    width |= 1
    out = np.array(values, dtype=float, copy=True)
    for a, b in split_runs(0, len(time), find_gaps(time, gap_factor)):
        out[a:b] = moving_average(moving_average(out[a:b], width), width)
    return out, width


def slerp(t_new: np.ndarray, time: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) at ``t_new`` by spherical linear interpolation between the
    neighbouring samples (clamped at the ends); signs made continuous first."""
    quat = continuous_quaternions(quat)
    t_new = np.asarray(t_new, dtype=float)
    j = np.clip(np.searchsorted(time, t_new, side="right") - 1, 0, len(time) - 2)
    span = time[j + 1] - time[j]
    u = np.clip((t_new - time[j]) / span, 0.0, 1.0)[:, None]
    q0, q1 = quat[j], quat[j + 1]
    cos = np.clip(np.einsum("ij,ij->i", q0, q1), -1.0, 1.0)[:, None]  # >= 0 after continuity
    theta = np.arccos(cos)
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def interpolate_pose(t_new, time, position, quat) -> tuple[np.ndarray, np.ndarray]:
    """Positions (linear) and orientations (slerp) at ``t_new``."""
    t_new = np.asarray(t_new, dtype=float)
    pos = np.column_stack([np.interp(t_new, time, position[:, k]) for k in range(3)])
    return pos, slerp(t_new, time, quat)


def _inside_gaps(t: np.ndarray, time: np.ndarray, max_step: float) -> np.ndarray:
    """Which ``t`` fall strictly inside a step of ``time`` longer than ``max_step``."""
    steps = np.diff(time)
    j = np.clip(np.searchsorted(time, t, side="right") - 1, 0, len(time) - 2)
    return (steps[j] > max_step) & (t > time[j]) & (t < time[j + 1])


def _sorted_unique(name: str, time, *arrays, source: str = ""):
    time = np.asarray(time, dtype=float)
    arrays = [np.asarray(a, dtype=float) for a in arrays]
    if time.ndim != 1 or len(time) < 2:
        raise DemonstrationError(f"{name}: too few samples: {time.size} (need at least 2)")
    if not np.isfinite(time).all():
        raise DemonstrationError(f"{name}: non-finite time stamp at sample {int(np.argmin(np.isfinite(time)))}")
    if (np.diff(time) < 0).any():
        order = np.argsort(time, kind="stable")
        time, arrays = time[order], [a[order] for a in arrays]
        warnings.warn(RecordingWarning(f"{source}{name}: time stamps out of order; sorted"), stacklevel=3)
    keep = np.concatenate([[True], np.diff(time) > 0])
    if not keep.all():
        warnings.warn(RecordingWarning(f"{source}{name}: {int((~keep).sum())} samples with a repeated time stamp "
                                       "dropped (the first is kept)"), stacklevel=3)
        time, arrays = time[keep], [a[keep] for a in arrays]
    return time, arrays


def align(pose_time, position, quat, wrench_time, force, moment, *, wrench_frame: str = "world",
          time_offset: float = 0.0, rate: float | None = None, gap_factor: float = GAP_FACTOR,
          antialias: bool = True, source: str = "", **kwargs) -> tuple[Demonstration, AlignReport]:
    """A :class:`Demonstration` on the pose clock (or a uniform ``rate`` Hz clock) from a
    pose stream ``(pose_time (N,), position (N, 3), quat (N, 4))`` and a wrench stream
    ``(wrench_time (M,), force (M, 3), moment (M, 3))``; see the module docstring.

    ``wrench_frame``: ``"body"`` (sensor axes, as an F/T sensor reports) or ``"world"``.
    Extra keyword arguments go to :meth:`Demonstration.from_arrays` (per piece).
    """
    prefix = f"{source}: " if source else ""
    if wrench_frame not in ("world", "body"):
        raise DemonstrationError(f"wrench_frame must be 'world' or 'body', got {wrench_frame!r}")
    pose_time, (position, quat) = _sorted_unique("pose", pose_time, position, quat, source=prefix)
    wrench_time, (force, moment) = _sorted_unique("wrench", wrench_time, force, moment, source=prefix)
    for name, arr, d, n in [("position", position, 3, len(pose_time)), ("quat", quat, 4, len(pose_time)),
                            ("force", force, 3, len(wrench_time)), ("moment", moment, 3, len(wrench_time))]:
        if arr.ndim != 2 or arr.shape != (n, d):
            raise DemonstrationError(f"{name}: expected shape ({n}, {d}), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise DemonstrationError(f"{name}: non-finite value (NaN or inf) at sample {int(np.argwhere(~np.isfinite(arr))[0][0])}")
    norms = np.linalg.norm(quat, axis=1)
    if (norms < 1e-12).any():
        raise DemonstrationError(f"quaternion is zero at pose sample {int(np.argmax(norms < 1e-12))}")
    quat = continuous_quaternions(quat / norms[:, None])
    wrench_time = wrench_time + float(time_offset)

    pose_rate, wrench_rate = median_rate(pose_time), median_rate(wrench_time)
    pose_step = 1.0 / pose_rate
    if rate is None:
        t_out = pose_time
        pos_out, quat_out = position, quat
        output_rate = pose_rate
    else:
        if not rate > 0:
            raise DemonstrationError(f"rate must be positive, got {rate}")
        t_out = np.arange(pose_time[0], pose_time[-1] + 0.5 / rate, 1.0 / rate)
        t_out = t_out[t_out <= pose_time[-1]]
        t_out = t_out[~_inside_gaps(t_out, pose_time, gap_factor * pose_step)]  # never interpolate across a pose gap
        pos_out, quat_out = interpolate_pose(t_out, pose_time, position, quat)
        output_rate = float(rate)
    out_step = 1.0 / output_rate

    if antialias and wrench_rate > 1.5 * output_rate:
        wrench, width = lowpass(wrench_time, np.column_stack([force, moment]), output_rate, gap_factor)
    else:
        wrench, width = np.column_stack([force, moment]), 1

    slack = 1.0 / wrench_rate  # a pose sample within one wrench period of its ends takes the end value
    outside = (t_out < wrench_time[0] - slack) | (t_out > wrench_time[-1] + slack)
    in_gap = ~outside & _inside_gaps(t_out, wrench_time, max(gap_factor / wrench_rate, gap_factor * out_step))
    keep = ~outside & ~in_gap
    report = AlignReport(pose_rate, wrench_rate, output_rate, width, int(keep.sum()),
                         int(outside.sum()), int(in_gap.sum()))
    if outside.any():
        report.notes.append(f"{int(outside.sum())} pose samples outside the wrench stream's time span dropped "
                            f"(pose {pose_time[0]:.6g}..{pose_time[-1]:.6g} s, wrench "
                            f"{wrench_time[0]:.6g}..{wrench_time[-1]:.6g} s)")
    if in_gap.any():
        report.notes.append(f"{int(in_gap.sum())} pose samples inside gaps of the wrench stream dropped")
    for note in report.notes:
        warnings.warn(RecordingWarning(prefix + note), stacklevel=2)
    if keep.sum() < 3:
        raise DemonstrationError(f"{prefix}pose and wrench streams overlap in {int(keep.sum())} samples "
                                 f"(pose {pose_time[0]:.6g}..{pose_time[-1]:.6g} s, wrench "
                                 f"{wrench_time[0]:.6g}..{wrench_time[-1]:.6g} s{', after --time-offset' if time_offset else ''})")
    t_out, pos_out, quat_out = t_out[keep], pos_out[keep], quat_out[keep]
    wrench_out = np.column_stack([np.interp(t_out, wrench_time, wrench[:, k]) for k in range(6)])
    demo = from_arrays_split(t_out, pos_out, quat_out, wrench_out[:, :3], wrench_out[:, 3:], gap_factor=gap_factor,
                             wrench_frame=wrench_frame, source=source, **kwargs)
    report.samples = len(demo)
    report.gaps = gap_spans(demo.time, gap_factor)
    return demo, report


def upsample_wrench(demo: Demonstration, rate: float, frame: str = "body", start_offset: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A wrench stream at ``rate`` Hz from a recording's (world-axes) wrench, interpolated
    linearly, in sensor axes (``frame="body"``, rotated with the slerped pose) or world axes;
    its clock starts ``start_offset`` s after the recording's first sample.  For writing
    two-rate test recordings (``cinfer generate --out demo.bag``)."""

    t = np.arange(demo.time[0] + start_offset, demo.time[-1] + 1.0 / rate, 1.0 / rate)  # covers the last pose
    force = np.column_stack([np.interp(t, demo.time, demo.force[:, k]) for k in range(3)])
    moment = np.column_stack([np.interp(t, demo.time, demo.moment[:, k]) for k in range(3)])
    if frame == "body":
        force, moment = rotate_wrench(slerp(t, demo.time, demo.quat), force, moment, to="body")
    elif frame != "world":
        raise DemonstrationError(f"frame must be 'world' or 'body', got {frame!r}")
    return t, np.asarray(force), np.asarray(moment)

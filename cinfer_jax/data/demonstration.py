"""Demonstrations: validated pose and wrench recordings, with estimated velocities.

A :class:`Demonstration` holds N samples, all **world frame**, SI units:

=================  ========  ====================================================
``time``           (N,)      seconds, strictly increasing
``position``       (N, 3)    body (measurement-frame) origin, metres
``quat``           (N, 4)    scalar-first ``(w, x, y, z)`` unit quaternion, world-from-body
``force``          (N, 3)    measured force on the body, N
``moment``         (N, 3)    measured moment about the body origin, N m
``velocity``       (N, 3)    estimated linear velocity of the body origin, m/s
``angular_velocity`` (N, 3)  estimated angular velocity, rad/s
``smooth_position`` (N, 3)   the local quadratic fits' positions (the velocities' fits)
``smooth_quat``    (N, 4)    and orientations, for the wrench term's Jacobians
=================  ========  ====================================================

``noise``, a :class:`~cinfer_jax.data.noise.NoiseModel` value, is the recording's noise
model, estimated once from the whole recording when it is built.

Velocities, smoothed poses and the noise model are estimated once, on the whole
recording, so a slice ``demo[i0:i1]`` keeps the well-estimated values of its samples
instead of re-estimating at new edges (a 12-sample window holds too few samples to
estimate any noise).  A demonstration is a value: nothing that a fit, a selection or an
inference does changes it or anything kept about it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, fields

import numpy as np

from cinfer_jax.core.geometry import rotation_matrix
from cinfer_jax.data.noise import NoiseModel, recording_noise
from cinfer_jax.data.velocity import DEFAULT_WINDOW_S, continuous_quaternions, estimate_velocities, smooth_poses

QUAT_NORM_TOLERANCE = 1e-3  # |q| within this of 1 is renormalised; beyond, refused


class DemonstrationError(ValueError):
    """A recording that cannot be used, with a one-line reason."""


def _as_array(name: str, value, shape_tail: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DemonstrationError(f"{name}: not numeric") from None
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise DemonstrationError(f"{name}: expected shape (N, {', '.join(map(str, shape_tail))}), got {arr.shape}"
                                 if shape_tail else f"{name}: expected shape (N,), got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise DemonstrationError(f"{name}: non-finite value (NaN or inf) at sample {row}")
    return arr


def _check_quaternions(quat: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(quat, axis=1)
    zero = norms < 1e-12
    if zero.any():
        raise DemonstrationError(f"quaternion is zero at sample {int(np.argmax(zero))}")
    off = np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE
    if off.any():
        i = int(np.argmax(off))
        raise DemonstrationError(
            f"quaternion at sample {i} has norm {norms[i]:.6g}; expected a unit quaternion (within {QUAT_NORM_TOLERANCE:g})")
    return continuous_quaternions(quat / norms[:, None])


def rotate_wrench(quat, force, moment, to: str) -> tuple[np.ndarray, np.ndarray]:
    """Express a wrench (N, 3) x 2 in world axes (``to="world"``, from body axes) or in
    body axes (``to="body"``, from world axes) with world-from-body quaternions (N, 4)."""
    import jax  # noqa: PLC0415  (jax import kept lazy)


    rot = np.asarray(jax.vmap(rotation_matrix)(np.asarray(quat)))
    spec = "nij,nj->ni" if to == "world" else "nji,nj->ni"
    return np.einsum(spec, rot, force), np.einsum(spec, rot, moment)


def _world_wrench(quat, force, moment, wrench_frame):
    if wrench_frame == "world":
        return force, moment
    if wrench_frame == "body":
        return rotate_wrench(quat, force, moment, to="world")
    raise DemonstrationError(f"wrench_frame must be 'world' or 'body', got {wrench_frame!r}")


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A validated recording; build it with :meth:`from_arrays` or :func:`cinfer_jax.load_csv`."""

    time: np.ndarray
    position: np.ndarray
    quat: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    smooth_position: np.ndarray  # (N, 3) local-quadratic pose fits (cinfer_jax.data.velocity.smooth_poses)
    smooth_quat: np.ndarray  # (N, 4)
    # The whole recording's noise model (cinfer_jax.data.noise); None: estimated here.
    noise: NoiseModel = field(default=None, repr=False)

    def __post_init__(self):
        if self.noise is None:
            object.__setattr__(self, "noise", recording_noise(self.time, self.position, self.quat, self.force,
                                                              self.moment))

    @classmethod
    def from_arrays(cls, time, position, quat, force, moment, *, wrench_frame: str = "world",
                    velocity=None, angular_velocity=None, velocity_window_s: float = DEFAULT_WINDOW_S,
                    min_samples: int = 3) -> "Demonstration":
        """Validate raw arrays and estimate velocities.

        ``wrench_frame="body"`` means force and moment are in the sensor (body) axes, as
        a force/torque sensor reports them; they are rotated to world axes with ``quat``.
        Either way the moment is about the body origin.  Pass ``velocity`` and
        ``angular_velocity`` to skip estimation (e.g. from a robot's joint encoders).
        """
        time = _as_array("time", time, ())
        n = len(time)
        if n < min_samples:
            raise DemonstrationError(f"too few samples: {n} (need at least {min_samples})")
        dt = np.diff(time)
        if (dt <= 0).any():
            i = int(np.argmax(dt <= 0)) + 1
            raise DemonstrationError(f"time is not strictly increasing at sample {i} ({time[i - 1]:g} -> {time[i]:g})")
        arrays = {name: _as_array(name, value, (d,)) for name, value, d in
                  [("position", position, 3), ("quat", quat, 4), ("force", force, 3), ("moment", moment, 3)]}
        for name, arr in arrays.items():
            if len(arr) != n:
                raise DemonstrationError(f"{name} has {len(arr)} samples but time has {n}")
        quat = _check_quaternions(arrays["quat"])
        force, moment = _world_wrench(quat, arrays["force"], arrays["moment"], wrench_frame)
        if velocity is None or angular_velocity is None:
            velocity, angular_velocity = estimate_velocities(time, arrays["position"], quat, velocity_window_s)
        else:
            velocity = _as_array("velocity", velocity, (3,))
            angular_velocity = _as_array("angular_velocity", angular_velocity, (3,))
        smooth_position, smooth_quat = smooth_poses(time, arrays["position"], quat, velocity_window_s)
        return cls(time, arrays["position"], quat, force, moment, velocity, angular_velocity, smooth_position,
                   smooth_quat)

    def __len__(self) -> int:
        return len(self.time)

    def __getitem__(self, index) -> "Demonstration":
        """Slice (or index with an array/mask) the samples: ``demo[i0:i1]``."""
        if isinstance(index, (int, np.integer)):
            index = slice(int(index), int(index) + 1 if int(index) != -1 else None)
        return Demonstration(**{f.name: getattr(self, f.name)[index] for f in fields(self) if f.name != "noise"},
                             noise=self.noise)

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self) else 0.0

    @property
    def sample_rate(self) -> float:
        """Median sampling rate in Hz."""
        return float(1.0 / np.median(np.diff(self.time))) if len(self) > 1 else float("nan")

    def __repr__(self) -> str:
        return f"Demonstration({len(self)} samples, {self.duration:.2f} s)"


# --- gaps: a recording may be split where samples are missing --------------------------

GAP_FACTOR = 5.0  # a step in time longer than this many median sample periods is a gap


class RecordingWarning(UserWarning):
    """Something about a recording that was handled but that the user should know (a gap,
    trimmed samples, duplicated stamps); one line, issued with :func:`warnings.warn`."""


def find_gaps(time, factor: float = GAP_FACTOR) -> np.ndarray:
    """Indices ``i`` where ``time[i] - time[i-1]`` exceeds ``factor`` median sample periods
    (the first sample after each gap), ascending."""
    time = np.asarray(time, dtype=float)
    if len(time) < 3:
        return np.zeros(0, dtype=int)
    dt = np.diff(time)
    return np.flatnonzero(dt > factor * float(np.median(dt))) + 1


def gap_spans(time, factor: float = GAP_FACTOR) -> list[tuple[float, float]]:
    """``(last time before, first time after)`` of every gap, in seconds."""
    time = np.asarray(time, dtype=float)
    return [(float(time[i - 1]), float(time[i])) for i in find_gaps(time, factor)]


def split_runs(start: int, end: int, breaks) -> list[tuple[int, int]]:
    """Split the index span ``[start, end)`` at every break index inside it."""
    cuts = [int(b) for b in breaks if start < b < end]
    edges = [start, *cuts, end]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def concatenate(demos) -> "Demonstration":
    """One Demonstration from pieces in time order (e.g. the pieces of a recording split at
    gaps, each with its own velocity estimate); quaternion signs continue across pieces."""
    demos = list(demos)
    if not demos:
        raise DemonstrationError("no samples")
    signs, last = [], None
    for d in demos:
        sign = -1.0 if last is not None and float(np.dot(d.quat[0], last)) < 0.0 else 1.0
        signs.append(sign)
        last = sign * d.quat[-1]
    parts = {f.name: np.concatenate([getattr(d, f.name) for d in demos]) for f in fields(Demonstration)
             if f.name != "noise"}
    for name in ("quat", "smooth_quat"):
        parts[name] = np.concatenate([s * getattr(d, name) for s, d in zip(signs, demos)])
    if (np.diff(parts["time"]) <= 0).any():
        raise DemonstrationError("pieces overlap in time")
    return Demonstration(**parts)


def from_arrays_split(time, position, quat, force, moment, *, gap_factor: float = GAP_FACTOR,
                      min_samples: int = 3, source: str = "", **kwargs) -> "Demonstration":
    """:meth:`Demonstration.from_arrays` on each run between gaps (so velocities are never
    estimated across a gap), concatenated; each gap (and each piece too short to keep) is
    reported as a :class:`RecordingWarning`.  Without gaps this is ``from_arrays``."""

    time = np.asarray(time, dtype=float)
    ok = time.ndim == 1 and len(time) >= 3 and np.isfinite(time).all() and (np.diff(time) > 0).all()
    breaks = find_gaps(time, gap_factor) if ok else np.zeros(0, int)
    if len(breaks) == 0:
        return Demonstration.from_arrays(time, position, quat, force, moment, min_samples=min_samples, **kwargs)
    zeros = np.zeros((len(time), 3))  # validate the whole first: errors name whole-recording sample numbers
    Demonstration.from_arrays(time, position, quat, force, moment, min_samples=min_samples, velocity=zeros,
                              angular_velocity=zeros)
    arrays = [np.asarray(a, dtype=float) for a in (position, quat, force, moment)]
    pieces, dropped = [], 0
    prefix = f"{source}: " if source else ""
    for i in breaks:
        warnings.warn(RecordingWarning(f"{prefix}gap of {time[i] - time[i - 1]:.3g} s in time at "
                                       f"{time[i - 1]:.6g} s -> {time[i]:.6g} s: the recording is split there "
                                       "(velocities and segments never span it)"), stacklevel=2)
    for a, b in split_runs(0, len(time), breaks):
        if b - a < min_samples:
            dropped += b - a
            continue
        pieces.append(Demonstration.from_arrays(time[a:b], *(arr[a:b] for arr in arrays), min_samples=min_samples,
                                                **kwargs))
    if dropped:
        warnings.warn(RecordingWarning(f"{prefix}dropped {dropped} isolated samples between gaps "
                                       f"(pieces shorter than {min_samples} samples)"), stacklevel=2)
    if not pieces:
        raise DemonstrationError(f"too few samples between gaps (need at least {min_samples} in a row)")
    return concatenate(pieces)

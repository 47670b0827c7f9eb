"""Contact by force: where the smoothed force norm stands above the sensor's noise
(paper Section VII's threshold, "twice the measurement noise of the system"), and the
noise figure the force's own second differences suggest.  Used by segmentation (the
force runs) and by selection (a recording whose force never leaves the noise)."""

from __future__ import annotations

import numpy as np

from cinfer_jax.data.demonstration import Demonstration, find_gaps, split_runs


def estimate_force_noise(force: np.ndarray) -> float:
    """Per-axis standard deviation of the force noise (N), from second differences."""
    if len(force) < 3:
        return 0.0
    return _second_difference_sigma(force[2:] - 2.0 * force[1:-1] + force[:-2])


def _second_difference_sigma(d2: np.ndarray) -> float:
    """Per-axis sigma from second differences ``(n, 3)``: 1.4826 MAD / sqrt 6."""
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0))) / np.sqrt(6.0))


def force_segments(demo: Demonstration, threshold: float | None = None, min_samples: int = 6,
                   smoothing: int = 5) -> tuple[list[tuple[int, int]], float]:
    """Contiguous ``[start, end)`` runs where the smoothed force norm exceeds the threshold,
    of at least ``min_samples`` samples, and the threshold used.  A drop below it shorter
    than ``min_samples`` does not end a run: a dip shorter than the shortest segment
    separates nothing (a smooth contact force passing near zero: outside `fit_10s/`
    screw and cylindrical recordings in contact throughout were cut in two and three;
    a change of constraint inside a run is the changepoint search's to find)."""
    if threshold is None:
        threshold = 2.0 * np.sqrt(3.0) * estimate_force_noise(demo.force)
    norm = np.linalg.norm(demo.force, axis=1)
    if smoothing > 1 and len(norm) >= smoothing:
        norm = np.convolve(norm, np.ones(smoothing) / smoothing, mode="same")
    above = np.concatenate([[False], norm > threshold, [False]])
    edges = np.flatnonzero(np.diff(above.astype(int)))
    closed: list[list[int]] = []
    for a, b in zip(edges[::2].tolist(), edges[1::2].tolist()):
        if closed and a - closed[-1][1] < min_samples:
            closed[-1][1] = b
        else:
            closed.append([a, b])
    gaps = find_gaps(demo.time)  # a segment never spans a gap in the recording
    runs = [(a, b) for a0, b0 in closed for a, b in split_runs(a0, b0, gaps) if b - a >= min_samples]
    return runs, float(threshold)


# Below this share of samples in a force run, nothing pushed (selection's note).  A
# convention for a note that changes no answer, not chosen on any data.
QUIET_SHARE = 0.05


def wrench_at_noise_level(demo: Demonstration) -> bool:
    """Whether the force never leaves its noise: fewer than :data:`QUIET_SHARE` of the
    samples in a force run (:func:`force_segments` at its default threshold).  Then the
    wrench holds no reaction, the wrench terms of every candidate fit nothing, and a
    selection rests on the poses alone: selection says so in a note."""
    runs, _ = force_segments(demo)
    return sum(b - a for a, b in runs) < QUIET_SHARE * len(demo)

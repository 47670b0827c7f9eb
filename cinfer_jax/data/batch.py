"""Sample batches: a recording as padded arrays, and the statistics initial guesses use.

A :class:`SampleBatch` holds N samples (world frame, SI units) padded to one of a few
bucket sizes with a ``mask``, so one compiled program serves every recording of a
similar length.  Stacked batches carry a leading recording axis ``(D, N, ...)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.geometry import quat_conjugate, quat_log, quat_multiply, rotation_matrix, skew
from cinfer_jax.core.linalg import finite_or_identity, spd_solve, symmetric_eigh
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.data.noise import estimate_noise
from cinfer_jax.data.velocity import DEFAULT_WINDOW_S


class SampleBatch(NamedTuple):
    """N samples as arrays (world frame, SI units), possibly padded (``mask == 0``)."""

    position: jnp.ndarray  # (N, 3)
    quat: jnp.ndarray  # (N, 4) scalar-first (w, x, y, z), world-from-body
    velocity: jnp.ndarray  # (N, 3)
    angular_velocity: jnp.ndarray  # (N, 3)
    force: jnp.ndarray  # (N, 3)
    moment: jnp.ndarray  # (N, 3) about the body origin
    mask: jnp.ndarray  # (N,) 1 for real samples, 0 for padding
    noise: jnp.ndarray  # (N, 7) the recording's noise estimate (cinfer_jax.data.noise.COLUMNS) and its errors'
    #                      correlation length in samples (correlation_samples), every row alike
    smooth_position: jnp.ndarray  # (N, 3) local-quadratic fits of the poses (cinfer_jax.data.velocity.smooth_poses):
    smooth_quat: jnp.ndarray  # (N, 4) the wrench term's regressors (cinfer_jax.fitting.objectives.kinematic_rows)
    turned: jnp.ndarray  # (N, 3) world-frame rotation since the first sample (accumulated_rotation)


def accumulated_rotation(time: np.ndarray, angular_velocity: np.ndarray) -> np.ndarray:
    """(N, 3) ``integral_0^t omega dt`` (trapezoids, world frame), zero at the first sample.

    For a turn about a fixed axis ``a``, ``a . turned`` is the angle turned, unwrapped:
    what a screw's helix needs where a pose gives the angle only modulo a turn
    (:attr:`cinfer_jax.models.base.ConstraintModel.uses_turned`).  The estimated
    ``omega`` is a local-polynomial slope of the poses, so its integral follows the
    smoothed orientation and does not drift like integrated noise."""
    time, omega = np.asarray(time, dtype=float), np.asarray(angular_velocity, dtype=float)
    if len(time) < 2:
        return np.zeros_like(omega)
    steps = 0.5 * (omega[1:] + omega[:-1]) * np.diff(time)[:, None]
    return np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def correlation_samples(demo: Demonstration) -> float:
    """Over how many samples a fit's per-sample errors are correlated: the wrench rows use
    poses and velocities smoothed over :data:`cinfer_jax.data.velocity.DEFAULT_WINDOW_S`, so
    samples closer than that share their errors (the uncertainty's HAC bandwidth,
    :func:`cinfer_jax.fitting.uncertainty.laplace`)."""
    rate = demo.sample_rate if len(demo) > 1 else 1.0
    return float(max(1.0, np.ceil(DEFAULT_WINDOW_S * rate)))


def bucket_size(n: int) -> int:
    """Padded length for n samples: the next of 16, 24, 32, 48, 64, ... (powers of two
    and 1.5 times them), so sweeps over n compile a handful of programs, not one per n,
    and waste at most a third."""
    size = 16
    while size < n:
        size = size * 3 // 2 if (size & (size - 1)) == 0 else (size // 3) * 4
    return size


def batch_from_demo(demo: Demonstration, pad_to: int | None = None) -> SampleBatch:
    """Arrays of a demonstration, padded (by repeating the last sample, mask 0)."""
    n = len(demo)
    size = bucket_size(n) if pad_to is None else pad_to
    if size < n:
        raise ValueError(f"pad_to={size} is smaller than the {n} samples")
    idx = np.minimum(np.arange(size), n - 1)
    mask = (np.arange(size) < n).astype(float)
    noise = np.broadcast_to(np.append(estimate_noise(demo).vector(), correlation_samples(demo)), (size, 7)).copy()
    return SampleBatch(*(np.asarray(a[idx]) for a in (demo.position, demo.quat, demo.velocity,
                                                      demo.angular_velocity, demo.force, demo.moment)),
                       mask=mask, noise=noise, smooth_position=np.asarray(demo.smooth_position[idx]),
                       smooth_quat=np.asarray(demo.smooth_quat[idx]),
                       turned=accumulated_rotation(demo.time, demo.angular_velocity)[idx])


def stack_batches(demos, pad_to: int | None = None) -> SampleBatch:
    """Demonstrations padded to one common size and stacked: (D, N, ...)."""
    size = pad_to or bucket_size(max(len(d) for d in demos))
    batches = [batch_from_demo(d, pad_to=size) for d in demos]
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *batches)


def take(batch: SampleBatch, index) -> SampleBatch:
    """Recording ``index`` (an int, or an array of them) of a stacked batch."""
    return jax.tree_util.tree_map(lambda x: x[index], batch)


def subsample(batch: SampleBatch, size: int) -> SampleBatch:
    """``size`` samples spread evenly over the real samples of one batch (traceable).

    With fewer real samples than ``size`` it keeps them all and pads (mask 0)."""
    n_real = jnp.sum(batch.mask).astype(jnp.int32)
    k = jnp.arange(size)
    spread = (k * n_real) // size
    idx = jnp.where(n_real >= size, spread, jnp.minimum(k, jnp.maximum(n_real - 1, 0)))
    # Real samples come first in a padded batch, so indices below n_real are real.
    picked = jax.tree_util.tree_map(lambda x: x[idx], batch)
    return picked._replace(mask=jnp.where(k < n_real, 1.0, 0.0).astype(batch.mask.dtype))


jax.export.register_namedtuple_serialization(SampleBatch, serialized_name="cinfer_jax.SampleBatch")


class DataStats(NamedTuple):
    """Summary of a (masked) sample batch that initial guesses may use.  All world frame.

    centroid: (3,) weighted mean body position.
    scale: () RMS distance of the positions from the centroid (metres, floored at 1 cm).
    axes: (3, 3) principal axes of the positions as columns, ascending variance
        (column 0 ~ a plane normal, column 2 ~ a line direction).
    quat_ref: (4,) orientation of the first valid sample.
    position_ref: (3,) position of the first valid sample.
    force_axis: (3,) dominant direction of the measured force (sign: along the mean
        force); zeros when the fit may not use wrench data (kinematic method).
    circle_center: (3,) centre of the circle best fitting the positions in the plane of
        ``axes[:, 1:]`` (algebraic Kasa fit); ``circle_radius``: () its radius.
    contact_body: (3,) the body point the measured wrench's line of action passes
        through, least squares over the samples (:func:`wrench_point_body`); zeros when
        the fit may not use wrench data.
    contact_centroid, contact_axes: (3,), (3, 3) ``centroid`` and ``axes`` of that
        point's world trajectory ``r + A(q) contact_body`` (the origin's own without
        wrench data).
    turn_axis: (3,) the world axis the orientations turn about relative to the first
        valid sample: the dominant direction of the rotation vectors ``log(A(q_i)
        A(q_ref)^T)`` (exact for a joint that turns about a fixed axis, whichever way
        the positions spread; arbitrary but finite when nothing turns).
        ``turn_center``: (3,) centre of the circle best fitting the positions in the
        plane across ``turn_axis`` (a point on that axis when the origin is off it).
    """

    centroid: jnp.ndarray
    scale: jnp.ndarray
    axes: jnp.ndarray
    quat_ref: jnp.ndarray
    position_ref: jnp.ndarray
    force_axis: jnp.ndarray
    circle_center: jnp.ndarray
    circle_radius: jnp.ndarray
    contact_body: jnp.ndarray
    contact_centroid: jnp.ndarray
    contact_axes: jnp.ndarray
    turn_axis: jnp.ndarray
    turn_center: jnp.ndarray


def _principal_axes(points: jnp.ndarray, m: jnp.ndarray, total) -> tuple:
    """``(centroid (3,), cov (3, 3), axes (3, 3))`` of masked points, axes as columns in
    ascending variance."""
    centroid = (m @ points) / total
    rel = points - centroid
    cov = (rel * m[:, None]).T @ rel / total
    _, axes = symmetric_eigh(finite_or_identity(cov + 1e-18 * jnp.eye(3))[0])  # not LAPACK: see symmetric_eigh
    return centroid, cov, axes


def wrench_point_body(batch: SampleBatch) -> jnp.ndarray:
    """(3,) the body point ``s`` whose world position ``A(q_i) s`` (from the origin) the
    measured force's line of action passes through at every sample, in least squares:
    ``N_i + [F_i]x A(q_i) s = 0`` (a force applied at ``c`` has moment ``c x F`` about
    the origin).

    Why: at a point contact (a pen on paper or along a ruler) the whole contact wrench,
    friction included, acts through the contact point, so the wrench locates it to the
    sensor's precision while the poses alone locate it only through the constraint's
    shape; restart 0 of those models starts there.  The tiny ridge keeps it finite (the
    point nearest the origin along the force line) when the force never turns in the
    body frame or vanishes."""
    m = batch.mask
    design = jnp.einsum("nij,njk->nik", jax.vmap(skew)(batch.force), jax.vmap(rotation_matrix)(batch.quat))
    gram = jnp.einsum("n,nji,njk->ik", m, design, design)
    rhs = -jnp.einsum("n,nji,nj->i", m, design, batch.moment)
    ridge = 1e-9 * jnp.trace(gram) + 1e-300
    return spd_solve(gram + ridge * jnp.eye(3), rhs)


def data_stats(batch: SampleBatch, use_wrench: bool) -> DataStats:
    """Weighted summary of one batch for initial guesses (traceable)."""
    m = batch.mask
    total = jnp.maximum(jnp.sum(m), 1.0)
    centroid, cov, axes = _principal_axes(batch.position, m, total)
    rel = batch.position - centroid
    scale = jnp.maximum(jnp.sqrt(jnp.trace(cov)), 1e-2)
    first = jnp.argmax(m)
    if use_wrench:
        fcov = (batch.force * m[:, None]).T @ batch.force / total
        _, faxes = symmetric_eigh(finite_or_identity(fcov + 1e-18 * jnp.eye(3))[0])
        force_axis = faxes[:, 2]
        force_axis = jnp.where(force_axis @ (m @ batch.force) < 0.0, -force_axis, force_axis)
        contact_body = wrench_point_body(batch)
        contact_world = batch.position + jnp.einsum("nij,j->ni", jax.vmap(rotation_matrix)(batch.quat), contact_body)
        contact_centroid, _, contact_axes = _principal_axes(contact_world, m, total)
    else:
        force_axis = contact_body = jnp.zeros(3)
        contact_centroid, contact_axes = centroid, axes
    circle_center, circle_radius = _circle(rel, m, axes[:, 1:])
    circle_center = centroid + circle_center
    # World-frame turns from the first sample (scalar-first quaternions: q_i q_ref^* is
    # A(q_i) A(q_ref)^T); a fixed-axis turn makes every one parallel to its axis.
    turns = jax.vmap(lambda q: quat_log(quat_multiply(q, quat_conjugate(batch.quat[first]))))(batch.quat)
    _, turn_axes = symmetric_eigh(finite_or_identity((turns * m[:, None]).T @ turns / total + 1e-18 * jnp.eye(3))[0])
    turn_center = centroid + _circle(rel, m, turn_axes[:, :2])[0]
    return DataStats(centroid, scale, axes, batch.quat[first], batch.position[first], force_axis,
                     circle_center, circle_radius, contact_body, contact_centroid, contact_axes,
                     turn_axes[:, 2], turn_center)


def _circle(rel: jnp.ndarray, m: jnp.ndarray, basis: jnp.ndarray) -> tuple:
    """``(centre (3,) relative to the points' origin, radius ())`` of the circle best
    fitting the masked points ``rel (N, 3)`` projected on the plane of the orthonormal
    ``basis (3, 2)``: the Kasa fit ``x^2 + y^2 = 2 a x + 2 b y + c`` (linear; a tiny
    ridge keeps it finite for points on a line or a single point)."""
    xy = rel @ basis
    design = jnp.concatenate([2.0 * xy, jnp.ones((xy.shape[0], 1))], axis=1)
    rhs = jnp.sum(xy * xy, axis=1)
    gram = (design * m[:, None]).T @ design
    coef = spd_solve(gram + (1e-12 * jnp.trace(gram) + 1e-300) * jnp.eye(3), (design * m[:, None]).T @ rhs)
    return basis @ coef[:2], jnp.sqrt(jnp.maximum(coef[2] + coef[:2] @ coef[:2], 0.0))

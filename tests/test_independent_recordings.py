"""Recordings written by this test from closed-form kinematics and a hand-derived reaction
wrench, not by :mod:`cinfer_jax.synthetic` (issue 52): an eraser on a tilted plane
(planar-relaxed), a door on a hinge (axial) and a drawer on a rail (prismatic), with
NumPy's own rotation formulas (Rodrigues, the Hamilton product) rather than the
library's.  Each is 10 s at 120 Hz (1200 samples: the size other default tests fit, so
the programs are shared), the wrench world-frame and about the tracked origin (the
loader's default), with noise 0.3 mm / 0.3 deg / 0.05 N / 0.003 N m from a named seed.
``cj.fit(..., method="wrench")`` must recover the geometry.

Seeds 1101-1103: held out, not used to tune the library or these bounds.  The bounds are
a few times the error this test measured on them (stated per case).
"""

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.inference import evaluation
from conftest import slow_beyond

RATE, DURATION = 120.0, 10.0
T = np.arange(int(RATE * DURATION)) / RATE
NOISE = {"position": 3e-4, "angle": np.radians(0.3), "force": 0.05, "moment": 0.003}


def _unit(x):
    return np.asarray(x, float) / np.linalg.norm(x)


def _rodrigues(axis_angle):
    """(N, 3) rotation vectors -> (N, 3, 3) rotation matrices."""
    axis_angle = np.atleast_2d(axis_angle)
    theta = np.linalg.norm(axis_angle, axis=1)[:, None, None]
    k = axis_angle / np.maximum(theta[:, :, 0], 1e-300)
    kx = np.zeros((len(k), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx = kx - np.swapaxes(kx, 1, 2)
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def _quat(axis_angle):
    """(N, 3) rotation vectors -> (N, 4) scalar-first unit quaternions."""
    axis_angle = np.atleast_2d(axis_angle)
    theta = np.linalg.norm(axis_angle, axis=1, keepdims=True)
    return np.hstack([np.cos(theta / 2), np.sin(theta / 2) * axis_angle / np.maximum(theta, 1e-300)])


def _hamilton(a, b):
    w1, v1, w2, v2 = a[:, :1], a[:, 1:], b[:, :1], b[:, 1:]
    return np.hstack([w1 * w2 - np.sum(v1 * v2, axis=1, keepdims=True), w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def _frame(normal):
    """Two unit vectors spanning the plane perpendicular to ``normal``."""
    e1 = _unit(np.cross(normal, [1.0, 0.3, 0.2]))
    return e1, np.cross(normal, e1)


def _record(seed, position, quat, force, moment):
    """Noise as a motion-capture system and an F/T sensor add it; a Demonstration."""
    rng = np.random.default_rng(seed)
    noisy_q = _hamilton(_quat(rng.normal(scale=NOISE["angle"], size=(len(T), 3))), quat)
    return Demonstration.from_arrays(T, position + rng.normal(scale=NOISE["position"], size=position.shape), noisy_q,
                                     force + rng.normal(scale=NOISE["force"], size=force.shape),
                                     moment + rng.normal(scale=NOISE["moment"], size=moment.shape))


def _eraser(seed):
    """The tool's origin slides on the plane ``n . x = d`` (n tilted 20 deg from z) in a
    Lissajous figure while the tool turns freely (planar-relaxed, 5 DOF).  The surface
    pushes along ``n`` with 3-5 N through the origin (the contact), Coulomb friction
    ``0.3 |F_n|`` against the origin's velocity (derived analytically); no moment about
    the contact."""
    normal = _unit([np.sin(np.radians(20)), 0.1, np.cos(np.radians(20))])
    offset = 0.35
    e1, e2 = _frame(normal)
    a, b = 0.12 * np.sin(2 * np.pi * 0.23 * T), 0.08 * np.sin(2 * np.pi * 0.31 * T + 0.7)
    da, db = 0.12 * 2 * np.pi * 0.23 * np.cos(2 * np.pi * 0.23 * T), 0.08 * 2 * np.pi * 0.31 * np.cos(2 * np.pi * 0.31 * T + 0.7)
    position = offset * normal + 0.3 * e1 - 0.2 * e2 + a[:, None] * e1 + b[:, None] * e2  # n . r = d throughout
    velocity = da[:, None] * e1 + db[:, None] * e2
    turn = np.column_stack([0.5 * np.sin(2 * np.pi * 0.17 * T), 0.3 * np.sin(2 * np.pi * 0.11 * T + 1.0), 0.8 * T / DURATION])
    quat = _hamilton(_quat(turn), np.tile(_unit([0.9, 0.2, -0.1, 0.3]), (len(T), 1)))
    push = 4.0 + np.sin(2 * np.pi * 0.4 * T)
    force = push[:, None] * normal - 0.3 * push[:, None] * velocity / np.linalg.norm(velocity, axis=1, keepdims=True)
    moment = np.zeros_like(force)
    return _record(seed, position, quat, force, moment), {"normal": normal, "offset": offset}


def _door(seed):
    """A door turning +-50 deg about a vertical-ish hinge axis ``a`` through ``c``; the
    tool's origin 0.4 m from the axis (axial, 1 DOF).  The hinge takes any force through
    ``c`` (the door's load and the hand's push: smooth, 2-6 N) and any moment about ``c``
    across the axis; about the axis only a friction couple ``-0.02 N m`` against the
    turn.  The moment about the tracked origin is ``N_c + (c - r) x F``."""
    axis, center = _unit([0.1, -0.15, 1.0]), np.array([0.5, 0.2, 0.4])
    theta = np.radians(50) * np.sin(2 * np.pi * 0.2 * T)
    omega = (np.radians(50) * 2 * np.pi * 0.2 * np.cos(2 * np.pi * 0.2 * T))[:, None] * axis
    turn = _rodrigues(theta[:, None] * axis)
    arm0 = 0.4 * _frame(axis)[0] + 0.05 * axis  # origin minus centre at theta = 0
    position = center + turn @ arm0
    quat = _hamilton(_quat(theta[:, None] * axis), np.tile(_unit([0.7, 0.1, 0.6, -0.2]), (len(T), 1)))
    force = np.column_stack([2.0 + np.sin(2 * np.pi * 0.3 * T), -1.5 * np.cos(2 * np.pi * 0.25 * T), -4.0 + 0 * T])
    across = np.column_stack([0.2 * np.sin(2 * np.pi * 0.35 * T), 0.15 + 0 * T, 0.1 * np.cos(2 * np.pi * 0.5 * T)])
    across = across - (across @ axis)[:, None] * axis  # the hinge's reaction moment: across the axis
    couple = -0.02 * omega / np.maximum(np.linalg.norm(omega, axis=1, keepdims=True), 1e-3)
    moment = across + couple + np.cross(center - position, force)
    # the model's centre is the axis point nearest the origin (s_bar across the axis)
    return _record(seed, position, quat, force, moment), {"center": center + 0.05 * axis, "axis": axis}


def _drawer(seed):
    """A drawer pulled 25 cm along a rail (direction ``d`` through ``p``) and pushed back,
    its orientation fixed (prismatic, 1 DOF).  The rail takes any force across ``d`` and
    any moment; along it only Coulomb friction ``0.25 |F_across|`` against the motion."""
    direction, point = _unit([0.9, 0.3, -0.1]), np.array([0.2, -0.1, 0.3])
    s = 0.125 * (1 - np.cos(2 * np.pi * 0.15 * T))
    ds = 0.125 * 2 * np.pi * 0.15 * np.sin(2 * np.pi * 0.15 * T)
    position = point + s[:, None] * direction
    quat = np.tile(_unit([0.8, -0.3, 0.4, 0.2]), (len(T), 1))
    e1, e2 = _frame(direction)
    across = (3.0 + np.sin(2 * np.pi * 0.3 * T))[:, None] * e1 + (1.0 * np.cos(2 * np.pi * 0.45 * T))[:, None] * e2
    sliding = np.sign(ds)[:, None] * direction * np.minimum(np.abs(ds) / 5e-3, 1.0)[:, None]
    force = across - 0.25 * np.linalg.norm(across, axis=1, keepdims=True) * sliding
    moment = np.column_stack([0.1 * np.sin(2 * np.pi * 0.2 * T), -0.05 + 0 * T, 0.08 * np.cos(2 * np.pi * 0.33 * T)])
    return _record(seed, position, quat, force, moment), {"point": point, "direction": direction}


# model, recording, seed, bounds (deg for directions, m for points and offsets).  Measured
# (wrench fits, defaults) with the fit's own standard errors in brackets:
#   planar_relaxed: normal 0.0046 deg (0.011), offset 0.030 mm (0.045)
#   axial:          axis 0.0058 deg (0.030), centre 0.11 mm (0.19)
#   prismatic:      direction 0.010 deg (0.009), point 0.049 mm (0.041)
# Each bound is ~5x the larger of the measured error and its standard error.
CASES = {
    "planar_relaxed": (_eraser, 1101, {"normal": 0.05, "offset": 2e-4}),
    "axial": (_door, 1102, {"axis": 0.15, "center": 1e-3}),
    "prismatic": (_drawer, 1103, {"direction": 0.05, "point": 2.5e-4}),
}


@pytest.mark.parametrize("name", slow_beyond(list(CASES), keep=["planar_relaxed"], expected_s=38))
def test_fit_recovers_a_recording_made_without_the_generator(name):
    make, seed, bounds = CASES[name]
    demo, truth = make(seed)
    fit = cj.fit(demo, model=name, method="wrench")
    errors = evaluation.geometry_errors(truth, fit.geometry, name)
    assert set(errors) == set(bounds)
    for key, limit in bounds.items():
        assert errors[key] < limit, (name, key, errors)

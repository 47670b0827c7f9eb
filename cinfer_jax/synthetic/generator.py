"""Physically consistent synthetic demonstrations, with ground truth.

For a model, :func:`generate` draws random true geometry and a smooth motion *on* the
constraint (the model's own ``sampler`` parameterises its configuration space directly), then
builds the wrench the paper's physics allows:

* reaction: ``F_r = -Phi_r^T lam``, ``N_r = -Phi_pi^T lam`` with smooth random multipliers
  ``lam(t)`` (a steady press plus variation), so it lies exactly in the span virtual
  work admits;
* friction: the model's own friction law synthesises it
  (:meth:`cinfer_jax.core.friction.Friction.synthesize`: opposing the motion with magnitude
  ``mu |F_r|`` for sliding, ``spin |F_r|`` for turning), so the data follow the law the
  fit removes;
* noise: Gaussian on position, orientation (a random rotation vector), force and moment.

Velocities for friction come from the noise-free trajectory; the returned
:class:`~cinfer_jax.data.demonstration.Demonstration` re-estimates them from the noisy poses, as with
real data.
Everything here is NumPy plus the library's own Jacobians; seeds make it reproducible.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.friction import Motion
from cinfer_jax.core.jacobians import constraint_jacobians
from cinfer_jax.data.demonstration import Demonstration, rotate_wrench
from cinfer_jax.data.velocity import angular_velocity_from_rates
from cinfer_jax.models.base import get_model
from cinfer_jax.models.sampling import _qexp, _qmul, rotations


@dataclass(frozen=True)
class NoiseConfig:
    """Standard deviations of the measurement noise."""

    position: float = 3e-4  # m
    orientation_deg: float = 0.3  # degrees
    force: float = 0.05  # N
    moment: float = 0.005  # N m


@dataclass(frozen=True)
class SyntheticConfig:
    """How a synthetic demonstration is made.

    duration, rate: seconds and Hz.  press_force: mean magnitude of the multipliers of
    length-valued constraint equations (N); press_moment: the same for orientation
    equations (N m).  friction: sliding friction coefficient; spin_friction: friction
    moment per newton of reaction (m).  motion_scale: typical excursion along free
    directions (m); rotation_scale: typical rotation of free orientations (rad).
    """

    duration: float = 10.0
    rate: float = 120.0
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    press_force: float = 4.0
    press_moment: float = 0.3
    friction: float = 0.3
    spin_friction: float = 0.01
    motion_scale: float = 0.12
    rotation_scale: float = 0.35
    # Effects of real recordings, each off by default:
    pauses: int = 0  # the hand stops this many times (evenly spread), in contact
    pause_duration: float = 1.0  # s at rest per pause (plus 0.2 s ramps either side)
    noise_scale: float = 1.0  # multiplies every noise standard deviation (0.1 to 30 tested)
    bias: tuple | None = None  # (fx, fy, fz, mx, my, mz) constant sensor bias, sensor axes
    tool_mass: float = 0.0  # kg below the sensor (its weight is measured too)
    tool_com: tuple = (0.0, 0.0, 0.0)  # its centre of mass in the sensor frame (m)
    sensor_pose: tuple | None = None  # (x, y, z, qw, qx, qy, qz): sensor in the body frame
    # "white": the multipliers change from sample to sample; "rattle": as "white", and the
    # dominant one's sign drawn afresh too (a joint or slot with play, hit from either side)
    contact_force: str = "smooth"

    def __post_init__(self):
        if self.contact_force not in CONTACT_FORCES:
            raise ValueError(f"contact_force must be one of {', '.join(CONTACT_FORCES)}, got {self.contact_force!r}")

    @property
    def sensor_effects(self) -> bool:
        return self.bias is not None or self.tool_mass != 0.0 or self.sensor_pose is not None


CONTACT_FORCES = ("smooth", "white", "rattle")


@dataclass(frozen=True)
class SyntheticTruth:
    """Ground truth of a synthetic demonstration: the model, its parameters and geometry."""

    model: str
    params: dict
    geometry: dict
    multipliers: np.ndarray  # (N, k)
    velocity: np.ndarray  # (N, 3) noise-free linear velocity of the body origin
    angular_velocity: np.ndarray  # (N, 3) noise-free angular velocity


# The samplers' building blocks live with the models (cinfer_jax.models.sampling); the
# names stay importable from here.
from cinfer_jax.data.sensor import SensorSetup  # noqa: E402
from cinfer_jax.models.sampling import (  # noqa: E402,F401
    free_orientation, orthonormal_pair, random_quat, random_unit, rotate_about, smooth_signal, tilted_normal)

# -- wrench --------------------------------------------------------------------------------

def _multipliers(rng, t, phi_r, phi_pi, cfg):
    """Random multipliers (N, k) sized so each equation presses with press_force
    (length-valued rows) or press_moment (orientation rows): smooth (below 1 Hz), or with
    ``contact_force="white"`` drawn afresh at every sample on top of that (chatter,
    tremor, stick-slip: nothing in the paper's model makes them smooth).  With
    ``"rattle"`` the dominant one's sign is drawn afresh too: a bilateral joint with play
    pushed from either side, whose world force averages to about zero (the outside
    validation recordings' white forces do that); friction still opposes the motion, with
    the reaction's magnitude."""
    n, k = phi_r.shape[:2]
    lam = np.zeros((n, k))
    for j in range(k):
        trans = np.linalg.norm(phi_r[:, j], axis=1)
        rot = np.linalg.norm(phi_pi[:, j], axis=1)
        level = np.where(trans > 1e-6, cfg.press_force / np.maximum(trans, 1e-6), cfg.press_moment / np.maximum(rot, 1e-6))
        sign = rng.choice([-1.0, 1.0])
        steady = 1.0 if j == 0 else rng.uniform(-0.8, 0.8)
        shape = steady + 0.35 * smooth_signal(rng, t, 1, 1.0, freqs=(0.1, 0.6))[:, 0]
        if cfg.contact_force != "smooth":  # drawn afresh at every sample, the dominant one keeping its sign
            shape = shape * rng.uniform(0.4, 1.6, size=n) if j == 0 else shape + rng.uniform(-0.8, 0.8, size=n)
            if cfg.contact_force == "rattle" and j == 0:  # ... unless it rattles
                shape = shape * rng.choice([-1.0, 1.0], size=n)
        lam[:, j] = sign * level * shape
    return lam


def generate(model: str, seed: int = 0, config: SyntheticConfig | None = None, *,
             wrench_frame: str = "world") -> tuple[Demonstration, SyntheticTruth]:
    """A synthetic demonstration of ``model`` and its ground truth."""
    cfg = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(cfg.duration * cfg.rate))) / cfg.rate
    position, quat, force, moment, truth = constrained_piece(model, rng, t, cfg)
    noise = cfg.noise if cfg.noise_scale == 1.0 else NoiseConfig(
        *(cfg.noise_scale * getattr(cfg.noise, f) for f in ("position", "orientation_deg", "force", "moment")))
    if cfg.sensor_effects:
        # Returned as a sensor reports it: sensor axes, about the sensor origin, biased and
        # with the tool's weight; compensate with the same SensorSetup (cinfer_jax.data.sensor).

        setup = SensorSetup(sensor_pose=cfg.sensor_pose, bias=cfg.bias, tool_mass=cfg.tool_mass,
                            tool_com=cfg.tool_com)
        force, moment = setup.measure(quat, force, moment)
        return noisy_demonstration(rng, t, position, quat, force, moment, noise, "raw"), truth
    return noisy_demonstration(rng, t, position, quat, force, moment, noise, wrench_frame), truth


def pause_time(t: np.ndarray, cfg: SyntheticConfig) -> np.ndarray:
    """The motion's own clock ``tau(t)``: it stands still during ``cfg.pauses`` pauses of
    ``cfg.pause_duration`` s (smoothstep ramps of 0.2 s), and covers the same motion as
    an unpaused demonstration of the moving time."""
    if cfg.pauses <= 0 or len(t) < 2:
        return t
    span = t[-1] - t[0]
    rate = np.ones_like(t)
    ramp = 0.2
    for k in range(cfg.pauses):
        centre = t[0] + span * (k + 1) / (cfg.pauses + 1)
        half = cfg.pause_duration / 2.0
        d = np.abs(t - centre)
        x = np.clip((d - half) / ramp, 0.0, 1.0)
        rate = rate * (x * x * (3.0 - 2.0 * x))
    tau = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    return t[0] + tau


def paused_mask(t: np.ndarray, cfg: SyntheticConfig) -> np.ndarray:
    """(N,) True at the samples where the paused motion is at rest."""
    tau = pause_time(t, cfg)
    rest = np.zeros(len(t), dtype=bool)
    if len(t) > 1:
        rest[1:] = np.diff(tau) <= 1e-12 * np.diff(t).max()
    return rest


@functools.lru_cache(maxsize=64)
def _jacobian_program(model):
    """Jitted ``(positions, quats, alpha) -> (Phi_r, Phi_pi)`` per sample, one per model."""
    return jax.jit(jax.vmap(lambda r, q, alpha: constraint_jacobians(model.phi, r, q, alpha), in_axes=(0, 0, None)))


def constrained_piece(model: str, rng: np.random.Generator, t: np.ndarray, cfg: SyntheticConfig, motion=None):
    """Noise-free ``(position, quat, force, moment, truth)`` of one constrained motion.

    ``motion``: a given ``(position, quat, params)`` on the constraint instead of the
    model's sampler (e.g. one that starts where the previous piece ended)."""
    m = get_model(model)
    if motion is None and m.sampler is None:
        raise ValueError(f"model {m.name!r} has no synthetic sampler: pass sampler=(rng, t, cfg) -> "
                         "(position, quat, params) to register_model")
    position, quat, params = motion if motion is not None else m.sampler(rng, pause_time(t, cfg), cfg)
    params = {k: np.asarray(v, dtype=float) for k, v in params.items()}
    alpha = jax.tree_util.tree_map(jnp.asarray, params)
    velocity = np.gradient(position, t, axis=0)
    omega = angular_velocity_from_rates(quat, np.gradient(quat, t, axis=0))
    phi_r, phi_pi = (np.asarray(x) for x in _jacobian_program(m)(jnp.asarray(position), jnp.asarray(quat), alpha))
    lam = _multipliers(rng, t, phi_r, phi_pi, cfg)
    force_r = -np.einsum("nkj,nk->nj", phi_r, lam)
    moment_r = -np.einsum("nkj,nk->nj", phi_pi, lam)
    motion = Motion(position, rotations(quat), velocity, omega, force_r, params, cfg.friction, cfg.spin_friction)
    f_mu, n_mu = m.friction.synthesize(motion)
    truth = SyntheticTruth(m.name, params, {k: np.asarray(v) for k, v in m.geometry(alpha).items()}, lam, velocity, omega)
    return position, quat, force_r + f_mu, moment_r + n_mu, truth


def noisy_demonstration(rng, t, position, quat, force, moment, noise: NoiseConfig,
                        wrench_frame: str = "world") -> Demonstration:
    """Add measurement noise and build a Demonstration (velocities re-estimated)."""
    n = len(t)
    pos = position + rng.normal(scale=noise.position, size=(n, 3))
    dq = _qexp(jnp.asarray(rng.normal(scale=np.deg2rad(noise.orientation_deg), size=(n, 3))))
    q_noisy = np.asarray(_qmul(dq, jnp.asarray(quat)))
    f = force + rng.normal(scale=noise.force, size=(n, 3))
    mo = moment + rng.normal(scale=noise.moment, size=(n, 3))
    if wrench_frame == "raw":  # already as the sensor reports it
        wrench_frame = "body"
    elif wrench_frame == "body":  # a sensor reports in its own axes (with the true orientation)
        f, mo = rotate_wrench(quat, f, mo, to="body")
    return Demonstration.from_arrays(t, pos, q_noisy, f, mo, wrench_frame=wrench_frame)

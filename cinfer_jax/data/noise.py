"""A noise model per recording: robust estimates of the measurement noise (NumPy, once
per recording, outside jit).

**Pose noise** comes from **fourth differences** of the samples,
``x[i-2] - 4 x[i-1] + 6 x[i] - 4 x[i+1] + x[i+2]``: white noise of standard deviation
``s`` gives ``sqrt(70) s`` there, while a smooth signal contributes almost nothing; the
scale of the differences is the median absolute deviation (x 1.4826), so the occasional
jump (contact made or broken, a tracking glitch) does not count.  That the tracked pose
is smooth is physics (a hand-held body has mass; its pose is twice differentiable).

**Wrench noise is not estimated that way.**  Nothing makes a contact force smooth: the
multipliers ``lambda`` of a chattering, trembling or stick-slipping contact change from
sample to sample, and the fourth differences of such a wrench showed "noise" many times
the sensor's, which made every wrench fit a kinematic one (figures: benchmarks/README.md,
cinfer_jax.data.noise).  The wrench noise is what the constraint *cannot* explain: after
a fit, the residual of the virtual-work least squares with friction removed
(:func:`cinfer_jax.fitting.objectives.residual_stats`), whose expected square is a known
linear function of the sensor's per-axis variances (the residual map's gains), gives them
by a trimmed method of moments (:func:`residual_noise`).  A selection takes the estimate of
the model it chose (a wrong model's residual also holds the reaction it does not model),
capped by the raw wrench's fourth differences (an
upper bound: they also hold any fast variation of the contact force).  Until a recording
has been fitted, or when no fit leaves enough residual rank to tell (a prismatic joint
explains all six components), its wrench noise is *not estimated* and the objective uses
the paper's scales (0.3 N, 0.03 N m).  A data sheet's figures can be given instead
(:func:`with_given_noise`).  Which source each figure came from travels with it
(``NoiseModel.pose_source``, ``wrench_source``).

**Values, not state.**  A :class:`NoiseModel` is a value carried by the demonstration
(``demo.noise``, computed when it is built) and by the results made under it
(``FitResult.noise_model``, ``Selection.noise_model``).  A fit's refinement of the wrench
noise (:func:`refine_wrench_noise`) returns new demonstrations and changes nothing, so a
call's answer depends on its arguments alone: ``fit`` then ``select`` gives what
``select`` alone gives, and the same call twice gives the same numbers.

**Slices** (``demo[a:b]``) keep their recording's noise model: a 12-sample window holds
too few samples to estimate any noise (its fourth differences scatter widely between
windows of one recording; figures: benchmarks/README.md, cinfer_jax.data.noise).

* position (m) and orientation (rad, a rotation-vector component) per axis;
* force (N) and moment (N m) per axis;
* linear and angular **velocity** noise per axis: the position/orientation noise through
  the velocity estimator's own filter (:mod:`cinfer_jax.data.velocity`, the local-quadratic
  slope kernel at the recording's median sampling step), i.e. what the estimated
  velocity of a body at rest scatters by.

From it follow the objective scales, metric floors, tally thresholds and the friction
rest gate, each ``max(paper value, multiple x estimate)`` (see :data:`MULTIPLES`), so
data at the synthetic default noise (0.3 mm, 0.3 deg, 0.05 N, 0.005 N m) behaves exactly
as with the paper's constants and noisier data gets proportionally wider ones.  The
estimate travels to compiled programs as an **array inside the sample batch**
(``SampleBatch.noise``), so a second recording with other noise, or a refit with the
refined wrench noise, reuses the program.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.friction import ANGULAR_SPEED_FLOOR, LINEAR_SPEED_FLOOR
from cinfer_jax.data.velocity import DEFAULT_WINDOW_S, _savgol_at, continuous_quaternions, window_samples

_D4 = np.array([1.0, -4.0, 6.0, -4.0, 1.0])
_D4_NORM = float(np.sqrt(np.sum(_D4**2)))  # sqrt(70)
MAD_TO_SIGMA = 1.4826

# Multiples of the per-axis noise estimate, each used as max(paper constant, multiple x sigma).
MULTIPLES = {
    # length/angle: the kinematic rows' scales without the effective-variance form; with it
    # (ObjectiveScales.adaptive) the rows are whitened by the pose noise itself
    # (cinfer_jax.fitting.objectives.kinematic_rows) and these only convert angular rows to metres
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
# The objective's constant scales (cinfer_jax.fitting.objectives.ObjectiveScales's
# defaults read them): what each row's divisor is where the noise is below them.
SCALES = {"length": 1e-3, "angle": float(np.deg2rad(1.0)), "force": 0.3, "moment": 0.03}  # m, rad, N, N m


def floored(constant, key: str, sigma):
    """``max(constant, MULTIPLES[key] x sigma)``: a constant of the method, raised where the
    recording's noise ``sigma`` is larger.  The one spelling of the rule for the objective's
    scales, the metrics' floors, the tallies' thresholds and the rest gate; floats stay
    floats (JSON reports), arrays and tracers go through ``jnp.maximum``."""
    if isinstance(sigma, (int, float, np.floating, np.integer)):
        return max(constant, MULTIPLES[key] * float(sigma))
    return jnp.maximum(constant, MULTIPLES[key] * sigma)


# Column order of SampleBatch.noise.
COLUMNS = ("position", "orientation", "force", "moment", "linear_speed", "angular_speed")


POSE_SOURCE = "fourth differences"
WRENCH_SOURCES = {
    "residual": "fit residual",
    "bound": "fourth differences (upper bound)",
    "unknown": "not estimated: the paper's scales",
    "given": "given",
    "none": "no wrench (pose only)",
}


@dataclass(frozen=True)
class NoiseModel:
    """Estimated per-axis noise standard deviations of one recording (SI units), and
    where the pose and the wrench figures came from (:data:`WRENCH_SOURCES`).

    A value: it travels with the :class:`~cinfer_jax.data.demonstration.Demonstration`
    (``demo.noise``; a slice keeps its recording's) and with the results made under it
    (``FitResult.noise_model``, ``Selection.noise_model``).  Nothing about a recording's
    noise is kept anywhere else, so a call's answer depends only on its arguments."""

    position: float = 0.0  # m
    orientation: float = 0.0  # rad
    force: float = 0.0  # N
    moment: float = 0.0  # N m
    linear_speed: float = 0.0  # m/s, of the estimated velocity
    angular_speed: float = 0.0  # rad/s, of the estimated angular velocity
    wrench: bool = True  # False: the recording has no wrench (pose only)
    pose_source: str = POSE_SOURCE
    wrench_source: str = WRENCH_SOURCES["unknown"]
    # The recording's own facts the refinements need (not noise figures, not reported):
    # the raw wrench's fourth-difference figures (an upper bound of the sensor noise,
    # :func:`wrench_bound`), the velocity filter's gain, and which figures were given.
    force_bound: float = field(default=0.0, repr=False)
    moment_bound: float = field(default=0.0, repr=False)
    speed_gain: float = field(default=0.0, repr=False)
    given: tuple = field(default=(), repr=False)

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, c) for c in COLUMNS], dtype=float)

    def source_of(self, key: str) -> str:
        """Where the ``"force"`` or ``"moment"`` figure came from (a value of
        :data:`WRENCH_SOURCES`; ``wrench_source`` names the two apart when they differ)."""
        if f"{key}: " in self.wrench_source:
            return self.wrench_source.split(f"{key}: ", 1)[1].split(";")[0]
        return self.wrench_source

    def to_dict(self) -> dict:
        """JSON-ready figures; a wrench figure not estimated is ``None`` (not 0)."""
        out = {k: (float(v) if not isinstance(v, (bool, str)) else v) for k, v in asdict(self).items()
               if k not in _PRIVATE}
        for key in ("force", "moment"):
            if self.source_of(key) in (WRENCH_SOURCES["unknown"], WRENCH_SOURCES["none"]):
                out[key] = None
        return out


_PRIVATE = ("force_bound", "moment_bound", "speed_gain", "given")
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


def recording_noise(time, position, quat, force, moment) -> NoiseModel:
    """The :class:`NoiseModel` of a whole recording from its samples: the pose figures
    from fourth differences, the wrench not estimated yet (the fits estimate it: see the
    module docstring), its fourth-difference bound kept for them.  What
    :class:`~cinfer_jax.data.demonstration.Demonstration` computes once when it is built."""
    quat = continuous_quaternions(np.asarray(quat, dtype=float))
    position_sigma = _robust_sigma(position)
    # Quaternion components carry half the rotation-vector noise; 4 components share 3 DOF.
    orientation = float(2.0 * _robust_sigma(quat) * np.sqrt(4.0 / 3.0))
    gain = velocity_gain(np.asarray(time, dtype=float))
    wrench = bool(np.any(np.asarray(force) != 0.0) or np.any(np.asarray(moment) != 0.0))
    return NoiseModel(position=position_sigma, orientation=orientation, linear_speed=position_sigma * gain,
                      angular_speed=orientation * gain, wrench=wrench,
                      wrench_source=WRENCH_SOURCES["unknown"] if wrench else WRENCH_SOURCES["none"],
                      force_bound=_robust_sigma(force), moment_bound=_robust_sigma(moment), speed_gain=gain)


def wrench_bound(demo) -> tuple[float, float]:
    """Per-axis ``(force N, moment N m)`` from the raw wrench's fourth differences of
    ``demo``'s whole recording: the noise *plus* any fast variation of the contact force,
    so an upper bound of the sensor noise, and equal to it only where the contact force
    is smooth."""
    return demo.noise.force_bound, demo.noise.moment_bound


def estimate_noise(demo) -> NoiseModel:
    """The :class:`NoiseModel` of a demonstration (``demo.noise``: that of the recording it
    was sliced from, with any figures given by :func:`with_given_noise`)."""
    return demo.noise


def given_noise(noise: NoiseModel, **figures: float) -> NoiseModel:
    """``noise`` with figures given by hand (per-axis standard deviations: ``force`` N,
    ``moment`` N m, ``position`` m, ``orientation`` rad), used as they are and never
    re-estimated."""
    check_figures(figures)
    figures = {k: float(v) for k, v in figures.items()}
    position = figures.get("position", noise.position)
    orientation = figures.get("orientation", noise.orientation)
    out = replace(noise, position=position, orientation=orientation, linear_speed=position * noise.speed_gain,
                  angular_speed=orientation * noise.speed_gain, given=tuple(sorted(set(noise.given) | set(figures))),
                  pose_source="given" if {"position", "orientation"} & set(figures) else noise.pose_source)
    if noise.wrench and {"force", "moment"} & set(figures):
        out = replace(out, force=figures.get("force", 0.0), moment=figures.get("moment", 0.0),
                      wrench_source=WRENCH_SOURCES["given"])
    return out


def with_given_noise(demo, **figures: float):
    """A copy of ``demo`` whose noise figures are given by hand, e.g. from the sensor's
    data sheet: ``demo = with_given_noise(demo, force=0.05, moment=0.003)`` (see
    :func:`given_noise`); its slices keep them.  ``demo`` itself is unchanged."""
    return with_noise_model(demo, given_noise(demo.noise, **figures))


def with_noise_model(demo, noise: NoiseModel):
    """A copy of ``demo`` (or of a slice of a recording) under the noise model ``noise``."""
    return replace(demo, noise=noise)


def check_figures(figures: dict) -> dict:
    """``figures`` if they are noise figures :func:`given_noise` takes; a one-line
    ``ValueError`` naming the wrong one otherwise."""
    allowed = ("position", "orientation", "force", "moment")
    bad = [k for k in figures if k not in allowed]
    if bad:
        raise ValueError(f"unknown noise figures {','.join(bad)}; expected some of {','.join(allowed)}")
    for k, v in figures.items():
        if not (np.isfinite(v) and v >= 0.0):
            raise ValueError(f"noise figure {k} must be finite and >= 0, got {v}")
    return figures


def parse_noise(text: str) -> dict:
    """``"force=0.05,moment=0.003"`` -> ``{"force": 0.05, "moment": 0.003}`` (the CLI's
    ``--noise``); a one-line ``ValueError`` otherwise."""
    out = {}
    for part in (p.strip() for p in text.split(",") if p.strip()):
        key, sep, value = part.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"noise figures are name=value pairs (force=0.05,moment=0.003), got {part!r}")
    return out


def inherit_noise(piece, noise: NoiseModel):
    """``piece`` under the noise model ``noise`` (a copy; see :func:`with_noise_model`)."""
    return with_noise_model(piece, noise)


def _gamma_weights(expected: np.ndarray, live: np.ndarray) -> np.ndarray:
    """``1 / E^2`` of the live rows, scaled to at most 1 (finite: ``E`` floored at 1e-9 of
    the largest), zeros elsewhere; all zeros where nothing is expected (a noise-free fit)."""
    top = float(np.max(expected, initial=0.0, where=live))
    if not top > 0.0:
        return np.zeros_like(expected)
    floored = np.maximum(expected, 1e-9 * top)
    low = float(np.min(floored, initial=top, where=live))
    return np.where(live, (low / floored) ** 2, 0.0)


def residual_noise(stats: np.ndarray, cutoff: float = 16.0, min_info: float = 50.0) -> tuple[float, float, float, float]:
    """``(s_F, s_M, info_F, info_M)``: per-axis sensor noise from a fit's wrench residuals
    ``stats (n, 6 or more)`` (:func:`cinfer_jax.fitting.objectives.residual_stats`: ``|F_res|^2,
    |N_res|^2`` and the gains ``a, b, c, d`` with ``E |F_res|^2 = a s_F^2 + b s_M^2``,
    ``E |N_res|^2 = c s_F^2 + d s_M^2``; the 8th and 9th columns, where given, the rest
    gate's factors of ``v`` and ``omega``), NaN for a figure whose information (the summed gain ``a`` or ``d``: residual
    dimensions over the samples) is under ``min_info``.

    The samples in motion (gate factors over 0.99): below the rest gate a friction
    rule removes nothing, so the residual gains the friction's directions and holds the
    static (or unremoved spin) friction itself, up to ``mu`` times the reaction (on
    outside recordings with pauses an axial hinge's "noise", and a planar slide's moment
    where it barely spun, came out many times the sensor's; figures:
    benchmarks/README.md, cinfer_jax.data.noise).  A figure they do not identify
    because too few samples move (noisy poses put the gate high: at 10x the synthetic
    noise most samples are under it) is taken from all samples.  Each estimate: :func:`_residual_noise`."""
    stats = np.asarray(stats, dtype=float)
    if stats.shape[1] > 8:
        # A force row counts where the body translates (sliding friction removed), a
        # moment row where it translates and turns (a friction force's lever and the
        # spin friction removed): a row that does not count has no rank.
        force_rows = stats[:, 7] > 0.99
        moment_rows = force_rows & (stats[:, 8] > 0.99)
        moving = _residual_noise(_rows_only(stats, force_rows, moment_rows), cutoff, min_info)
        every = _residual_noise(_with_offsets(stats), cutoff, min_info)
        # All samples for a figure where too few samples moved, unless the residual has
        # rank only at rest (that rank is the unremoved friction's, not noise's).  With no
        # sample in motion nothing tells: all samples, whose unremoved friction can only
        # make the figure too large (the wrench weighed too little), where "not estimated"
        # would put it at the paper's scale, far too small on very noisy data (figures:
        # benchmarks/README.md, cinfer_jax.data.noise).
        out = [0.0, 0.0, 0.0, 0.0]
        for j, rows in enumerate((force_rows, moment_rows)):
            gain = np.abs(stats[:, 2 + 3 * j])
            ranked = not rows.any() or gain[rows].mean() >= 0.5 * gain.mean()
            source = every if (not np.isfinite(moving[j]) and rows.mean() < 0.5 and ranked) else moving
            out[j], out[2 + j] = source[j], source[2 + j]  # the figure with its own information
        return float(out[0]), float(out[1]), float(out[2]), float(out[3])
    return _residual_noise(stats[:, :6], cutoff, min_info)


def _with_offsets(stats: np.ndarray) -> np.ndarray:
    """``(n, 8)``: the six wrench columns and the twist noise's shares (zeros where the
    statistics predate them)."""
    stats = np.asarray(stats, dtype=float)
    offsets = stats[:, 9:11] if stats.shape[1] >= 11 else np.zeros((len(stats), 2))
    return np.column_stack([stats[:, :6], offsets])


def _rows_only(stats: np.ndarray, force_rows: np.ndarray, moment_rows: np.ndarray) -> np.ndarray:
    """:func:`_with_offsets` with the force rows (``|F_res|^2, a, b, t_F``) outside
    ``force_rows`` and the moment rows (``|N_res|^2, c, d, t_M``) outside ``moment_rows``
    zeroed: no rank there."""
    out = _with_offsets(stats)
    out[np.ix_(~force_rows, [0, 2, 3, 6])] = 0.0
    out[np.ix_(~moment_rows, [1, 4, 5, 7])] = 0.0
    return out


def _residual_noise(stats: np.ndarray, cutoff: float = 16.0, min_info: float = 50.0) -> tuple[float, float, float, float]:
    """``(s_F, s_M, info_F, info_M)``: per-axis sensor noise from a fit's wrench residuals
    ``stats (n, 6)``, or ``(n, 8)`` with the twist noise's expected shares ``t_F, t_M``
    (:func:`cinfer_jax.fitting.objectives.residual_stats`), see :func:`residual_noise`.

    The method of moments on the samples, trimmed: a sample whose residual is over
    ``cutoff`` times its expectation (static friction at rest, a slip, a glitch; for
    Gaussian noise a chance under 1e-4) is dropped and the estimate repeated until the set
    is stable.  No assumption on how the contact force varies in time: the residual has
    the reaction removed sample by sample.  The twist noise's share is known (the
    recording's velocity noise through the friction direction) and is taken off each
    expectation, not fitted: ``E = rows @ x + t``; it also weighs the samples, so one whose
    contact point nearly stops counts for little."""
    stats = np.asarray(stats, dtype=float)
    if stats.shape[1] < 8:
        stats = np.column_stack([stats[:, :6], np.zeros((len(stats), 2))])
    ok = np.all(np.isfinite(stats[:, :8]), axis=1)
    f2, m2, a, b, c, d, t_f, t_m = stats[ok, :8].T
    info = np.array([a.sum(), d.sum()])
    known = info >= min_info
    if not known.any():
        return float("nan"), float("nan"), float(info[0]), float(info[1])
    tiny = 1e-300
    rows = np.concatenate([np.column_stack([a, b]), np.column_stack([c, d])])  # E[f2; m2] = rows @ x
    values = np.concatenate([f2, m2])
    offset = np.concatenate([t_f, t_m])
    live = rows.sum(axis=1) > 1e-9 * max(rows.sum(axis=1).max(), tiny)  # rows with residual rank
    cols = np.flatnonzero(known)
    # Weighted least squares, each row weighted by its expected variance (a squared
    # Gaussian's is 2 E^2), as a gamma GLM: where the force and moment parts share a
    # residual direction, summed moments separate them poorly (on a rank-1 residual;
    # figures: benchmarks/README.md, cinfer_jax.data.noise), the weighted fit not.
    # Start (robust to any share of outliers under a half): each figure alone from the
    # median ratio of its own block, cross terms left out; a squared Gaussian's median is
    # 0.45-0.79 of its mean for 1-3 dimensions, 0.6 is within a factor 1.5 of either.
    x = np.zeros(2)
    for j, (value, gain) in enumerate(((f2, a), (m2, d))):
        has = gain > 1e-9 * max(gain.max(initial=0.0), tiny)
        if known[j] and has.any():
            x[j] = max(np.median((value[has] - offset[j * len(a):(j + 1) * len(a)][has]) / gain[has]) / 0.6, 0.0)
    def kept(x):
        """The rows of the samples that stay: none over ``cutoff`` times its expectation,
        and none whose twist share passes the sensor's (its first-order share is then no
        longer exact: a direction error is bounded by the friction, the smoothing's lag
        at a reversal is not noise; it would set the figure)."""
        noise = rows @ x
        out = (live & ((values > cutoff * (noise + offset) + tiny) | (offset > noise))).reshape(2, -1).any(axis=0)
        return live & ~np.tile(out, 2)

    expected = rows @ x + offset
    weights = _gamma_weights(expected, live)
    keep = kept(x)
    keep = keep if keep.sum() >= 0.5 * live.sum() else live
    for _ in range(30):
        w = weights * keep
        x = np.zeros(2)
        if not w.any():  # nothing left in the residual: noise-free data
            break
        x = _nonnegative_wls(rows, values - offset, w, cols)
        expected = rows @ x + offset
        new = kept(x)
        weights = _gamma_weights(expected, live)
        if np.array_equal(new, keep) and _ > 2:
            break
        if new.sum() >= 0.5 * live.sum():
            keep = new
    sel = keep.reshape(2, -1)
    if np.any(known & ~(x > 0.0)):
        # The joint fit puts a figure at zero: the other figure explains both parts, and
        # the separation rests on the residual holding exactly the structure the gains
        # predict, which model error (friction taken along a noisy direction, in one
        # part more than the other) breaks.  So the part whose own figure dominates it
        # (the anchor) is read alone, its cross term counted as its own noise, and the
        # other part with the anchor's share taken off as known, where that leaves a
        # figure; otherwise each is read alone: an overestimate, which weighs the wrench
        # a little too little, never too much.
        # (A trigger on "a part explained more by the cross term than by its own" read
        # the moment part alone on every point contact, whose moment residual is mostly
        # the force noise through the lever, and so read it too high on outside
        # recordings.  Its reason, a moment underestimated on very noisy data, was the
        # weights' inversion (fixed in :func:`_gamma_weights`), after which the joint
        # fit's moment figures are close to the truth there.  Figures:
        # benchmarks/README.md, cinfer_jax.data.noise.)
        alone = np.array([_one_part(f2[sel[0]], a[sel[0]], t_f[sel[0]], x[0]),
                          _one_part(m2[sel[1]], d[sel[1]], t_m[sel[1]], x[1])])
        x = alone.copy()
        if known.all():
            shares = np.array([[a[sel[0]].sum(), b[sel[0]].sum()], [c[sel[1]].sum(), d[sel[1]].sum()]])
            for j in (0, 1):
                if shares[j, j] * alone[j] >= shares[j, 1 - j] * alone[1 - j]:  # part j is anchored by its own figure
                    other = 1 - j
                    values_o, gain_o, offset_o = ((m2, d, t_m + c * alone[0]) if other == 1 else
                                                  (f2, a, t_f + b * alone[1]))
                    rest = _one_part(values_o[sel[other]], gain_o[sel[other]], offset_o[sel[other]], x[other])
                    # Trusted where its share of the part's residual is over twice the
                    # summed residual's standard error (a squared Gaussian's variance is at
                    # most 2 E^2): a remainder of noise is no figure.
                    expected = gain_o[sel[other]] * rest + offset_o[sel[other]]
                    if rest * gain_o[sel[other]].sum() > 2.0 * np.sqrt(2.0 * np.sum(expected**2)):
                        x[other] = rest
                    break
    sigma = np.where(known, np.sqrt(np.maximum(x, 0.0)), np.nan)
    return float(sigma[0]), float(sigma[1]), float(info[0]), float(info[1])


def _one_part(values: np.ndarray, gain: np.ndarray, offset: np.ndarray, start: float) -> float:
    """``x >= 0`` in ``E values = gain x + offset``, by the same gamma weights ``1 / E^2``
    (iterated): a plain sum would let the samples whose twist share is largest, and
    whose first-order share overstates a direction error that cannot exceed the
    friction, decide the figure."""
    x = max(float(start), 0.0)
    if not values.size or not gain.any():
        return x
    for _ in range(30):
        expected = np.maximum(gain * x + offset, 1e-300)
        w = _gamma_weights(expected, np.ones_like(values, dtype=bool))
        if not w.any():
            return x
        new = max(float(np.sum(w * gain * (values - offset)) / max(np.sum(w * gain * gain), 1e-300)), 0.0)
        if abs(new - x) <= 1e-6 * max(x, 1e-300):
            return new
        x = new
    return x


def _nonnegative_wls(rows, values, w, cols) -> np.ndarray:
    """Weighted least squares ``values ~ rows @ x`` over ``cols`` with ``x >= 0`` (two
    unknowns: the joint solution, else the better of each alone)."""
    best, best_cost = np.zeros(2), np.inf
    for subset in ([cols] if len(cols) == 1 else [cols, cols[:1], cols[1:]]):
        sub = rows[:, subset]
        x = np.zeros(2)
        x[subset] = np.linalg.lstsq(sub.T @ (w[:, None] * sub), sub.T @ (w * values), rcond=None)[0]
        if x.min() < 0.0:
            continue
        cost = float(np.sum(w * (values - rows @ x) ** 2))
        if len(subset) == len(cols) and len(cols) == 2:
            return x
        if cost < best_cost:
            best, best_cost = x, cost
    return best


def refine_wrench_noise(demos, estimates) -> tuple[list, bool]:
    """``(demos', changed)``: the demonstrations under the wrench noise their fits'
    residuals found, and whether any scale the fits use changed (then they are to be
    refitted).  A pure function: nothing is kept between calls.

    ``estimates``: per demonstration, the ``FitResult.residual_noise`` of the fits whose
    model is taken to hold (a selection's chosen model; a fit's own: a wrong model's
    residual holds the reaction it does not model, many times the sensor's noise), the
    smallest identified figure where there are several.  Demonstrations under one noise
    model (the slices of one recording: they share its sensor) pool: the
    information-weighted mean over them, capped by :func:`wrench_bound`, and not above a
    residual figure the noise model already holds (an earlier stage of the same
    inference, whose fit of the recording found it; a demonstration built from samples
    holds none).  A figure no fit identifies keeps what the model held.  Given figures
    (:func:`with_given_noise`) are kept."""
    demos = list(demos)
    pooled: dict = {}
    for demo, candidates in zip(demos, estimates):
        noise = demo.noise
        if noise.given or not noise.wrench:
            continue
        entry = pooled.setdefault(noise, [[], []])
        for j, (value_key, info_key) in enumerate((("force", "force_info"), ("moment", "moment_info"))):
            found = [(e[value_key], e[info_key]) for e in candidates
                     if e and np.isfinite(e[value_key]) and np.isfinite(e[info_key]) and e[info_key] > 0.0]
            if found:
                entry[j].append(min(found))
    refined: dict = {}
    changed = False
    for noise, (forces, moments) in pooled.items():
        if not forces and not moments:
            continue
        held = _held_residual(noise)
        figures, sources = [], []
        for j, found in enumerate((forces, moments)):
            if not found:  # these fits cannot tell: what the model held stands
                figures.append(held[j] if np.isfinite(held[j]) else 0.0)
                sources.append("residual" if np.isfinite(held[j]) else "unknown")
                continue
            values, infos = np.array(found).T
            value = float(np.sqrt(np.sum(infos * values**2) / np.sum(infos)))
            value = min(value, held[j]) if np.isfinite(held[j]) else value
            bound = (noise.force_bound, noise.moment_bound)[j]
            figures.append(min(value, bound))
            sources.append("residual" if value <= bound else "bound")
        source = WRENCH_SOURCES[sources[0]] if sources[0] == sources[1] else \
            f"force: {WRENCH_SOURCES[sources[0]]}; moment: {WRENCH_SOURCES[sources[1]]}"
        refined[noise] = replace(noise, force=figures[0], moment=figures[1], wrench_source=source)
        changed = changed or derived(refined[noise]) != derived(noise)
    return [with_noise_model(d, refined[d.noise]) if d.noise in refined else d for d in demos], changed


def _held_residual(noise: NoiseModel) -> tuple[float, float]:
    """The residual figures (force, moment) a noise model already holds; inf where none."""
    held = (WRENCH_SOURCES["residual"], WRENCH_SOURCES["bound"])
    return tuple(getattr(noise, key) if noise.source_of(key) in held and getattr(noise, key) > 0.0 else np.inf
                 for key in ("force", "moment"))


def derived(noise: NoiseModel, scales=None, metric_floors=(0.15, 0.015), thresholds=(2e-3, 2.0)) -> dict:
    """What follows from a noise model: the objective scales (``scales``, an
    ``ObjectiveScales``; :data:`SCALES` when ``None``), metric floors, tally thresholds and
    rest-gate speeds actually used (each :func:`floored`)."""
    s = {k: getattr(scales, k) for k in SCALES} if scales is not None else SCALES
    return {
        "length_scale": floored(s["length"], "length_scale", noise.position),
        "angle_scale": floored(s["angle"], "angle_scale", noise.orientation),
        "force_scale": floored(s["force"], "force_scale", noise.force),
        "moment_scale": floored(s["moment"], "moment_scale", noise.moment),
        "force_floor": floored(metric_floors[0], "force_floor", noise.force),
        "moment_floor": floored(metric_floors[1], "moment_floor", noise.moment),
        "position_threshold": floored(thresholds[0], "position_threshold", noise.position),
        "orientation_threshold_deg": max(thresholds[1], np.rad2deg(MULTIPLES["orientation_threshold"] * noise.orientation)),
        "rest_linear_speed": floored(LINEAR_SPEED_FLOOR, "rest_speed", noise.linear_speed),
        "rest_angular_speed": floored(ANGULAR_SPEED_FLOOR, "rest_speed", noise.angular_speed),
    }


def report(noise: NoiseModel, adaptive: bool = True, **kwargs) -> dict:
    """JSON-ready ``{"estimate": {...}, "used": {...}, "adaptive": bool}``."""
    used = derived(noise if adaptive else PAPER, **kwargs)
    return {"adaptive": adaptive, "estimate": noise.to_dict(), "used": {k: float(v) for k, v in used.items()}}

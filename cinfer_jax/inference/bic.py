"""The BIC selectors: a Bayesian information criterion on the kinematic and wrench
residuals with a robust (Gaussian + uniform outlier) likelihood and the per-sample latent
coordinates integrated out, turned into posterior model probabilities."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from cinfer_jax.data.demonstration import Demonstration
from cinfer_jax.data.noise import PAPER, WRENCH_SOURCES, NoiseModel, derived
from cinfer_jax.fitting.objectives import ObjectiveScales, pose_sigmas
from cinfer_jax.inference.metrics import SampleMetrics
from cinfer_jax.models.base import get_model

# -- BIC ----------------------------------------------------------------------------------

def residual_scales(scales: ObjectiveScales, noise: NoiseModel | None) -> tuple[float, float, float, float]:
    """``(length m, angle rad, force N, moment N m)``: the fit's effective noise scales on
    a recording with this noise estimate (:func:`cinfer_jax.fitting.objectives.effective_scales`
    on the host), the units the BIC residuals are measured in."""
    used = derived(noise if (scales.adaptive and noise is not None) else PAPER, scales)
    return used["length_scale"], used["angle_scale"], used["force_scale"], used["moment_scale"]


def bic_units(scales: ObjectiveScales, noise: NoiseModel | None) -> tuple[float, float, float, float]:
    """``(length m, angle rad, force N, moment N m)``: the per-axis standard deviations
    the BIC's Gaussian assumes.

    Pose: the recording's estimated per-axis noise (:func:`cinfer_jax.data.noise.estimate_noise`;
    :func:`cinfer_jax.fitting.objectives.pose_sigmas`, the same figures the pose residual's
    Mahalanobis distance is computed with).  Wrench: the sensor noise as the fits' residuals
    found it (:func:`cinfer_jax.data.noise.refine_wrench_noise`: what the best-explaining
    candidate leaves, friction-direction error included) or as given; where no fit could
    tell (``"not estimated"``), the fit's effective scales (:func:`residual_scales`,
    0.3 N and 0.03 N m: the sensor noise plus the error of removing friction along an
    estimated direction of motion, see :mod:`cinfer_jax.fitting.objectives`)."""

    n = noise if noise is not None else NoiseModel()
    length, angle = (float(x) for x in pose_sigmas(scales, np.array([n.position, n.orientation])))
    force, moment = residual_scales(scales, noise)[2:]
    if scales.adaptive and n.force > 0.0 and n.moment > 0.0 and n.wrench_source in (
            WRENCH_SOURCES["residual"], WRENCH_SOURCES["given"]):
        force, moment = n.force, n.moment
    elif scales.adaptive and n.force > 0.0 and n.wrench_source != WRENCH_SOURCES["unknown"]:
        force = n.force  # one figure found (the moment's residual had no rank), the other the fit's scale
    return length, angle, force, moment


def standardized_errors(metrics: SampleMetrics, units) -> tuple[np.ndarray, np.ndarray]:
    """Per sample ``(z_kin, z_wrench)``: ``(D_r / length)^2 + (D_q / angle)^2`` and
    ``(|F_res| / force)^2 + (|N_res| / moment)^2`` (squared standardized residuals)."""
    length, angle, force, moment = units
    z_k = (np.asarray(metrics.d_r) / length) ** 2 + (np.asarray(metrics.d_q) / angle) ** 2
    if metrics.f_res is None:
        return z_k, np.zeros_like(z_k)
    z_w = (np.asarray(metrics.f_res) / force) ** 2 + (np.asarray(metrics.n_res) / moment) ** 2
    return z_k, z_w


def _spread_log_width(values: np.ndarray, unit: float) -> float:
    spread = float(np.sqrt(np.mean(np.var(values, axis=0)))) if len(values) > 1 else 0.0
    return np.log(max(np.sqrt(12.0) * spread / unit, 1e-300))


def log_widths(demo: Demonstration, units) -> tuple[float, float]:
    """``(ln W_pose, ln W_wrench)``: log prior widths, in noise-scale units, of one latent
    coordinate of the pose and of the wrench, and of the outlier box per dimension.

    A latent coordinate's uniform prior spans the recording: ``sqrt(12)`` x the spread
    (the width of a uniform with that standard deviation) of the positions (RMS over
    axes) over the length scale and of the orientations (RMS angle from the mean) over
    the angle scale; a coordinate may be either, so ``ln W_pose`` is the mean of the two
    logs.  Likewise forces and moments for ``ln W_wrench``.  Each log is floored at
    ``ln sqrt(2 pi)``, where a Gaussian inlier is no more likely than the uniform."""
    length, angle, force, moment = units
    floor = 0.5 * np.log(2.0 * np.pi)
    q = np.asarray(demo.quat, dtype=float)
    q = q * np.where(q @ q[0] < 0.0, -1.0, 1.0)[:, None]
    mean = q.mean(axis=0)
    mean = mean / max(np.linalg.norm(mean), 1e-300)
    angles = 2.0 * np.arccos(np.clip(np.abs(q @ mean), 0.0, 1.0))
    rot = np.log(max(np.sqrt(12.0) * float(np.sqrt(np.mean(angles**2))) / angle, 1e-300))
    pose = [_spread_log_width(np.asarray(demo.position, dtype=float), length), rot]
    wrench = [_spread_log_width(np.asarray(demo.force, dtype=float), force),
              _spread_log_width(np.asarray(demo.moment, dtype=float), moment)]
    return float(np.mean([max(floor, x) for x in pose])), float(np.mean([max(floor, x) for x in wrench]))


OUTLIER_FRACTION = 0.05


def moving_samples(demo: Demonstration, scales: ObjectiveScales, noise: NoiseModel | None) -> np.ndarray:
    """(n,) booleans: the samples whose wrench enters the BIC, those whose linear *or*
    angular speed is above the friction rest gate's threshold (``|v| > c_v`` or
    ``|omega| > c_w``, :func:`cinfer_jax.core.friction.rest_gate`: ``max(floor, 6 x`` the
    estimated velocity noise ``)``), where the gate passes more than half the velocity.
    (Both, as the first version asked, left a drawer or any pure translation without
    wrench evidence, exactly where the paper says the wrench tells rigid from relaxed.)

    Why: Coulomb friction is set-valued at rest.  Every candidate's friction law removes
    kinetic friction along the measured direction of motion (``(F . v^) v^``,
    ``(N . w^) w^``, the work about ``omega``); below the gate that direction is noise,
    the law removes nothing, and a static friction force of any direction up to the
    cone's bound is left in the residual of the models whose free directions it acts
    along.  A model with *fewer* free directions has that force in its reaction span
    instead and explains it with a multiplier, so at rest the wrench likelihood is not
    a comparison of like with like: it rewards the rigid model for the friction that no
    candidate models (a creeping axial_relaxed segment, most of its samples near rest,
    was chosen as axial, its wrench evidence outweighing the pose evidence; figures:
    benchmarks/README.md, cinfer_jax.inference.selection).  The subset depends on the
    measured velocities only, so it is the same data for every candidate and the scores
    stay comparable; the poses of every sample are always used."""
    used = derived(noise if (scales.adaptive and noise is not None) else PAPER)  # the objective's rest gate
    c_v, c_w = used["rest_linear_speed"], used["rest_angular_speed"]
    v = np.linalg.norm(np.asarray(demo.velocity, dtype=float), axis=-1)
    w = np.linalg.norm(np.asarray(demo.angular_velocity, dtype=float), axis=-1)
    return (v > c_v) | (w > c_w)


def _stats_terms(stats: np.ndarray, units) -> tuple[np.ndarray, np.ndarray]:
    """``(z_pose, z_wrench)`` per sample from a fit's residual statistics
    (:func:`cinfer_jax.fitting.objectives.residual_stats`) in the BIC's units: the pose's squared
    Mahalanobis distance from the constraint (every row's correlation and lever arm
    kept) and the wrench residual's squared norm in per-axis standard deviations."""
    _, _, force, moment = units
    return stats[:, 6], stats[:, 0] / force**2 + stats[:, 1] / moment**2


def bic_scores(metrics: Mapping[str, SampleMetrics], units, widths: tuple[float, float],
               wrench: bool = True, outlier_fraction: float = OUTLIER_FRACTION,
               moving: np.ndarray | None = None, stats: Mapping[str, np.ndarray] | None = None) -> tuple[dict, dict]:
    """``(with wrench, kinematic only)`` BIC log-evidence per model (higher is better).

    **Data and residuals.**  Per sample ``i`` the data are a pose (6-D) and, with a
    sensor, a wrench (6-D).  Model ``m`` explains the pose by its closest pose on the
    constraint (``D_r, D_q``, :mod:`cinfer_jax.inference.metrics`) and the wrench by the best
    constraint force ``Phi^T lam`` plus friction (residual norms ``|F_res|, |N_res|``),
    all at the fitted geometry.  Residuals are measured in per-axis standard deviations
    ``s`` (:func:`bic_units`: the recording's estimated noise for the pose, the residual
    noise of the chosen fit for the wrench), giving ``z = |r|^2 / s^2``.  With the fits'
    residual statistics (``stats``: ``{model: (n, 7)}``, ``FitResult.residual_stats``) the
    pose term is the Mahalanobis distance from the constraint in the pose noise's metric
    (:func:`cinfer_jax.fitting.objectives.residual_stats`: position and orientation noise each in
    its own units, the k x k covariance of the equations kept, so a contact point's lever
    arm costs what its noise predicts), not the closest pose's distance with metres and
    radians taken 1:1 (:func:`standardized_errors`, used without ``stats``).

    **Not adopted:** counting the friction rule's ``f`` fitted magnitudes per
    moving sample as latent coordinates (``(k + f) ln W``, a residual of ``6 - k - f``
    dimensions, from the rank of each sample's residual map) lowered selection accuracy
    on the outside recordings of 3.33 s: relaxed grips lost to the rigid point contact
    whose rule has no spin term (figures: benchmarks/README.md,
    cinfer_jax.inference.selection), as if the spin friction's magnitude were
    worth a latent coordinate's ``ln W - ln sqrt(2 pi)`` on every sample
    whether the body spins or not.  The wrench residual stays ``6 - k_eq`` dimensional.

    **Likelihood (robust).**  Each sample is, with probability ``1 - eps``, Gaussian
    about the model (per-axis standard deviation ``s``) and otherwise an outlier, uniform
    over the recording's extent (``eps`` = ``outlier_fraction``, 5 %).  This is the
    robust likelihood used; the fit's Cauchy M-estimator (``rho = ln(1 + z)``) was
    tried first and found unusable for selection: its tail is so light a penalty
    that a 1-DOF model "explained" every pose-only demonstration at the cost of
    ``ln z`` per sample (figures: benchmarks/README.md, cinfer_jax.inference.selection).
    The mixture's per-sample cost of an outlier is bounded, and the
    same for every model, so a slip or a free-space stretch cannot decide a selection.

    **Latent coordinates** (the statistics of geometric fitting: Kanatani's geometric
    AIC / MDL).  The closest pose has ``DOF(m)`` free coordinates per sample and the
    constraint force ``k_eq(m)`` multipliers, each fitted to one sample.  Profile
    likelihood over them always favours more of them (a relaxed constraint is never
    further from the data than its rigid version) and the BIC's ``ln n`` is wrong for a
    parameter of one observation, so each is integrated out under a uniform prior of
    width ``W`` (:func:`log_widths`).  Per sample, in units of ``s``::

        ln p_in  = -z_pose / 2 - (6 - DOF) ln sqrt(2 pi) - DOF ln W_pose
                   [- z_wrench / 2 - (6 - k_eq) ln sqrt(2 pi) - k_eq ln W_wrench]
        ln p_out = -6 ln W_pose [- 6 ln W_wrench]
        ln L_i   = ln((1 - eps) p_in + eps p_out)

    (the bracketed wrench terms with wrench, on the samples in motion only: ``moving``,
    (n,) booleans, :func:`moving_samples`; the other samples contribute their pose term,
    as without wrench; ``None``: all samples).  **Penalty**: ``-(k_m / 2) ln n``, ``k_m``
    the model's *effective* parameter count (:attr:`ConstraintModel.num_effective_params`),
    ``n`` the number of samples: each sample is one observation of the parameters (the
    rows of one sample are not independent observations of them).  The score is
    ``sum_i ln L_i - (k_m / 2) ln n``; :func:`posterior` turns scores into posterior model
    probabilities (equal priors).
    """
    c = 0.5 * np.log(2.0 * np.pi)
    w_pose, w_wrench = widths
    log_in_weight, log_out_weight = np.log1p(-outlier_fraction), np.log(outlier_fraction)
    with_wrench, kinematic = {}, {}
    for m, sample in metrics.items():
        model = get_model(m)
        z_k, z_w = standardized_errors(sample, units)
        dof, k_eq = model.dof, model.num_equations
        if stats is not None and stats.get(m) is not None:
            z_k, z_w = _stats_terms(np.asarray(stats[m], dtype=float)[:len(z_k)], units)
        n = max(len(z_k), 1)
        penalty = 0.5 * model.num_effective_params * np.log(n)
        kin_in = -0.5 * z_k - (6 - dof) * c - dof * w_pose
        kin_out = -6.0 * w_pose
        kinematic[m] = float(np.sum(np.logaddexp(log_in_weight + kin_in, log_out_weight + kin_out))) - penalty
        if wrench:
            both_in = kin_in - 0.5 * z_w - (6 - k_eq) * c - k_eq * w_wrench
            both_out = kin_out - 6.0 * w_wrench
            both = np.logaddexp(log_in_weight + both_in, log_out_weight + both_out)
            if moving is not None:
                pose = np.logaddexp(log_in_weight + kin_in, log_out_weight + kin_out)
                both = np.where(np.asarray(moving, dtype=bool)[:len(both)], both, pose)
            with_wrench[m] = float(np.sum(both)) - penalty
        else:
            with_wrench[m] = kinematic[m]
    return with_wrench, kinematic


def posterior(scores: Mapping[str, float]) -> dict[str, float]:
    """Posterior model probabilities from log-evidences (equal priors): a softmax."""
    names = list(scores)
    v = np.array([scores[m] for m in names], dtype=float)
    v = np.exp(v - np.max(v))
    v = v / v.sum()
    return {m: float(x) for m, x in zip(names, v)}

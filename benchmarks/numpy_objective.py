"""Plain-NumPy reference of ``cinfer_jax.fitting.objectives.objective`` (no JAX in this module).

The baseline "what a researcher without JAX would write" for the scipy comparison:
vectorised over the N samples, analytic Jacobians, the per-sample multiplier least
squares as one batched ``np.linalg.solve``.  Three models (``point_on_plane``,
``planar_relaxed``, ``prismatic``), methods ``"kinematic"`` and ``"wrench"``.

The objective, for raw (unconstrained) parameters ``x`` retracted to ``alpha``::

    J(x) = sum_i w_i E_i,    E_i = sum_j Phi_ij^2 / S_ij + |F_res|^2 / force^2 + |N_res|^2 / moment^2 + |u_i|^2

(the wrench and twist terms only for ``method="wrench"``; ``S_i`` the effective variance
of ``Phi_i``, ``u_i`` the twist rows, see :func:`sample_terms`), where for each sample

    LSQ_i = min_lam |[Phi_r^T; Phi_pi^T] lam + [F_r; N_r]|^2,
    Phi_r = d phi / d r,   Phi_pi = Phi_q (1/2) G(q)^T A(q)^T,

``(F_r, N_r)`` the measured wrench with the model's friction removed, and ``lam`` from the
k x k normal equations with the relative ridge ``1e-10 (tr(A^T A)/k + 1e-12)``.

Conventions as in cinfer_jax: scalar-first world-from-body quaternions ``q = (e0, e)``,
``A(q) = (e0^2 - e.e) I + 2 e e^T + 2 e0 [e]x`` used unnormalised (so ``Phi_q`` is the
derivative of that quadratic form), ``G(q) = [-e, -[e]x + e0 I]``.  Every built-in
orientation equation has the form ``u . A(q) c`` (``u`` world, ``c`` body, both
independent of ``q``); for it the JAX product ``Phi_q (1/2) G^T A^T`` is exactly
``|q|^2 (A(q) c) x u`` (the row of a world-frame virtual rotation, scaled by
``G G^T = |q|^2 I``), which is what is computed here; :func:`phi_pi_row_literal` spells
out the literal product for the test.  Like the JAX
objective, ``batch["mask"]`` is not used: padded samples must carry zero weight.

    objective(model_name, x, batch, weights, method) -> float
    flat_layout(model_name) -> [(param name, shape), ...] in ravel_pytree order
"""

from __future__ import annotations

import math

import numpy as np

LINEAR_SPEED_FLOOR = 2e-3  # m/s, cinfer_jax.core.friction
ANGULAR_SPEED_FLOOR = 3e-2  # rad/s
TWIST_FLOOR = 1.5  # cinfer_jax.fitting.objectives.TWIST_FLOOR
_RIDGE = 1e-10  # cinfer_jax.core.jacobians
_SMALL_ANGLE_SQ = 1e-8  # cinfer_jax.core.geometry

# Raw parameters per model in the model's declaration order (the order constrain() runs
# in): name -> (shape, unit, orthogonal_to).
_PARAMS = {
    "point_on_plane": {"contact_body": ((3,), False, None), "normal_rotvec": ((2,), False, None),
                       "offset": ((), False, None)},
    "planar_relaxed": {"normal_rotvec": ((2,), False, None), "offset": ((), False, None)},
    "prismatic": {"body_axis": ((3,), True, None), "body_perp": ((3,), True, "body_axis"),
                  "line_rotvec": ((2,), False, None), "line_offset": ((2,), False, None)},
}
MODELS = tuple(_PARAMS)
METHODS = ("wrench", "kinematic")


# -- parameters ----------------------------------------------------------------------------

def flat_layout(model_name: str) -> list[tuple[str, tuple]]:
    """``[(name, shape), ...]`` in the order ``jax.flatten_util.ravel_pytree`` flattens the
    raw parameter dict (sorted keys, each leaf C-order)."""
    return [(name, _PARAMS[model_name][name][0]) for name in sorted(_PARAMS[model_name])]


def unflatten(model_name: str, x: np.ndarray) -> dict:
    """Flat raw vector -> dict of raw parameters (inverse of ravel_pytree)."""
    x = np.asarray(x, dtype=float)
    out, i = {}, 0
    for name, shape in flat_layout(model_name):
        size = math.prod(shape)
        out[name] = x[i:i + size].reshape(shape)
        i += size
    if i != x.size:
        raise ValueError(f"{model_name}: expected {i} raw parameters, got {x.size}")
    return out


def _safe_normalize(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """``v / max(|v|, eps)`` (zero stays zero)."""
    return v / max(math.sqrt(float(v @ v)), eps)


def constrain(model_name: str, raw: dict) -> dict:
    """Retraction (ConstraintModel.constrain): in declaration order, Gram-Schmidt
    ``x <- x - (x . o^) o^`` against ``orthogonal_to``, then normalise unit vectors."""
    out = {}
    for name, (_, unit, orth) in _PARAMS[model_name].items():
        v = np.asarray(raw[name], dtype=float)
        if orth is not None:
            other = _safe_normalize(out[orth])
            v = v - (v @ other) * other
        if unit:
            v = _safe_normalize(v)
        out[name] = v
    return out


def plane_frame(w_xy: np.ndarray) -> np.ndarray:
    """``exp([w]x)`` for ``w = (wx, wy, 0)``, Rodrigues
    ``I + sinc(t) W + (1 - cos t)/t^2 W^2`` with the Taylor branch below ``t^2 = 1e-8``.
    Column 2 is the plane normal / line direction."""
    w = np.array([w_xy[0], w_xy[1], 0.0])
    t_sq = float(w @ w)
    if t_sq < _SMALL_ANGLE_SQ:
        sinc, cosc = 1.0 - t_sq / 6.0, 0.5 - t_sq / 24.0
    else:
        t = math.sqrt(t_sq)
        sinc, cosc = math.sin(t) / t, (1.0 - math.cos(t)) / t_sq
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return np.eye(3) + sinc * W + cosc * (W @ W)


# -- quaternion kinematics, vectorised over samples ---------------------------------------

def _dot(a, b):
    """Row-wise dot product (broadcasting)."""
    return np.einsum("...i,...i->...", a, b)


def _cross(a, b):
    """Row-wise cross product (broadcasting); about twice as fast as np.cross on (N, 3)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack(np.broadcast_arrays(a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def rotate(q: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``A(q) c`` = ``(e0^2 - e.e) c + 2 e (e.c) + 2 e0 e x c``; q (N, 4), c (N, 3) or (3,)."""
    e0, e = q[:, :1], q[:, 1:]
    return (e0 * e0 - _dot(e, e)[:, None]) * c + 2.0 * e * _dot(e, c)[:, None] + 2.0 * e0 * _cross(e, c)


def phi_pi_row(q: np.ndarray, ac: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``Phi_pi`` row (N, 3) of the equation ``u . A(q) c``, given ``ac = A(q) c``:
    ``|q|^2 (A c) x u`` (equal to :func:`phi_pi_row_literal`)."""
    return _dot(q, q)[:, None] * _cross(ac, u)


def phi_pi_row_literal(q: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The same row as cinfer_jax.core.jacobians forms it: ``(u^T d(A c)/dq) (1/2) G^T A^T``."""
    return _q_row_to_pi(q, _row_dAc_dq(q, u, c))


def _row_dAc_dq(q: np.ndarray, u: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``u^T d(A(q) c)/dq`` (N, 4) for the quadratic ``A`` (c constant):
    ``d/de0 = 2 e0 (u.c) + 2 u.(e x c)``,
    ``d/de = -2 (u.c) e + 2 (e.c) u + 2 (u.e) c - 2 e0 u x c``."""
    e0, e = q[:, 0], q[:, 1:]
    u = np.broadcast_to(u, e.shape)
    c = np.broadcast_to(c, e.shape)
    uc = _dot(u, c)
    d0 = 2.0 * e0 * uc + 2.0 * _dot(u, _cross(e, c))
    de = (-2.0 * uc[:, None] * e + 2.0 * _dot(e, c)[:, None] * u + 2.0 * _dot(u, e)[:, None] * c
          - 2.0 * e0[:, None] * _cross(u, c))
    return np.concatenate([d0[:, None], de], axis=1)


def _q_row_to_pi(q: np.ndarray, row_q: np.ndarray) -> np.ndarray:
    """A row of ``Phi_q`` (N, 4) -> the row of ``Phi_pi = Phi_q (1/2) G^T A^T`` (N, 3),
    i.e. ``(1/2) A (G p)`` with ``G p = -p0 e - e x p_v + e0 p_v``."""
    e0, e = q[:, :1], q[:, 1:]
    gp = -row_q[:, :1] * e - _cross(e, row_q[:, 1:]) + e0 * row_q[:, 1:]
    return 0.5 * rotate(q, gp)


def _soft_unit(x: np.ndarray, scale: float) -> np.ndarray:
    """``x / sqrt(|x|^2 + scale^2)`` row-wise (cinfer_jax.core.geometry.soft_unit)."""
    return x / np.sqrt(_dot(x, x) + scale * scale)[:, None]


def _remove_along(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``x - (x . d) d`` row-wise."""
    return x - _dot(x, d)[:, None] * d


# -- the three models: phi, Jacobians, friction ----------------------------------------------
# Each returns (phi (N, k), Phi_r (N, k, 3), Phi_pi (N, k, 3), F_r (N, 3), N_r (N, 3)),
# the friction-resolved wrench only when ``wrench`` is true (None otherwise).

def _point_on_plane(alpha, r, q, v, omega, force, moment, wrench):
    """``phi = (d n - (r + A s_bar)) . n``; ``Phi_r = -n^T``, ``Phi_pi = |q|^2 n x s`` with
    ``s = A s_bar``.
    Friction (point contact at ``s = A s_bar``): ``v_s^ = soft_unit(v + omega x s, 2e-3)``,
    ``F_mu = (F . v_s^) v_s^``, ``F_r = F - F_mu``, ``N_r = N - s x F_mu``."""
    n = plane_frame(alpha["normal_rotvec"])[:, 2]
    s_bar = alpha["contact_body"]
    s = rotate(q, s_bar)
    phi = ((alpha["offset"] * n - (r + s)) @ n)[:, None]
    phi_r = np.broadcast_to(-n, r.shape)[:, None, :]
    phi_pi = phi_pi_row(q, s, -n)[:, None, :]
    if not wrench:
        return phi, phi_r, phi_pi, None, None
    v_s = _soft_unit(v + _cross(omega, s), LINEAR_SPEED_FLOOR)
    f_mu = _dot(force, v_s)[:, None] * v_s
    return phi, phi_r, phi_pi, force - f_mu, moment - _cross(s, f_mu)


def _planar_relaxed(alpha, r, q, v, omega, force, moment, wrench):
    """``phi = (d n - r) . n``; ``Phi_r = -n^T``, ``Phi_pi = 0``.  Friction:
    ``F_r = F - (F . v^) v^``, ``N_r = N - (N . w^) w^`` (floors 2e-3 m/s, 3e-2 rad/s)."""
    n = plane_frame(alpha["normal_rotvec"])[:, 2]
    phi = ((alpha["offset"] * n - r) @ n)[:, None]
    phi_r = np.broadcast_to(-n, r.shape)[:, None, :]
    phi_pi = np.zeros_like(phi_r)
    if not wrench:
        return phi, phi_r, phi_pi, None, None
    force_r = _remove_along(force, _soft_unit(v, LINEAR_SPEED_FLOOR))
    moment_r = _remove_along(moment, _soft_unit(omega, ANGULAR_SPEED_FLOOR))
    return phi, phi_r, phi_pi, force_r, moment_r


def _prismatic(alpha, r, q, v, omega, force, moment, wrench):
    """With ``E = exp([w]x)`` (columns e_x, e_y, e_z), ``s_bar`` / ``t_bar`` the retracted
    body axis / perpendicular::

        phi = [(E [dx dy 0] - r) . e_x, (...) . e_y, (A s_bar) . e_x, (A s_bar) . e_y, (A t_bar) . e_x]

    ``Phi_r`` rows ``-e_x^T, -e_y^T, 0, 0, 0``; ``Phi_pi`` rows ``0, 0, |q|^2 s x e_x,
    |q|^2 s x e_y, |q|^2 t x e_x`` (``s = A s_bar``, ``t = A t_bar``).  Friction: ``F_r = F - (F . v^) v^``, ``N_r = N``."""
    frame = plane_frame(alpha["line_rotvec"])
    ex, ey = frame[:, 0], frame[:, 1]
    s_bar, t_bar = alpha["body_axis"], alpha["body_perp"]
    s, t = rotate(q, s_bar), rotate(q, t_bar)
    rel = frame[:, :2] @ alpha["line_offset"] - r
    phi = np.stack([rel @ ex, rel @ ey, s @ ex, s @ ey, t @ ex], axis=1)
    n = r.shape[0]
    phi_r = np.zeros((n, 5, 3))
    phi_r[:, 0] = -ex
    phi_r[:, 1] = -ey
    phi_pi = np.zeros((n, 5, 3))
    q_sq = _dot(q, q)[:, None]
    phi_pi[:, 2] = q_sq * _cross(s, ex)
    phi_pi[:, 3] = q_sq * _cross(s, ey)
    phi_pi[:, 4] = q_sq * _cross(t, ex)
    if not wrench:
        return phi, phi_r, phi_pi, None, None
    force_r = _remove_along(force, _soft_unit(v, LINEAR_SPEED_FLOOR))
    return phi, phi_r, phi_pi, force_r, moment


_MODEL_FNS = {"point_on_plane": _point_on_plane, "planar_relaxed": _planar_relaxed, "prismatic": _prismatic}


# -- multipliers and the objective -------------------------------------------------------------

def multiplier_lsq(phi_r, phi_pi, force_r, moment_r, moment_weight=1.0, split: bool = False):
    """Per-sample ``min_lam |A lam - b|^2`` with ``A = [Phi_r^T; Phi_pi^T]`` (N, 6, k) and
    ``b = -[F_r; N_r]``: ``lam = (A^T A + rho I)^{-1} A^T b``,
    ``rho = 1e-10 (tr(A^T A)/k + 1e-12)``.  Returns ``|Phi_r^T lam + F_r|^2 +
    |Phi_pi^T lam + N_r|^2`` (N,).  ``moment_weight`` (per sample or scalar) multiplies
    the moment rows of ``A`` and ``b`` (cinfer_jax.core.jacobians.multiplier_lsq); ``split``
    returns the unweighted force and moment parts separately."""
    c = np.broadcast_to(np.asarray(moment_weight, dtype=float), (phi_r.shape[0],))[:, None, None]
    a = np.concatenate([phi_r, c * phi_pi], axis=2)  # (N, k, 6) = A^T
    b = -np.concatenate([force_r, c[:, 0] * moment_r], axis=1)  # (N, 6)
    k = a.shape[1]
    ata = a @ a.transpose(0, 2, 1)  # (N, k, k)
    atb = np.einsum("nkj,nj->nk", a, b)
    ridge = _RIDGE * (np.trace(ata, axis1=1, axis2=2) / k + 1e-12)
    if k == 1:
        lam = atb / (ata[:, :, 0] + ridge[:, None])
    else:
        lam = np.linalg.solve(ata + ridge[:, None, None] * np.eye(k), atb[:, :, None])[:, :, 0]
    res = np.einsum("nkj,nk->nj", a, lam) - b  # (N, 6): [Phi_r^T lam + F_r; c (Phi_pi^T lam + N_r)]
    f2, n2 = _dot(res[:, :3], res[:, :3]), _dot(res[:, 3:], res[:, 3:]) / c[:, 0, 0] ** 2
    return (f2, n2) if split else f2 + n2


# cinfer_jax.data.noise.MULTIPLES: scales are max(constant, multiple x the batch's noise estimate).
MULTIPLES = {"length": 2.5, "angle": 2.5, "force": 4.0, "moment": 4.0, "rest": 6.0}


def effective(batch: dict, length, force, angle, moment):
    """Per-sample ``(length, angle, force, moment, rest_linear, rest_angular)`` (N,) each
    from ``batch["noise"]`` (N, 6) (cinfer_jax.fitting.objectives.effective_scales); constants
    when the batch has no noise column."""
    n = len(batch["position"])
    noise = np.asarray(batch.get("noise", np.zeros((n, 6))), dtype=float)
    k = MULTIPLES
    return (np.maximum(length, k["length"] * noise[:, 0]), np.maximum(angle, k["angle"] * noise[:, 1]),
            np.maximum(force, k["force"] * noise[:, 2]), np.maximum(moment, k["moment"] * noise[:, 3]),
            np.maximum(LINEAR_SPEED_FLOOR, k["rest"] * noise[:, 4]), np.maximum(ANGULAR_SPEED_FLOOR, k["rest"] * noise[:, 5]))


def rest_gate(x: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """cinfer_jax.core.friction.rest_gate row-wise: ``x |x|^8 / (|x|^8 + c^8)``."""
    s2 = _dot(x, x) / threshold**2
    s8 = s2**4
    return x * (s8 / (s8 + 1.0))[:, None]


# Dimensionless (unit-vector) equations, scaled by an angle instead of a length
# (cinfer_jax.fitting.objectives.ObjectiveScales.angle, models' angular_rows).
ANGULAR_ROWS = {"prismatic": (2, 3, 4)}
ANGLE_SCALE = math.radians(1.0)


def admissible_twist(phi_r, phi_pi, v, omega, rest_linear, rest_angular):
    """cinfer_jax.fitting.objectives.admissible_twist row-wise: ``t - S C^T (C S C^T + rho I)^{-1} C t``
    with ``C = [Phi_r Phi_pi]`` (N, k, 6), ``S = diag(c_v^2 I, c_w^2 I)``,
    ``rho = 1e-10 (tr/k + tiny^0.5)``."""
    c = np.concatenate([phi_r, phi_pi], axis=2)
    metric = np.concatenate([np.repeat(rest_linear[:, None] ** 2, 3, 1), np.repeat(rest_angular[:, None] ** 2, 3, 1)], 1)
    twist = np.concatenate([v, omega], axis=1)
    cs = c * metric[:, None, :]
    gram = cs @ c.transpose(0, 2, 1)
    k = gram.shape[1]
    ridge = 1e-10 * (np.trace(gram, axis1=1, axis2=2) / k + np.sqrt(np.finfo(float).tiny))
    rhs = np.einsum("nkj,nj->nk", c, twist)
    y = np.linalg.solve(gram + ridge[:, None, None] * np.eye(k), rhs[:, :, None])[:, :, 0]
    twist = twist - np.einsum("nkj,nk->nj", cs, y)
    return twist[:, :3], twist[:, 3:]


def sample_terms(model_name: str, alpha: dict, batch: dict, method: str, length: float = 1e-3,
                 angle: float = ANGLE_SCALE, force: float = 0.3, moment: float = 0.03):
    """Per-sample ``(|Phi_i|^2 (m^2), kinematic error (dimensionless), |F_res|^2,
    |N_res|^2, effective scales)``; the kinematic error is the effective-variance form
    ``sum_j Phi_j^2 / S_j``, ``S_j = length^2 (angle^2) + s_p^2 |Phi_r,j|^2 + s_o^2
    |Phi_pi,j|^2``; velocities gated at rest and projected onto the admissible
    twists, moment rows weighted by ``force / moment`` scale, as in cinfer_jax."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    wrench = method == "wrench"
    eff = effective(batch, length, force, angle, moment)
    n = len(batch["position"])
    noise = np.asarray(batch.get("noise", np.zeros((n, 6))), dtype=float)
    fn = _MODEL_FNS[model_name]
    # Phi at the measured pose; the Jacobians and the friction rule (the wrench term's
    # regressors) at the smoothed pose, as cinfer_jax.fitting.objectives.kinematic_rows.
    smooth = (batch.get("smooth_position", batch["position"]), batch.get("smooth_quat", batch["quat"]))
    phi = fn(alpha, batch["position"], batch["quat"], None, None, None, None, False)[0]
    _, phi_r, phi_pi, _, _ = fn(alpha, *smooth, None, None, None, None, False)
    angular = list(ANGULAR_ROWS.get(model_name, ()))
    rows = np.full(phi.shape[1], length)
    rows[angular] = angle
    variance = (rows[None] ** 2 + noise[:, :1] ** 2 * np.sum(phi_r**2, axis=2)
                + noise[:, 1:2] ** 2 * np.sum(phi_pi**2, axis=2))
    kin = np.sum(phi**2 / variance, axis=1)
    to_length = np.ones((n, phi.shape[1]))
    to_length[:, angular] = (eff[0] / eff[1])[:, None]
    kin_m2 = _dot(phi * to_length, phi * to_length)  # dimensionless rows in metres at 1 mm per degree
    if not wrench:
        return kin_m2, kin, np.zeros_like(kin), np.zeros_like(kin), eff
    v = rest_gate(np.asarray(batch["velocity"], dtype=float), eff[4])
    omega = rest_gate(np.asarray(batch["angular_velocity"], dtype=float), eff[5])
    # The twist rows (cinfer_jax.fitting.objectives.twist_rows): the gated twist's violation of
    # Phi_r v + Phi_pi omega = 0 over its noise, each sample counting 1/m.
    rate = np.einsum("nkj,nj->nk", phi_r, v) + np.einsum("nkj,nj->nk", phi_pi, omega)
    s_v2 = noise[:, 4:5] ** 2 + (TWIST_FLOOR * LINEAR_SPEED_FLOOR) ** 2
    s_w2 = noise[:, 5:6] ** 2 + (TWIST_FLOOR * ANGULAR_SPEED_FLOOR) ** 2
    m = np.maximum(noise[:, 6:7], 1.0) if noise.shape[1] > 6 else np.ones((n, 1))
    twist_var = np.maximum((s_v2 * np.sum(phi_r**2, axis=2) + s_w2 * np.sum(phi_pi**2, axis=2)) * m,
                           np.finfo(float).tiny)
    twist = np.sum(rate**2 / twist_var, axis=1)
    v, omega = admissible_twist(phi_r, phi_pi, v, omega, eff[4], eff[5])
    _, _, _, force_r, moment_r = fn(alpha, *smooth, v, omega, batch["force"], batch["moment"], True)
    f2, n2 = multiplier_lsq(phi_r, phi_pi, force_r, moment_r, eff[2] / eff[3], split=True)
    return kin_m2, kin + twist, f2, n2, eff


def sample_errors(model_name: str, alpha: dict, batch: dict, method: str, length: float = 1e-3,
                  angle: float = ANGLE_SCALE) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample ``(|Phi_i|^2, LSQ_i)`` (wrench part zeros for "kinematic"); angular rows
    of ``Phi`` converted to metres at 1 mm per degree, as in cinfer_jax."""
    kin_m2, _, f2, n2, _ = sample_terms(model_name, alpha, batch, method, length, angle)
    return kin_m2, f2 + n2


def objective(model_name: str, x: np.ndarray, batch: dict, weights: np.ndarray, method: str,
              length: float = 1e-3, force: float = 0.3, angle: float = ANGLE_SCALE, moment: float = 0.03) -> float:
    """``J = sum_i w_i E_i`` (module docstring) for the flat raw vector ``x``
    (ravel_pytree order, see :func:`flat_layout`).  ``batch`` holds (N, .) float arrays
    position, quat, velocity, angular_velocity, force, moment, and optionally noise,
    smooth_position and smooth_quat (mask is ignored)."""
    alpha = constrain(model_name, unflatten(model_name, x))
    _, kin, f2, n2, eff = sample_terms(model_name, alpha, batch, method, length, angle, force, moment)
    return float(np.sum(np.asarray(weights) * (kin + f2 / eff[2]**2 + n2 / eff[3]**2)))

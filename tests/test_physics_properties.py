"""Physics properties, by Hypothesis (issue 52): the per-sample multiplier least squares,
the friction laws of :mod:`cinfer_jax.core.friction` as the registered models use them,
and the BIC's likelihood being a normalised density.  Host-side or tiny programs: no fit.

Examples are drawn by Hypothesis (derandomized, so a run is reproducible; small
``max_examples``); nothing here was tuned on them.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import cinfer_jax as cj
from cinfer_jax.core import friction
from cinfer_jax.core.geometry import rotation_matrix
from cinfer_jax.core.jacobians import multiplier_lsq
from cinfer_jax.inference.bic import bic_scores
from cinfer_jax.inference.metrics import SampleMetrics

MODELS = cj.list_models()
PROPERTY = settings(max_examples=20, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
V0, W0 = friction.LINEAR_SPEED_FLOOR, friction.ANGULAR_SPEED_FLOOR


def _vectors(n, scale=1.0):
    return hnp.arrays(np.float64, (n, 3), elements=st.floats(-scale, scale, allow_nan=False, allow_infinity=False))


# -- (a) the multiplier least squares -----------------------------------------------------

_lsq = jax.jit(multiplier_lsq)


@PROPERTY
@given(k=st.integers(1, 5), data=st.data())
def test_a_wrench_in_the_constraint_span_is_explained_exactly(k, data):
    """``F = -Phi_r^T lam``, ``N = -Phi_pi^T lam`` (the reaction of virtual work, paper
    Section III-B) for any full-rank Jacobians and multipliers: the least squares returns
    ``lam`` and no residual, for any moment weight; adding a wrench orthogonal to the span
    (in the weighted metric) leaves ``lam`` and comes back as the residual."""
    phi_r = data.draw(hnp.arrays(np.float64, (k, 3), elements=st.floats(-2, 2)), label="phi_r")
    phi_pi = data.draw(hnp.arrays(np.float64, (k, 3), elements=st.floats(-2, 2)), label="phi_pi")
    lam = data.draw(hnp.arrays(np.float64, (k,), elements=st.floats(-10, 10)), label="lam")
    c = data.draw(st.floats(0.1, 10.0), label="moment_weight")
    a = np.concatenate([phi_r.T, c * phi_pi.T])  # (6, k), the weighted design matrix
    s = np.linalg.svd(a, compute_uv=False)
    assume(s[0] > 0.1 and s[-1] > 0.1 * s[0])  # full rank, condition <= 10 (else lam is not identified)
    fit = _lsq(jnp.asarray(phi_r), jnp.asarray(phi_pi), jnp.asarray(-phi_r.T @ lam), jnp.asarray(-phi_pi.T @ lam), c)
    scale = 1.0 + np.abs(lam).max()
    np.testing.assert_allclose(fit.multipliers, lam, rtol=1e-6, atol=1e-7 * scale * (s[0] / s[-1]) ** 2)
    assert float(fit.squared_error) < 1e-14 * scale**2 * (s[0] / s[-1]) ** 4
    # plus a wrench orthogonal to the (weighted) span: lam unchanged, it is the residual
    extra = data.draw(hnp.arrays(np.float64, (6,), elements=st.floats(-5, 5)), label="extra")
    q, _ = np.linalg.qr(a, mode="complete")
    extra = q[:, k:] @ (q[:, k:].T @ extra)  # in the weighted coordinates (F, c N)
    force, moment = -phi_r.T @ lam + extra[:3], -phi_pi.T @ lam + extra[3:] / c
    fit = _lsq(jnp.asarray(phi_r), jnp.asarray(phi_pi), jnp.asarray(force), jnp.asarray(moment), c)
    np.testing.assert_allclose(fit.multipliers, lam, rtol=1e-6, atol=1e-7 * scale * (s[0] / s[-1]) ** 2)
    np.testing.assert_allclose(fit.force_residual, extra[:3], atol=1e-7 * scale * (s[0] / s[-1]) ** 2)
    np.testing.assert_allclose(fit.moment_residual, extra[3:] / c, atol=1e-7 * scale * (s[0] / s[-1]) ** 2)


# -- (b) friction removal -----------------------------------------------------------------

def _unit_quat(x):
    x = np.asarray(x, float)
    return x / np.linalg.norm(x)


@functools.lru_cache(maxsize=None)
def _remove(name):
    model = cj.get_model(name)
    return jax.jit(lambda r, q, v, w, f, n, alpha: model.friction(r, q, v, w, f, n, model.constrain(alpha)))


def _gate(speed2, floor):
    """What a soft-unit direction leaves of a component along it: ``floor^2 / (s^2 + floor^2)``."""
    return floor**2 / (speed2 + floor**2)


def _parallel(a, b, tol, floor=1e-10):
    """``a`` along ``b``: the part of ``a`` across ``b`` below ``tol |a|`` (or ``floor``, round-off)."""
    across = np.linalg.norm(np.cross(a, b)) / max(np.linalg.norm(b), 1e-300)
    return across <= tol * np.linalg.norm(a) + floor


@pytest.mark.parametrize("name", MODELS)
@PROPERTY
@given(vectors=_vectors(6), quat=st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda x: np.linalg.norm(x) > 0.3),
       seed=st.integers(0, 2**31 - 1))
def test_friction_removal_leaves_nothing_along_the_sliding_direction(name, vectors, quat, seed):
    """Each model's friction law (paper Appendix A) removes, from the measured wrench, the
    component along the sliding direction (the contact point's velocity for a point contact,
    ``v`` and ``omega`` for sliding and spinning, the work about ``omega`` for a hinge, the
    axis' slide and turn for a cylinder, the thread's motion for a screw) and nothing else:
    what is left along it is the speed floor's share ``v0^2 / (|v|^2 + v0^2)`` of the
    measurement's exactly (the soft unit vector), the removed part lies along the direction
    (or is the moment of a force removed at the contact), and the rule is linear in the
    wrench.  Random poses, parameters, twists and wrenches."""
    model = cj.get_model(name)
    rng = np.random.default_rng(seed)
    r, v, w, force, moment, force2 = (np.asarray(x) for x in vectors)
    v, w = 0.5 * v, 2.0 * w
    q = _unit_quat(quat)
    raw = {k: rng.normal(scale=0.2 if p.is_length else 1.0, size=p.shape) for k, p in model.params.items()}
    alpha = model.constrain({k: jnp.asarray(x) for k, x in raw.items()})
    remove = _remove(name)
    args = [jnp.asarray(x) for x in (r, q, v, w)]
    f_r, n_r = (np.asarray(x) for x in remove(*args, jnp.asarray(force), jnp.asarray(moment), raw))
    rule = model.friction
    scale = 1.0 + np.abs(np.concatenate([force, moment])).max()
    tol = 1e-10 * scale
    if isinstance(rule, friction.PointContact):
        s = np.asarray(rotation_matrix(jnp.asarray(q))) @ np.asarray(alpha[rule.contact_param])
        v_s = v + np.cross(w, s)
        assert abs(f_r @ v_s - (force @ v_s) * _gate(v_s @ v_s, V0)) < tol * (1 + np.linalg.norm(v_s))
        assert _parallel(force - f_r, v_s, 1e-8)
        np.testing.assert_allclose(n_r, moment - np.cross(s, force - f_r), atol=tol)  # removed through the contact
    elif isinstance(rule, (friction.SlidingAndSpinning, friction.Sliding, friction.Spinning)):
        slides = not isinstance(rule, friction.Spinning)
        spins = not isinstance(rule, friction.Sliding)
        if slides:
            assert abs(f_r @ v - (force @ v) * _gate(v @ v, V0)) < tol * (1 + np.linalg.norm(v))
            assert _parallel(force - f_r, v, 1e-8)
        else:
            np.testing.assert_array_equal(f_r, force)
        if spins:
            assert abs(n_r @ w - (moment @ w) * _gate(w @ w, W0)) < tol * (1 + np.linalg.norm(w))
            assert _parallel(moment - n_r, w, 1e-8)
        else:
            np.testing.assert_array_equal(n_r, moment)
    elif isinstance(rule, friction.RotationWork):
        np.testing.assert_array_equal(f_r, force)  # all force is reaction
        work = v @ force + w @ moment
        assert abs(v @ f_r + w @ n_r - work * _gate(w @ w, W0)) < tol * (1 + np.linalg.norm(v) + np.linalg.norm(w))
        assert _parallel(moment - n_r, w, 1e-8)
    elif isinstance(rule, friction.SlideAndTurn):
        a, p = np.asarray(rule.axis(alpha)), np.asarray(rule.point(alpha))
        slide, turn = a @ (v + np.cross(w, p - r)), a @ w
        assert abs(f_r @ a - (force @ a) * _gate(slide**2, V0)) < tol
        assert _parallel(force - f_r, a, 1e-8)
        about_p, about_p_r = moment + np.cross(r - p, force), n_r + np.cross(r - p, f_r)
        assert abs(about_p_r @ a - (about_p @ a) * _gate(turn**2, W0)) < tol * (1 + np.linalg.norm(r - p))
        assert _parallel(about_p - about_p_r, a, 1e-8)  # the couple removed is about the axis
    elif isinstance(rule, friction.Thread):
        a, p, h = np.asarray(rule.axis(alpha)), np.asarray(rule.point(alpha)), float(rule.pitch(alpha))
        np.testing.assert_array_equal(f_r, force)
        motion = h * a + np.cross(a, r - p)  # the joint's unit-rate twist: omega = a, v = motion
        q_meas, q_left = force @ motion + moment @ a, f_r @ motion + n_r @ a
        assert abs(q_left - q_meas * _gate((a @ w) ** 2, W0)) < tol * (1 + np.linalg.norm(motion))
        assert _parallel(moment - n_r, a, 1e-8)
    elif isinstance(rule, friction.Frictionless):
        np.testing.assert_array_equal(f_r, force)
        np.testing.assert_array_equal(n_r, moment)
    # linear in the measured wrench at a given twist (every rule: a projection)
    f2, n2 = (np.asarray(x) for x in remove(*args, jnp.asarray(force2), jnp.asarray(-moment), raw))
    f12, n12 = (np.asarray(x) for x in remove(*args, jnp.asarray(force + 2 * force2), jnp.asarray(moment - 2 * moment), raw))
    np.testing.assert_allclose(f12, f_r + 2 * f2, atol=tol)
    np.testing.assert_allclose(n12, n_r + 2 * n2, atol=tol)


def test_every_built_in_friction_law_has_its_property_above():
    """The property test knows each built-in law (a new built-in law must say what it removes)."""
    known = (friction.PointContact, friction.SlidingAndSpinning, friction.Sliding, friction.Spinning,
             friction.RotationWork, friction.SlideAndTurn, friction.Thread, friction.Frictionless)
    built_in = [m for m in MODELS if cj.get_model(m).phi.__module__.startswith("cinfer_jax.models.")]
    assert built_in and all(isinstance(cj.get_model(m).friction, known) for m in built_in)


# -- the BIC's likelihood is a normalised density -----------------------------------------

UNITS = (1e-3, np.deg2rad(1.0), 0.3, 0.03)


def _radial_mass(log_density, dims: int) -> float:
    """``int_{R^dims} exp(log_density(|x|)) dx`` by the radial integral (trapezoids)."""
    radius = np.linspace(0.0, 14.0, 2801)
    shell = 2.0 * math.pi ** (dims / 2) / math.gamma(dims / 2) * radius ** (dims - 1)
    return float(np.trapezoid(np.exp(log_density(radius)) * shell, radius))


@pytest.mark.parametrize("name", MODELS)
def test_bic_sample_likelihood_integrates_to_one(name):
    """The BIC's per-sample likelihood (no outliers, one sample: no parameter penalty) is a
    probability density of the 6-D pose residual and, given it, of the 6-D wrench residual:
    Gaussian (unit per-axis deviation) over the ``6 - DOF`` constrained pose directions and
    uniform over a width ``W`` along the ``DOF`` free ones, and Gaussian over the
    ``6 - k`` wrench directions the reaction cannot take up and uniform over the ``k``
    multipliers.  Each integrates to 1 (the radial integral times ``W^free``): a wrong
    dimension count in either term (``6 - k`` off by one) is off by ``sqrt(2 pi)``."""
    model = cj.get_model(name)
    dof, k = model.dof, model.num_equations
    widths = (3.0, 2.0)  # ln W_pose, ln W_wrench

    def scores(z_pose, z_wrench):
        m = SampleMetrics(np.array([np.sqrt(z_pose) * UNITS[0]]), np.zeros(1), np.zeros(1), np.zeros(1),
                          np.array([np.sqrt(z_wrench) * UNITS[2]]), np.zeros(1))
        both, kin = bic_scores({name: m}, UNITS, widths=widths, outlier_fraction=1e-300)
        return both[name], kin[name]

    table = {r: scores(r * r, 0.0) for r in np.linspace(0.0, 14.0, 2801)}
    kinematic = _radial_mass(lambda rs: np.array([table[r][1] for r in rs]), 6 - dof) * math.exp(widths[0]) ** dof
    assert kinematic == pytest.approx(1.0, rel=1e-4)  # the quadrature is good to ~2e-6
    at_zero = scores(0.0, 0.0)[1]
    wrench = _radial_mass(lambda rs: np.array([scores(0.0, r * r)[0] - at_zero for r in rs]), 6 - k) \
        * math.exp(widths[1]) ** k
    assert wrench == pytest.approx(1.0, rel=1e-4)

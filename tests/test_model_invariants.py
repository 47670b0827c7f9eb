"""Every registered model's invariants in the default run, cheaply (issue 52): no fitting
program, one small jitted program per model, float64, a handful of samples.

Parametrised over ``cinfer_jax.models.list_models()`` when this module is collected, so a
model registered before collection (a user's ``--models-from`` module imported by a
conftest or plugin) is covered like a built-in.  Per model, one program evaluates, on
``K`` samples of a 0.5 s synthetic recording with friction and noise (seed 1000 + the
model's index: held out, never used to tune anything) at parameters 0.02 off the truth:

* ``phi`` (and the value ``phi_and_jacobians`` returns with its Jacobians), ``Phi_r`` and
  ``Phi_pi`` against central finite differences (``r +- h e_j``, ``exp(+-h e_j) (x) q``,
  the world-frame virtual rotation of Appendix B) and ``Phi_pi`` against ``jacfwd``
  through that rotation; ``phi`` vanishes at the truth on the noise-free trajectory;
* the objective's gradient for both methods (wrench and kinematic): ``jax.grad`` of
  :func:`cinfer_jax.fitting.objectives.objective` and the Gauss-Newton gradient
  ``2 J^T r`` of :func:`~cinfer_jax.fitting.objectives.residuals` (what the
  Levenberg-Marquardt solver uses; equal by variable projection) against central finite
  differences of the objective;
* a rigid change of the world frame (Hypothesis: rotation and translation drawn): the
  per-sample constraint residual ``|Phi|^2``, the friction-resolved wrench residuals
  ``|F_res|^2``, ``|N_res|^2`` of the transformed recording at the transformed parameters
  equal the original's, and under a translation the whole objective does (both methods);
* a change of units (metres -> millimetres, lengths x 1000): length rows of ``Phi``
  scale by 1000, angular rows stay, the geometry's directions stay, its points scale.

The same program is evaluated for every case of a model (no retrace: same shapes), so the
whole check costs one compile per model.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from jax.flatten_util import ravel_pytree

import cinfer_jax as cj
from cinfer_jax.core import geometry as g
from cinfer_jax.core.jacobians import phi_and_jacobians
from cinfer_jax.data.batch import batch_from_demo
from cinfer_jax.fitting.objectives import ObjectiveScales, objective, residuals
from cinfer_jax.models import line_params, plane_params
from cinfer_jax.models.geometry_types import Direction, Length, Pitch, PlaneOffset, Point
from cinfer_jax.synthetic import generator as synthetic

MODELS = cj.list_models()
K = 6  # samples per model: the identities hold per sample, a few poses suffice
H = 1e-6  # central-difference step (error ~ h^2 f''' + eps / h: ~1e-10 relative here)
SCALES = ObjectiveScales()  # the default (adaptive) objective the fits use
METHODS = ("wrench", "kinematic")
HYPOTHESIS = settings(max_examples=10, deadline=None, derandomize=True,
                      suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _seed(name: str) -> int:
    """Held-out seeds >= 1000 (one per model), not used to tune anything."""
    return 1000 + (MODELS.index(name) if name in MODELS else 99)


class _Case:
    """One model's data: ``batch`` (K samples), raw parameters off the truth, the truth
    on the noise-free trajectory; built from the model's sampler, or random poses,
    wrenches and parameters for a model without one (the identities hold anywhere)."""

    def __init__(self, name: str):
        model = self.model = cj.get_model(name)
        seed = _seed(name)
        rng = np.random.default_rng(seed)
        self.held = {k for k, p in model.params.items() if p.gauge}  # held for differentiation by design
        if model.sampler is not None:
            demo, truth = synthetic.generate(model, seed=seed, config=synthetic.SyntheticConfig(duration=0.5))
            full = batch_from_demo(demo)
            idx = np.sort(rng.choice(len(demo), K, replace=False))
            self.batch = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)[idx]), full)
            self.truth = {k: np.asarray(v, float) for k, v in truth.params.items()}
            raw = {k: v + (0.0 if k in self.held else 0.02) * rng.normal(size=np.shape(v)) for k, v in self.truth.items()}
            # The noise-free trajectory the recording was made from: the sampler's first draws.
            t = np.arange(len(demo)) / 120.0
            position, quat, _ = model.sampler(np.random.default_rng(seed), t, synthetic.SyntheticConfig(duration=0.5))
            self.clean = (jnp.asarray(np.asarray(position)[idx]), jnp.asarray(np.asarray(quat)[idx]))
        else:
            self.batch = _random_batch(rng)
            raw = {n: rng.normal(scale=0.2 if p.is_length else 1.0, size=p.shape) for n, p in model.params.items()}
            self.truth, self.clean = None, None
        self.flat, self.unravel = ravel_pytree({k: jnp.asarray(raw[k]) for k in model.params})
        self.free = np.asarray(ravel_pytree({k: jnp.full(np.shape(raw[k]), k not in self.held)
                                             for k in model.params})[0])
        self.steps = H * jnp.eye(self.flat.shape[0])[self.free]
        self.weights = jnp.full(K, 1.0 / K)

    def run(self, flat=None, batch=None):
        return _program(self.model.name, self.unravel)(self.flat if flat is None else flat, self.steps,
                                                         self.batch if batch is None else batch, self.weights)


def _random_batch(rng):
    from cinfer_jax.data.batch import SampleBatch  # noqa: PLC0415

    q = rng.normal(size=(K, 4))
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    r = rng.normal(scale=0.3, size=(K, 3))
    noise = np.tile([3e-4, 5e-3, 0.05, 5e-3, 5e-3, 5e-2, 3.0], (K, 1))
    return SampleBatch(jnp.asarray(r), jnp.asarray(q), *(jnp.asarray(rng.normal(scale=s, size=(K, 3))) for s in (0.1, 0.5, 2.0, 0.2)),
                       mask=jnp.ones(K), noise=jnp.asarray(noise), smooth_position=jnp.asarray(r),
                       smooth_quat=jnp.asarray(q), turned=jnp.zeros((K, 3)))


@functools.lru_cache(maxsize=None)
def _case(name: str) -> _Case:
    return _Case(name)


# These programs are small and run once: XLA's optimisation passes would cost more than
# they save (compile ~2.5x faster at level 0; the values are the same IEEE arithmetic).
QUICK_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def quick_jit(fn, *args):
    """``fn`` compiled for ``args``' shapes with :data:`QUICK_COMPILE`."""
    return jax.jit(fn).lower(*args).compile(compiler_options=QUICK_COMPILE)


@functools.lru_cache(maxsize=None)
def _program(name: str, unravel):
    """One compiled program per model: the Jacobians at the batch's poses three ways, and
    per method the objective's value, the residual vector, its Gauss-Newton gradient and
    central differences of its squared norm."""
    model = cj.get_model(name)

    def run(flat, steps, batch, weights):
        alpha = model.constrain(unravel(flat))
        eye = H * jnp.eye(3)

        def at(r, q):
            value, phi_r, phi_pi = phi_and_jacobians(model.phi, r, q, alpha)
            rot = jax.vmap(lambda e: model.phi(r, g.quat_multiply(g.quat_exp(e), q), alpha))
            pos = jax.vmap(lambda e: model.phi(r + e, q, alpha))
            direct = jax.jacfwd(lambda e: model.phi(r, g.quat_multiply(g.quat_exp(e), q), alpha))(jnp.zeros(3))
            return dict(phi=value, phi_plain=model.phi(r, q, alpha), phi_r=phi_r, phi_pi=phi_pi, direct=direct,
                        fd_r=(pos(eye) - pos(-eye)).T / (2 * H), fd_pi=(rot(eye) - rot(-eye)).T / (2 * H))

        out = {"jac": jax.vmap(at)(batch.position, batch.quat)}
        for method in METHODS:
            def res(x, method=method):
                value = residuals(unravel(x), batch, weights, model, method, SCALES)
                return value, value

            def f(x, method=method):
                return objective(unravel(x), batch, weights, model, method, SCALES)

            jac, r = jax.jacfwd(res, has_aux=True)(flat)  # one trace for the value and its Jacobian
            values = jax.vmap(f)(jnp.concatenate([flat[None], flat + steps, flat - steps]))
            p = steps.shape[0]
            out[method] = dict(value=values[0], res=r, gauss_newton=2.0 * jac.T @ r,
                               fd=(values[1:p + 1] - values[p + 1:]) / (2 * H))
        return out

    compiled = {}

    def call(*args):
        if "program" not in compiled:
            compiled["program"] = quick_jit(run, *args)
        return compiled["program"](*args)

    return call


@functools.lru_cache(maxsize=None)
def _baseline(name: str):
    return jax.tree_util.tree_map(np.asarray, _case(name).run())


@pytest.mark.parametrize("name", MODELS)
def test_phi_and_its_jacobians_match_finite_differences(name):
    """Phi_r, Phi_pi (Appendix B) at K poses and parameters off the truth: equal to central
    differences through ``r`` and through the world-frame rotation ``exp(dpi) (x) q``, and
    ``Phi_pi`` to ``jacfwd`` through that rotation; the value computed with them is
    ``phi``'s; ``phi`` vanishes on the noise-free trajectory at the truth."""
    case = _case(name)
    jac = _baseline(name)["jac"]
    k = case.model.num_equations
    assert jac["phi"].shape == (K, k) and jac["phi_r"].shape == (K, k, 3) and jac["phi_pi"].shape == (K, k, 3)
    np.testing.assert_allclose(jac["phi"], jac["phi_plain"], rtol=1e-12, atol=1e-14)
    for exact, fd in (("phi_r", "fd_r"), ("phi_pi", "fd_pi"), ("phi_pi", "direct")):
        scale = max(1.0, float(np.max(np.abs(jac[exact]))))
        np.testing.assert_allclose(jac[exact], jac[fd], rtol=1e-6, atol=1e-7 * scale, err_msg=f"{name}: {exact} vs {fd}")
    # Not vacuous: the Jacobians are not all zero and they differ from pose to pose.
    assert np.max(np.abs(jac["phi_pi"])) + np.max(np.abs(jac["phi_r"])) > 1e-3
    if case.clean is not None:
        truth = case.model.constrain({k: jnp.asarray(v) for k, v in case.truth.items()})
        on = jax.vmap(case.model.phi, in_axes=(0, 0, None))(*case.clean, truth)
        assert float(jnp.max(jnp.abs(on))) < 1e-9, f"{name}: phi does not vanish on the sampler's trajectory"


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", MODELS)
def test_objective_gradient_matches_finite_differences(name, method):
    """The gradient the Levenberg-Marquardt solver uses, ``2 J^T r`` of the residual
    vector with the multipliers held fixed, equals central differences of the objective
    (``|r|^2``, itself checked equal to :func:`objective`), for each method, away from the
    optimum: a quantity wrongly held fixed (the friction-resolved residual turns with the
    sliding direction, the Sampson variance with the parameters) drops a first-order term.
    A gauge parameter (the screw's reference vector) is held by design and left out."""
    case = _case(name)
    out = _baseline(name)[method]
    k = case.model.num_equations
    rows = out["res"].reshape(K, -1)
    assert rows.shape[1] == (k if method == "kinematic" else 2 * k + 6)  # kinematic | force, moment | twist
    np.testing.assert_allclose(out["value"], out["res"] @ out["res"], rtol=1e-10)  # objective = |residuals|^2
    fd, got = out["fd"], out["gauss_newton"][case.free]
    assert np.max(np.abs(fd)) > 0.0 and np.all(np.isfinite(got))
    np.testing.assert_allclose(got, fd, rtol=1e-4, atol=1e-4 * np.max(np.abs(fd)), err_msg=f"{name} {method}")
    if method == "wrench":  # the data carry a wrench that the constraint does not explain exactly
        assert np.all(np.sum(rows[:, k:k + 3] ** 2, axis=1) > 0.0)


# -- a rigid change of the world frame ------------------------------------------------------

BODY_PARAMS = {"contact_body", "body_normal", "body_axis", "body_perp", "body_offset", "body_ref", "radius", "pitch"}


def _moved_params(alpha: dict, rot: np.ndarray, shift: np.ndarray) -> dict | None:
    """The parameters of the same constraint in the world ``x' = R x + t`` (from the
    geometry: planes and lines re-parameterised through ``plane_params`` / ``line_params``),
    or ``None`` for a parameter whose transformation is not known here (a user's model; the
    screw's helix phase, measured from an axis frame that turns with the world)."""
    a = {k: np.asarray(v, float) for k, v in alpha.items()}
    out = {k: v for k, v in a.items() if k in BODY_PARAMS}
    known = set(out)
    if "normal_rotvec" in a and "offset" in a:
        n = np.asarray(g.plane_frame(jnp.asarray(a["normal_rotvec"])))[:, 2]
        p = plane_params(jnp.asarray(rot @ n), jnp.asarray(rot @ (a["offset"] * n) + shift))
        out.update({k: np.asarray(v) for k, v in p.items()})
        known |= {"normal_rotvec", "offset"}
    for w, offset in (("line_rotvec", "line_offset"), ("axis_rotvec", "axis_offset")):
        if w in a and offset in a:
            frame = np.asarray(g.plane_frame(jnp.asarray(a[w])))
            p = line_params(jnp.asarray(rot @ frame[:, 2]), jnp.asarray(rot @ (frame[:, :2] @ a[offset]) + shift))
            out[w], out[offset] = np.asarray(p["line_rotvec"]), np.asarray(p["line_offset"])
            known |= {w, offset}
            if "phase" in a:  # c . a - h theta - d: only a translation keeps the axis frame (and theta)
                if not np.allclose(rot, np.eye(3)):
                    return None
                out["phase"] = a["phase"] + frame[:, 2] @ shift
                known.add("phase")
    if "body_perp" in a and "line_rotvec" in a and not np.allclose(rot, np.eye(3)):
        return None  # the prismatic roll row locks body_perp to the line frame's x axis, which does not turn with R
    if "center" in a:
        out["center"] = rot @ a["center"] + shift
        known.add("center")
        if "axis_rotvec" in a and "axis_offset" not in a:
            axis = np.asarray(g.plane_frame(jnp.asarray(a["axis_rotvec"])))[:, 2]
            out["axis_rotvec"] = np.asarray(g.rotvec_xy_from_direction(jnp.asarray(rot @ axis)))
            known.add("axis_rotvec")
    return out if known == set(a) else None


def _moved_batch(batch, quat_r: np.ndarray, shift: np.ndarray):
    rot = np.asarray(g.rotation_matrix(jnp.asarray(quat_r)))
    turn = lambda x: jnp.asarray(np.asarray(x) @ rot.T)  # noqa: E731
    move = lambda x: jnp.asarray(np.asarray(x) @ rot.T + shift)  # noqa: E731
    spin = lambda q: jax.vmap(lambda x: g.quat_multiply(jnp.asarray(quat_r), x))(q)  # noqa: E731
    return batch._replace(position=move(batch.position), quat=spin(batch.quat), velocity=turn(batch.velocity),
                          angular_velocity=turn(batch.angular_velocity), force=turn(batch.force),
                          moment=turn(batch.moment), smooth_position=move(batch.smooth_position),
                          smooth_quat=spin(batch.smooth_quat), turned=turn(batch.turned))


_UNIT = st.floats(-1.0, 1.0, allow_nan=False)
_ROTATIONS = st.tuples(*[_UNIT] * 4).filter(lambda v: np.linalg.norm(v) > 0.2)
_SHIFTS = st.tuples(*[st.floats(-2.0, 2.0, allow_nan=False)] * 3)


def _moved(name, quat_r, shift):
    case = _case(name)
    quat_r = np.asarray(quat_r) / np.linalg.norm(quat_r)
    rot = np.asarray(g.rotation_matrix(jnp.asarray(quat_r)))
    alpha = case.model.constrain(case.unravel(case.flat))
    moved = _moved_params(alpha, rot, np.asarray(shift))
    if moved is None:
        return None
    flat = ravel_pytree({k: jnp.asarray(moved[k]) for k in case.model.params})[0]
    return jax.tree_util.tree_map(np.asarray, case.run(flat, _moved_batch(case.batch, quat_r, np.asarray(shift))))


RIGID = [m for m in MODELS if _moved_params(cj.get_model(m).zeros(), np.diag([1.0, -1.0, -1.0]), np.ones(3)) is not None]


@pytest.mark.parametrize("name", RIGID)
@HYPOTHESIS
@given(quat_r=_ROTATIONS, shift=_SHIFTS)
def test_constraint_and_wrench_residuals_do_not_depend_on_the_world_frame(name, quat_r, shift):
    """Physics does not know where the world frame is: after ``x' = R x + t`` (poses,
    twists and wrenches transformed, the constraint's parameters with them) each sample's
    ``|Phi|^2`` (length and angular rows apart) and the friction-resolved wrench residual
    ``|F_res|``, ``|N_res|`` the multipliers leave are unchanged (a row rotation inside
    ``Phi``, a plane or line frame re-parameterised, does not change the norms).  The
    prismatic model's rotation case is left out: its roll row locks ``body_perp`` to the
    line parameterisation's frame, which does not turn with the world (a parameterisation
    choice, no physics); its translations are checked below.  The screw likewise (its
    helix phase is measured from that frame)."""
    base, moved = _baseline(name), _moved(name, quat_r, shift)
    assert moved is not None
    model = cj.get_model(name)
    k = model.num_equations
    angular = np.isin(np.arange(k), model.angular_rows)
    for rows in (~angular, angular):  # lengths and angles: each block's norm (rows may turn into each other)
        np.testing.assert_allclose(np.sum(moved["jac"]["phi"][:, rows] ** 2, axis=1),
                                   np.sum(base["jac"]["phi"][:, rows] ** 2, axis=1), rtol=1e-7, atol=1e-20)
    wrench, wrench_moved = base["wrench"]["res"].reshape(K, -1), moved["wrench"]["res"].reshape(K, -1)
    for block in (slice(k, k + 3), slice(k + 3, k + 6)):  # |F_res|, |N_res| (world vectors: they turn with R)
        np.testing.assert_allclose(np.linalg.norm(wrench_moved[:, block], axis=1),
                                   np.linalg.norm(wrench[:, block], axis=1), rtol=1e-7, atol=1e-12)
    assert np.max(np.abs(base["jac"]["phi"])) > 1e-6  # off the constraint: not a comparison of zeros


@pytest.mark.parametrize("name", MODELS)
@HYPOTHESIS
@given(shift=_SHIFTS)
def test_objective_does_not_depend_on_where_the_world_origin_is(name, shift):
    """A translated world (the rotation the identity): the whole objective, both methods,
    is unchanged (nothing in it may depend on the origin's place: a moment about the world
    origin instead of the tracked one, an offset compared with a position)."""
    moved = _moved(name, (1.0, 0.0, 0.0, 0.0), shift)
    if moved is None:
        pytest.skip(f"{name}: how its parameters move with the world is not known to this test")
    base = _baseline(name)
    for method in METHODS:
        np.testing.assert_allclose(moved[method]["value"], base[method]["value"], rtol=1e-8, err_msg=method)


# Measured (2026-12-25, these samples, parameters 0.02 off the truth, two rotations): the
# objective changes by 0.3-1 % (axial), 0.9-5 % (point-on-line), 0.3-8 % (ball joint),
# 0.04-11 % (cylindrical) and 3e-6 (planar) when the world is turned, as each row of Phi is
# divided by its own Sampson variance (fitting.objectives.kinematic_rows: "per row, the
# noise correlation between rows is left out") and these models' rows are components
# along world or parameterisation axes that turn with the frame.  A fit of the same
# recording in another world frame is then a (slightly) different estimate.  Reported in
# issue 52; strict, so the test says when it is fixed.
FRAME_DEPENDENT = {"point_on_line", "planar", "axial", "ball_joint", "cylindrical"}


@pytest.mark.parametrize("name", [pytest.param(m, marks=pytest.mark.xfail(
    strict=True, reason="per-row Sampson weights turn with the frame (issue 52)")) if m in FRAME_DEPENDENT else m
    for m in RIGID])
def test_objective_does_not_depend_on_how_the_world_is_turned(name):
    """The whole objective, both methods, after a rotation and translation of the world
    (fixed draws): equal for models whose rows' weights do not depend on the frame."""
    base = _baseline(name)
    for quat_r in ((0.9, 0.3, -0.2, 0.1), (0.2, 0.9, 0.1, -0.4)):
        moved = _moved(name, quat_r, (0.3, -0.5, 0.8))
        for method in METHODS:
            np.testing.assert_allclose(moved[method]["value"], base[method]["value"], rtol=1e-8, err_msg=method)


# -- metres and millimetres ---------------------------------------------------------------


@pytest.mark.parametrize("name", MODELS)
def test_millimetres_scale_lengths_and_keep_angles_and_directions(name):
    """Lengths x 1000 (positions and every length parameter): the length rows of ``Phi``
    are x 1000 and the angular rows (``model.angular_rows``) unchanged, and so the
    Jacobians: ``Phi_r`` unchanged in length rows and / 1000 in angular ones, ``Phi_pi``
    x 1000 in length rows and unchanged in angular ones; the geometry's directions (plane
    normal, axis, line direction) are the same and its points and lengths x 1000."""
    case, model = _case(name), cj.get_model(name)
    raw = case.unravel(case.flat)
    mm = {k: v * (1000.0 if model.params[k].is_length else 1.0) for k, v in raw.items()}
    flat = ravel_pytree({k: mm[k] for k in model.params})[0]
    batch = case.batch._replace(position=1000.0 * case.batch.position, smooth_position=1000.0 * case.batch.smooth_position)
    jac, jac_mm = _baseline(name)["jac"], jax.tree_util.tree_map(np.asarray, case.run(flat, batch)["jac"])
    angular = np.zeros(model.num_equations, bool)
    angular[list(model.angular_rows)] = True
    row = np.where(angular, 1.0, 1000.0)
    np.testing.assert_allclose(jac_mm["phi"], row * jac["phi"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(jac_mm["phi_r"], jac["phi_r"] / np.where(angular, 1000.0, 1.0)[:, None], rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_allclose(jac_mm["phi_pi"], row[:, None] * jac["phi_pi"], rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(jac["phi"][:, ~angular])) > 1e-6  # not a comparison of zeros
    geo, geo2 = model.geometry(model.constrain(raw)), model.geometry(model.constrain(mm))
    for key, kind in model.geometry_types.items():
        if isinstance(kind, Direction):
            np.testing.assert_allclose(geo2[key], geo[key], atol=1e-12, err_msg=key)
        else:
            assert isinstance(kind, (Point, PlaneOffset, Length, Pitch)), (key, kind)
            np.testing.assert_allclose(geo2[key], 1000.0 * np.asarray(geo[key]), rtol=1e-9, atol=1e-9, err_msg=key)

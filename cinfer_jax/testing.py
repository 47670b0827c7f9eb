"""The checks every constraint model must pass, for the test suite and for a researcher's
own model, in one line::

    from cinfer_jax.testing import check_model
    check_model("my_model")                 # raises AssertionError saying what is wrong
    check_model("my_model", recovery=False) # the quick part only (a few seconds)

:func:`check_model` checks, in order:

1. the record: ``phi`` returns a vector, ``dof`` is ``6 - k`` (or declared within
   ``0..6``), a :class:`~cinfer_jax.core.friction.Friction` that synthesises;
2. angular rows: scaling the world by 2 about the origin doubles every length row and
   leaves every angular row (:func:`cinfer_jax.models.base.row_scaling`); no row mixes the
   two, and the model's ``angular_rows`` are exactly the rows that stay;
3. ``phi`` vanishes on the sampler's (noise-free) trajectories;
4. ``Phi_pi`` (Appendix B) agrees with ``jacfwd`` through a world-frame rotation
   perturbation ``Phi(r, exp(dpi) (x) q)`` and with central finite differences, and
   ``Phi_r`` with finite differences;
5. the friction the model synthesises is what its rule removes: with friction and no
   noise, the resolved wrench lies in the admissible span while the body moves;
6. values and gradients are finite at degenerate inputs: zero parameters (a plane through
   the origin, an axis along z, zero body vectors), the body at the origin with identity
   orientation, zero velocity, zero wrench;
7. recovery (``recovery=True``): a 10 s synthetic demonstration fitted by each method
   recovers every geometry entry within its type's tolerance (directions ``angle_deg``,
   points and lengths ``distance_m``, pitches ``relative``).

Checks 3, 5 and 7 need the model's sampler (``register_model(..., sampler=...)``, built
from :mod:`cinfer_jax.models.sampling`); a model without one gets 1, 2, 4 (at a random
pose) and 6, and a :class:`ModelCheckWarning` naming the skipped ones
(:attr:`ModelCheck.skipped`).
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core import geometry as g
from cinfer_jax.core.friction import Friction
from cinfer_jax.core.jacobians import constraint_jacobians, multiplier_lsq
from cinfer_jax.fitting.api import fit
from cinfer_jax.inference import evaluation
from cinfer_jax.models.base import ConstraintModel, get_model, row_scaling
from cinfer_jax.synthetic import generator as synthetic

TOLERANCE_KEYS = {"deg": "angle_deg", "m": "distance_m", "ratio": "relative"}


def _check(condition, message):
    if not condition:
        raise AssertionError(message)


def check_record(model: ConstraintModel) -> None:
    k = model.num_equations
    _check(k >= 1, f"{model.name}: phi has no equations")
    if model.declared_dof is None:
        _check(model.dof == 6 - k, f"{model.name}: dof {model.dof} != 6 - k")
    _check(0 <= model.dof <= 6, f"{model.name}: dof {model.dof} outside 0..6")
    _check(isinstance(model.friction, Friction), f"{model.name}: friction is not a Friction")
    _check(len(model.geometry_types) > 0, f"{model.name}: no geometry")


def check_angular_rows(model: ConstraintModel) -> None:
    kinds = row_scaling(model)
    mixed = [i for i, kind in enumerate(kinds) if kind == "mixed"]
    _check(not mixed, f"{model.name}: rows {mixed} of phi scale neither as lengths nor as angles when the world "
                      f"is scaled (a length parameter not marked Param(length=True)?): {kinds}")
    angular = tuple(i for i, kind in enumerate(kinds) if kind == "angle")
    _check(tuple(model.angular_rows) == angular,
           f"{model.name}: angular_rows={tuple(model.angular_rows)} but the rows that do not scale with the world "
           f"are {angular} ({kinds})")


def _clean(model, seed, friction, duration=1.5):
    """A noise-free synthetic demonstration (with or without friction)."""

    noise = synthetic.NoiseConfig(0.0, 0.0, 0.0, 0.0)
    extra = {} if friction else {"friction": 0.0, "spin_friction": 0.0}
    return synthetic.generate(model, seed=seed, config=synthetic.SyntheticConfig(duration=duration, noise=noise, **extra))


def _true_alpha(model, truth):
    return model.constrain(jax.tree_util.tree_map(jnp.asarray, truth.params))


def check_phi_vanishes(model: ConstraintModel, seed: int = 0, atol: float = 1e-9) -> None:
    demo, truth = _clean(model, seed, friction=False)
    alpha = _true_alpha(model, truth)
    phi = jax.vmap(model.phi, in_axes=(0, 0, None))(jnp.asarray(demo.position), jnp.asarray(demo.quat), alpha)
    worst = float(jnp.max(jnp.abs(phi)))
    _check(phi.shape == (len(demo), model.num_equations), f"{model.name}: phi has shape {phi.shape}")
    _check(worst < atol, f"{model.name}: phi does not vanish on the sampler's trajectory (max |phi| = {worst:.3g})")


def check_jacobians(model: ConstraintModel, seed: int = 0, atol: float = 1e-7) -> None:
    """At a pose of the sampler's trajectory and parameters near its truth; without a
    sampler at a random pose and random parameters (the identities hold anywhere)."""
    rng = np.random.default_rng(seed)
    if model.sampler is not None:
        demo, truth = _clean(model, seed, friction=False)
        raw = {k: jnp.asarray(v + 0.05 * rng.normal(size=np.shape(v))) for k, v in truth.params.items()}
        i = int(rng.integers(len(demo)))
        r, q = jnp.asarray(demo.position[i]), jnp.asarray(demo.quat[i])
    else:
        raw = {n: jnp.asarray(rng.normal(scale=0.2 if p.is_length else 1.0, size=p.shape)) for n, p in model.params.items()}
        q = rng.normal(size=4)
        r, q = jnp.asarray(rng.normal(scale=0.3, size=3)), jnp.asarray(q / np.linalg.norm(q))
    alpha = model.constrain(raw)
    h = 1e-6

    @jax.jit
    def all_ways(r, q, alpha):
        def perturbed(dpi):
            return model.phi(r, g.quat_multiply(g.quat_exp(dpi), q), alpha)

        steps = h * jnp.eye(3)
        fd = (jax.vmap(perturbed)(steps) - jax.vmap(perturbed)(-steps)).T / (2 * h)
        fd_r = (jax.vmap(lambda e: model.phi(r + e, q, alpha))(steps)
                - jax.vmap(lambda e: model.phi(r - e, q, alpha))(steps)).T / (2 * h)
        return constraint_jacobians(model.phi, r, q, alpha), jax.jacfwd(perturbed)(jnp.zeros(3)), fd, fd_r

    (phi_r, phi_pi), direct, fd, fd_r = all_ways(r, q, alpha)
    _check(np.allclose(phi_pi, direct, atol=1e-10), f"{model.name}: Phi_pi != jacfwd through exp(dpi) (x) q")
    _check(np.allclose(phi_pi, fd, atol=atol), f"{model.name}: Phi_pi != finite differences")
    _check(np.allclose(phi_r, fd_r, atol=atol), f"{model.name}: Phi_r != finite differences")


def check_friction(model: ConstraintModel, seed: int = 0, fraction: float = 0.05) -> None:
    """With friction and no noise, the rule resolves the wrench into the admissible span
    (median residual under ``fraction`` of the friction's size) on samples in motion."""
    demo, truth = _clean(model, seed, friction=True)
    alpha = _true_alpha(model, truth)

    def residual(r, q, v, w, f, n):
        f_r, n_r = model.friction(r, q, v, w, f, n, alpha)
        phi_r, phi_pi = constraint_jacobians(model.phi, r, q, alpha)
        return multiplier_lsq(phi_r, phi_pi, f_r, n_r).squared_error

    args = (demo.position, demo.quat, truth.velocity, truth.angular_velocity, demo.force, demo.moment)
    err = np.sqrt(np.asarray(jax.jit(jax.vmap(residual))(*(jnp.asarray(a) for a in args))))
    moving = (np.linalg.norm(truth.velocity, axis=1) > 0.02) | (np.linalg.norm(truth.angular_velocity, axis=1) > 0.2)
    size = 0.3 * np.median(np.linalg.norm(demo.force, axis=1))
    _check(moving.any(), f"{model.name}: the sampler's motion never moves")
    _check(float(np.median(err[moving])) < fraction * size,
           f"{model.name}: the friction the model synthesises is not what its rule removes "
           f"(median wrench residual {np.median(err[moving]):.3g} N vs friction ~{size:.3g} N)")


def check_degenerate(model: ConstraintModel) -> None:
    zeros3 = jnp.zeros(3)

    def total(alpha, r, q, v, w, f, n):
        a = model.constrain(alpha)
        phi_r, phi_pi = constraint_jacobians(model.phi, r, q, a)
        f_r, n_r = model.friction(r, q, v, w, f, n, a)
        return (jnp.sum(model.phi(r, q, a) ** 2) + jnp.sum(phi_r) + jnp.sum(phi_pi) + jnp.sum(f_r) + jnp.sum(n_r)
                + sum(jnp.sum(x) for x in model.geometry(a).values()))

    args = (model.zeros(), zeros3, jnp.array([1.0, 0.0, 0.0, 0.0]), zeros3, zeros3, zeros3, zeros3)
    value, grads = jax.jit(jax.value_and_grad(total, argnums=tuple(range(7))))(*args)
    _check(bool(np.isfinite(value)), f"{model.name}: not finite at degenerate inputs")
    for leaf in jax.tree_util.tree_leaves(grads):
        _check(bool(np.all(np.isfinite(leaf))), f"{model.name}: gradient not finite at degenerate inputs")


def check_recovery(model: ConstraintModel, seed: int = 0, methods=("wrench", "kinematic"), restarts: int = 4,
                   irls_iterations: int = 5, angle_deg: float = 1.0, distance_m: float = 2e-3,
                   relative: float = 0.05, duration: float = 10.0) -> dict:
    """Fit a noisy synthetic demonstration by each method; every geometry entry within
    its type's tolerance.  Returns ``{method: {key: error}}``."""

    limits = {"angle_deg": angle_deg, "distance_m": distance_m, "relative": relative}
    demo, truth = synthetic.generate(model, seed=seed, config=synthetic.SyntheticConfig(duration=duration))
    units = evaluation.error_units(model)
    out = {}
    for method in methods:
        result = fit(demo, model, method, restarts=restarts, irls_iterations=irls_iterations)
        errors = evaluation.geometry_errors(truth.geometry, result.geometry, model)
        for key, err in errors.items():
            limit = limits.get(TOLERANCE_KEYS.get(units[key], ""), distance_m)
            _check(err < limit, f"{model.name} ({method}, seed {seed}): {key} off by {err:.4g} (limit {limit}): {errors}")
        out[method] = errors
    return out


def check_model(model, *, seed: int = 0, recovery: bool = True, **recovery_options) -> dict:
    """Run every check on ``model`` (a name or a model); raises ``AssertionError`` with
    what is wrong.  ``recovery_options``: see :func:`check_recovery` (``methods``,
    ``restarts``, ``irls_iterations``, ``angle_deg``, ``distance_m``, ``relative``,
    ``duration``).  Returns the recovery errors (empty without recovery)."""
    model = get_model(model)
    check_record(model)
    check_angular_rows(model)
    check_jacobians(model, seed)
    check_degenerate(model)
    if model.sampler is None:
        # The rest need trajectories that satisfy the constraint: run what can be run, say what was not.
        skipped = ["phi vanishes on the sampler's trajectories", "friction synthesised = removed"] + \
            (["recovery"] if recovery else [])
        warnings.warn(f"{model.name}: no sampler (register_model(..., sampler=...)), so these checks were skipped: "
                      f"{'; '.join(skipped)}", ModelCheckWarning, stacklevel=2)
        return ModelCheck(skipped=skipped)
    check_phi_vanishes(model, seed)
    check_friction(model, seed)
    return ModelCheck(check_recovery(model, seed, **recovery_options) if recovery else {})


class ModelCheckWarning(UserWarning):
    """:func:`check_model` skipped checks (the model has no sampler)."""


class ModelCheck(dict):
    """:func:`check_model`'s result: the recovery errors ``{method: {key: error}}`` (empty
    without recovery) and ``skipped``, the checks that could not run."""

    def __init__(self, errors=(), skipped=()):
        super().__init__(errors)
        self.skipped = list(skipped)

r"""The same constraint recognised when it comes back: segments whose constraints agree
within their uncertainty are one constraint with several occurrences (the same drawer
opened again, the same table slid on twice), its parameters pooled over them.

**Agreement.**  Two fits of one model agree when their *world-frame* geometry does,
by one chi-square test over its items: each item's Mahalanobis distance of the
difference under the sum of the two covariances (the items' own metrics: a direction
sign-aligned and read in its tangent plane, a line's point across the line, a plane
offset after aligning the normals; :mod:`cinfer_jax.models.geometry_types`, the
distance the coverage of the 95 % regions is measured with,
:func:`cinfer_jax.fitting.uncertainty.covers`), summed over the items,

    sum_k delta_k^T (C_a,k + C_b,k)^+ delta_k <= chi2_99(sum_k rank_k),

so a true repeat is split with a chance of 1 % per join when the standard errors are
calibrated (the items' cross-covariances are not kept, so they are taken as
independent): a recording with a dozen joins splits one about one time in ten.  On the
pilot seed 2004 of :func:`cinfer_jax.synthetic.composite.recurring_composite` one hinge
occurrence sat at 1.03 of the joint bound against the other four's pool (its centre at
1.08 of the per-item bound) and stayed apart.  One test rather than the largest of
per-item tests: its level is exact under the stated independence, where the largest of
three 99 % tests has a family-wise level near 97 %.  The 99 % level is a convention fixed before any measurement.  Body-frame items
(a contact point on the tool) are not compared: the same drawer may be pulled with
another grip.

**Pooling.**  The occurrences are independent measurements of one geometry, so their
information adds: each item's pooled value is the precision-weighted mean
``x0 + (sum P_i)^+ sum P_i (x_i - x0)`` (``x0`` the plain mean, ``P_i`` the pseudo-inverse
of occurrence ``i``'s covariance in SI units read in the item's subspace at the first
occurrence: a direction's tangent plane, the plane across a line; directions
sign-aligned to the first occurrence and renormalised, an offset's sign following its
normal's), and its pooled covariance ``(sum P_i)^+``; the
standard errors (``sqrt(trace)``, in degrees and millimetres as a fit reports them)
then shrink like ``1 / sqrt(occurrences)``.  An occurrence without a covariance (its
fit's uncertainty was not computed) stays a constraint of its own.

**Search.**  Segments are taken in time order; each joins the agreeing group of its
model with the smallest test statistic (the group's pooled estimate and covariance
against the segment's), or starts a group.  Linear in the segments times the
groups.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cinfer_jax.fitting.uncertainty import item_covariance, key_name
from cinfer_jax.models.base import get_model
from cinfer_jax.models.geometry_types import Direction, PlaneOffset

# chi-square 99 % quantiles by degrees of freedom.
CHI2_99 = {1: 6.634896601021214, 2: 9.210340371976182, 3: 11.344866730144373, 4: 13.276704135987622,
           5: 15.08627246938899, 6: 16.811893829770927, 7: 18.475306906582357, 8: 20.090235029663233,
           9: 21.665994333461924, 10: 23.209251158954356, 11: 24.724970311318277, 12: 26.216967305535853}


@dataclass(frozen=True)
class Constraint:
    """One constraint and where it occurs.

    model: the model's name.  occurrences: indices into ``Inference.segments``, in time
    order.  geometry: the pooled world-frame geometry (body-frame items: the first
    occurrence's).  uncertainty: pooled standard errors (``normal_deg``, ``offset_mm``,
    ...), empty where no occurrence had one.  covariance: per item, the pooled
    covariance in SI units."""

    model: str
    occurrences: tuple
    geometry: dict
    uncertainty: dict = field(default_factory=dict)
    covariance: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        return {"model": self.model, "occurrences": list(self.occurrences),
                "geometry": {k: np.asarray(v).tolist() for k, v in self.geometry.items()},
                "uncertainty": dict(self.uncertainty)}


def _world_items(model):
    return {k: t for k, t in get_model(model).geometry_types.items() if t.frame == "world"}


def _reported(key, kind, cov, geometry) -> np.ndarray:
    return item_covariance(key, kind, cov, geometry)


def agreement(model: str, a: dict, cov_a: dict, b: dict, cov_b: dict) -> float:
    """The joint test statistic of two fits' world geometry over its 99 % bound (module
    docstring): they agree where it is at most 1."""
    terms = _terms(model, a, cov_a, b, cov_b)
    rank = sum(r for _, r in terms.values())
    return sum(d2 for d2, _ in terms.values()) / CHI2_99[min(max(rank, 1), max(CHI2_99))] if terms else 0.0


def distances(model: str, a: dict, cov_a: dict, b: dict, cov_b: dict) -> dict:
    """``{key: d^2 / chi2_99(rank)}`` per world item (a diagnostic: which item differs)."""
    return {k: d2 / CHI2_99[min(r, 3)] for k, (d2, r) in _terms(model, a, cov_a, b, cov_b).items()}


def _terms(model: str, a: dict, cov_a: dict, b: dict, cov_b: dict) -> dict:
    """``{key: (d^2, rank)}`` of each world item's difference under the summed covariance."""
    out = {}
    for key, kind in _world_items(model).items():
        delta = kind.truth_delta(key, a, b)
        proj = kind.tangent_projector(key, b)
        if proj is not None:
            delta = proj @ delta
        c = _reported(key, kind, cov_a[key], a) + _reported(key, kind, cov_b[key], b)
        w, v = np.linalg.eigh(np.atleast_2d(c))
        keep = w > 1e-12 * max(float(w.max()), 1e-300)
        rank = int(max(1, keep.sum()))
        z = (v.T @ np.atleast_1d(delta))[keep]
        d2 = float(np.sum(z * z / w[keep])) if keep.any() else (0.0 if np.allclose(delta, 0) else np.inf)
        out[key] = (d2, rank)
    return out


def _aligned(model: str, reference: dict, geometry: dict) -> dict:
    """``geometry``'s world items with directions sign-aligned to ``reference``'s (an
    offset follows its normal's sign)."""
    types = _world_items(model)
    out = dict(geometry)
    signs = {}
    for key, kind in types.items():
        if isinstance(kind, Direction):
            s = np.sign(np.asarray(geometry[key], float) @ np.asarray(reference[key], float)) or 1.0
            signs[key] = s
            out[key] = s * np.asarray(geometry[key], float)
    for key, kind in types.items():
        if isinstance(kind, PlaneOffset):
            out[key] = signs.get(kind.normal, 1.0) * float(geometry[key])
    return out


def pool(model: str, geometries, covariances) -> tuple[dict, dict, dict]:
    """``(geometry, covariance, uncertainty)`` pooled over occurrences of one constraint
    (see the module docstring); ``covariances``: per occurrence ``{key: (d, d)}`` in SI
    units (``FitResult.covariance["geometry"]``)."""
    types = _world_items(model)
    reference = geometries[0]
    aligned = [_aligned(model, reference, g) for g in geometries]
    geometry, covariance, uncertainty = dict(reference), {}, {}
    for key, kind in types.items():
        xs = [np.atleast_1d(np.asarray(g[key], float)) for g in aligned]
        x0 = np.mean(xs, axis=0)
        # The item's own subspace at the first occurrence (a direction's tangent plane, the
        # plane across a line): what the data fix; along the rest the mean stands.
        t = kind.tangent_projector(key, reference)
        t = np.eye(len(x0)) if t is None else t
        precisions = []
        for c in covariances:
            c = t @ np.atleast_2d(np.asarray(c[key], float)) @ t
            precisions.append(t @ np.linalg.pinv(c, rcond=1e-10, hermitian=True) @ t)
        total = sum(precisions)
        pooled_cov = np.linalg.pinv(total, rcond=1e-10, hermitian=True)
        x = x0 + pooled_cov @ sum(p @ (x - x0) for p, x in zip(precisions, xs))
        if isinstance(kind, Direction):
            x = x / max(float(np.linalg.norm(x)), 1e-300)
        geometry[key] = x if np.ndim(reference[key]) else float(x[0])
        covariance[key] = pooled_cov
        c = item_covariance(key, kind, pooled_cov, geometry)
        uncertainty[key_name(key, kind)] = float(np.sqrt(max(float(np.trace(c)), 0.0)))
    return geometry, covariance, uncertainty


def group_constraints(models, geometries, covariances) -> list[Constraint]:
    """Group fits (per segment, in time order: its model, geometry and covariance,
    ``None`` where none was computed) into :class:`Constraint` s (module docstring)."""
    groups: list[list[int]] = []
    pooled: list[tuple] = []  # per group: (geometry, covariance)
    for i, (model, geometry, cov) in enumerate(zip(models, geometries, covariances)):
        best, best_d = None, np.inf
        if cov:
            for g, members in enumerate(groups):
                if models[members[0]] != model or pooled[g][1] is None:
                    continue
                d = agreement(model, pooled[g][0], pooled[g][1], geometry, cov)
                if d <= 1.0 and d < best_d:
                    best, best_d = g, d
        if best is None:
            groups.append([i])
            pooled.append((geometry, cov if cov else None))
            continue
        groups[best].append(i)
        geom, c, _ = pool(model, [geometries[j] for j in groups[best]], [covariances[j] for j in groups[best]])
        pooled[best] = (geom, c)
    out = []
    for members, (geom, cov) in zip(groups, pooled):
        model = models[members[0]]
        if cov is None:
            out.append(Constraint(model, tuple(members), dict(geometries[members[0]])))
            continue
        geometry, covariance, uncertainty = pool(model, [geometries[j] for j in members],
                                                 [covariances[j] for j in members])
        out.append(Constraint(model, tuple(members), geometry, uncertainty, covariance))
    return out

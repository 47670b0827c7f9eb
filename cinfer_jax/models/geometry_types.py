"""Typed geometry: what each entry of a model's ``geometry`` *is*, so evaluation scores it
and plotting draws it by type, never by key name.

A model declares ``geometry={"normal": Direction(plane_normal), "offset": PlaneOffset("offset"), ...}``;
each entry says where its value comes from (``source``: a parameter name, a function of the
constrained parameters, or ``None`` for the parameter named like the key) and its type:

=================  ======================================================  ==========
type               compared with the truth by                               unit
=================  ======================================================  ==========
``Direction``      the angle between the lines (sign-agnostic)              degrees
``Point``          distance; with ``along=`` the distance from the true     metres
                   line (any point of the line is as good)
``Length``         absolute difference (``Radius`` draws a circle)          metres
``PlaneOffset``    absolute difference after aligning the plane normals     metres
``Pitch``          relative difference (metres per radian, signed)          ratio
``Scalar``         absolute difference                                      (none)
=================  ======================================================  ==========

``frame="body"`` marks a body-frame quantity (a contact point on the tool): scored like
any other, not drawn in the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union

import numpy as np

Source = Union[str, Callable, None]


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / max(np.linalg.norm(v), 1e-300)


def line_angle_deg(a, b) -> float:
    """Angle between the lines along ``a`` and ``b`` in degrees, in [0, 90]."""
    c = abs(float(_unit(a) @ _unit(b)))
    return float(np.degrees(np.arccos(min(c, 1.0))))


@dataclass(frozen=True)
class Quantity:
    """A geometry entry compared by Euclidean distance (metres); the base of the types."""

    source: Source = None
    frame: str = "world"
    unit = "m"

    def value(self, key: str, alpha):
        if callable(self.source):
            return self.source(alpha)
        return alpha[self.source or key]

    def error(self, key: str, truth: dict, fitted: dict) -> float:
        return float(np.linalg.norm(np.asarray(fitted[key], float) - np.asarray(truth[key], float)))

    def draw(self, ax, key: str, geometry: dict, centre: np.ndarray, extent: float, color) -> None:
        """Draw this entry near ``centre`` (world); the base draws nothing."""

    # -- how its uncertainty is read (cinfer_jax.fitting.uncertainty) ----------------------
    report_unit = "mm"  # the unit of its standard error: "deg", "mm" or "" (none)
    report_factor = 1e3  # SI -> report_unit
    region_dim = 3  # the dimension of its confidence region (its fixed-b critical value's q)

    def tangent_projector(self, key: str, geometry: dict) -> np.ndarray | None:
        """The projector its covariance is read through; ``None``: all of it."""
        return None

    def truth_delta(self, key: str, truth: dict, fitted: dict) -> np.ndarray:
        """``truth - fitted`` in :attr:`report_unit` (before :meth:`tangent_projector`)."""
        return self.report_factor * (np.atleast_1d(np.asarray(truth[key], float)) -
                                     np.atleast_1d(np.asarray(fitted[key], float)))

    def draw_uncertainty(self, ax, key: str, geometry: dict, se: float, centre, extent: float, color,
                         min_cone_deg: float = 3.0) -> str | None:
        """Draw its 95 % region (a direction: a cone) and return a caption line; the
        base draws nothing."""
        return None


@dataclass(frozen=True)
class Direction(Quantity):
    """A unit direction (plane normal, line direction, axis).  ``through``: the ``Point``
    key the axis passes through, to draw it as a line there."""

    through: str | None = None
    unit = "deg"
    report_unit = "deg"
    report_factor = float(np.degrees(1.0))
    region_dim = 2  # the tangent plane

    def error(self, key, truth, fitted):
        return line_angle_deg(fitted[key], truth[key])

    def tangent_projector(self, key, geometry):
        d = _unit(geometry[key])
        return np.eye(3) - np.outer(d, d)

    def truth_delta(self, key, truth, fitted):
        # sign-aligned: a direction and its negative are one line
        fit_u, true_u = _unit(fitted[key]), _unit(truth[key])
        return np.degrees(true_u * (np.sign(true_u @ fit_u) or 1.0) - fit_u)

    def draw_uncertainty(self, ax, key, geometry, se, centre, extent, color, min_cone_deg=3.0):
        if self.frame != "world":
            return None
        # the 95 % cone of a 2-D tangent error whose sqrt(trace) is se
        half = float(np.sqrt(CHI2_95_2D) * se / np.sqrt(2.0))
        shown = max(half, min_cone_deg)
        apex = np.asarray(geometry[self.through], float) if self.through else centre
        _cone(ax, apex, geometry[key], np.radians(shown), 0.5 * extent, color)
        return f"   95% cone {half:.3g} deg" + (f" (drawn at {shown:g} deg)" if shown > half else "")

    def draw(self, ax, key, geometry, centre, extent, color):
        if self.through is None or self.frame != "world":
            return
        d, c = _unit(geometry[key]), np.asarray(geometry[self.through], float)
        seg = c + np.outer(np.array([-0.5, 0.5]) * extent, d)
        ax.plot(*seg.T, color=color, lw=2.0, ls="--")


@dataclass(frozen=True)
class Point(Quantity):
    """A point (metres).  ``along``: the ``Direction`` key of a line this point stands for
    (any point of it: scored by its distance from the true line, drawn as the line)."""

    along: str | None = None

    @property
    def region_dim(self) -> int:
        return 3 if self.along is None else 2  # a line's point: across the line

    def tangent_projector(self, key, geometry):
        if self.along is None:
            return None
        d = _unit(geometry[self.along])  # any point of the line: only the error across it counts
        return np.eye(3) - np.outer(d, d)

    def error(self, key, truth, fitted):
        rel = np.asarray(fitted[key], float) - np.asarray(truth[key], float)
        if self.along is None:
            return float(np.linalg.norm(rel))
        d = _unit(truth[self.along])
        return float(np.linalg.norm(rel - (rel @ d) * d))

    def draw(self, ax, key, geometry, centre, extent, color):
        if self.frame != "world":
            return
        p = np.asarray(geometry[key], float)
        if self.along is None:
            ax.scatter(*p, color=color, marker="x", s=40)
            return
        d = _unit(geometry[self.along])
        p = p + ((centre - p) @ d) * d
        seg = p + np.outer(np.array([-0.7, 0.7]) * extent, d)
        ax.plot(*seg.T, color=color, lw=2.0, ls="--")


@dataclass(frozen=True)
class Length(Quantity):
    """A length (metres)."""

    region_dim = 1

    def error(self, key, truth, fitted):
        return abs(float(fitted[key]) - float(truth[key]))


@dataclass(frozen=True)
class Radius(Length):
    """The radius of a circle about ``axis`` through ``center`` (drawn as the circle)."""

    center: str = "center"
    axis: str = "axis"

    def draw(self, ax, key, geometry, centre, extent, color):
        a, b = _basis(geometry[self.axis])
        th = np.linspace(0, 2 * np.pi, 100)
        c = np.asarray(geometry[self.center], float)
        circle = c + float(geometry[key]) * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b)
        ax.plot(*circle.T, color=color, lw=1.5, ls="--")


@dataclass(frozen=True)
class PlaneOffset(Quantity):
    """``d`` of the plane ``normal . x = d`` (metres); flips sign with the normal.
    ``normal``: the key of the plane's ``Direction``.  Drawn as a patch of the plane."""

    normal: str = "normal"
    region_dim = 1

    def truth_delta(self, key, truth, fitted):
        sign = np.sign(np.asarray(fitted[self.normal], float) @ np.asarray(truth[self.normal], float)) or 1.0
        return self.report_factor * (sign * np.atleast_1d(float(truth[key])) - np.atleast_1d(float(fitted[key])))

    def error(self, key, truth, fitted):
        sign = np.sign(_unit(fitted[self.normal]) @ _unit(truth[self.normal])) or 1.0
        return abs(sign * float(fitted[key]) - float(truth[key]))

    def draw(self, ax, key, geometry, centre, extent, color):
        n = _unit(geometry[self.normal])
        a, b = _basis(n)
        c = centre - (n @ centre - float(geometry[key])) * n
        u, v = np.meshgrid(np.linspace(-0.6, 0.6, 2) * extent, np.linspace(-0.6, 0.6, 2) * extent)
        xyz = c[:, None, None] + a[:, None, None] * u + b[:, None, None] * v
        ax.plot_surface(*xyz, color=color, alpha=0.25, linewidth=0)


@dataclass(frozen=True)
class Pitch(Quantity):
    """A screw pitch in metres per radian, signed (right-handed positive); independent of
    the axis' sign.  Scored as a relative error."""

    unit = "ratio"
    report_unit = ""
    report_factor = 1.0
    region_dim = 1

    def error(self, key, truth, fitted):
        true = float(truth[key])
        return abs(float(fitted[key]) - true) / max(abs(true), 1e-12)


@dataclass(frozen=True)
class Scalar(Quantity):
    """A dimensionless number: absolute difference."""

    unit = ""
    report_unit = ""
    report_factor = 1.0
    region_dim = 1

    def error(self, key, truth, fitted):
        return abs(float(fitted[key]) - float(truth[key]))


CHI2_95_2D = 5.991464547107979  # chi-square 95 % quantile, 2 degrees of freedom


def _cone(ax, apex, direction, half_angle_rad, length, color):
    """A wireframe cone about ``direction`` (both ways: a line's direction has no sign)."""
    d = _unit(direction)
    a, b = _basis(d)
    th = np.linspace(0, 2 * np.pi, 40)
    radius = length * np.tan(min(half_angle_rad, np.radians(80.0)))
    for sign in (1.0, -1.0):
        tip = apex + sign * length * d
        rim = tip + radius * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b)
        ax.plot(*rim.T, color=color, lw=1.0)
        for j in range(0, 40, 5):
            ax.plot(*np.stack([apex, rim[j]]).T, color=color, lw=0.6, alpha=0.7)
        ax.plot(*np.stack([apex, tip]).T, color=color, lw=2.0)


def _basis(normal):
    normal = _unit(normal)
    helper = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    a = np.cross(normal, helper)
    a /= np.linalg.norm(a)
    return a, np.cross(normal, a)


__all__ = ["Quantity", "Direction", "Point", "Length", "Radius", "PlaneOffset", "Pitch", "Scalar", "line_angle_deg"]

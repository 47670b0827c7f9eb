"""Exports for robotics users: the inferred constraints as a URDF articulation and as the
task frames of a hybrid force/position controller (schema: ``docs/exports.md``).

* :func:`to_urdf` / :func:`write_urdf`: a :class:`~cinfer_jax.fitting.results.FitResult`,
  a :class:`~cinfer_jax.inference.selection.Selection` (its chosen fit) or an
  :class:`~cinfer_jax.inference.segmentation.Inference` (every kept segment) as URDF
  joints, each a child of one ``world`` link (directions and points in the world frame
  the recording was made in).
* :func:`task_frame` / :func:`write_task_frame`: per segment (or the one fit) the
  constraint frame (origin, axes with z along the normal / axis), which of its six
  directions are position-controlled (free motion) and which force-controlled (the
  reaction acts there), the mean reaction force and the sliding friction, as a dict and
  as YAML.

Neither a fit nor an inference keeps its samples, so the ranges a recording covered
(joint limits) and the reaction force need the recording: pass it as ``demo=`` (the
whole recording an inference ran on: its segments are sliced from it by index).

**The joint's frame.**  URDF places a joint by ``<origin xyz rpy>`` in its parent's frame
(here ``world``), ``rpy`` being fixed-axis roll, pitch, yaw: ``R = Rz(yaw) Ry(pitch)
Rx(roll)``, and moves it along / about ``<axis xyz>`` in that joint frame.  Every joint
written here has ``<axis xyz="0 0 1">`` and a frame whose z is the fitted direction
(:func:`direction_frame`: x horizontal, ``x = normalize(world_z x z)``, so the pitch is
zero and ``rpy`` has no gimbal lock; world x where z is vertical).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import jax
import jax.numpy as jnp
import numpy as np

from cinfer_jax.core.jacobians import constraint_jacobians, multiplier_lsq, phi_and_jacobians
from cinfer_jax.data.noise import has_wrench
from cinfer_jax.models.base import get_model

DIRECTIONS = ("tx", "ty", "tz", "rx", "ry", "rz")
SCHEMA_VERSION = 1

# Models whose constraint holds a body point (its body-frame vector: geometry
# ``contact_point_body``): their task frame sits where that point is, not the origin.
_CONTACT_MODELS = ("point_on_plane", "point_on_line")
_PLANES = ("point_on_plane", "planar", "planar_relaxed")
_LINES = ("point_on_line", "prismatic", "prismatic_relaxed", "cylindrical", "screw")
# Models whose friction law removes a sliding force (a coefficient mu = |F_mu| / |F_r|
# means something); the axial, screw and ball joints resist by a couple or a thread.
_SLIDING = ("point_on_plane", "planar", "planar_relaxed", "point_on_line", "prismatic", "prismatic_relaxed",
            "cylindrical")


class ExportWarning(UserWarning):
    """An articulation URDF cannot represent exactly (screw, cylindrical): the nearest
    joint was written."""


# -- small rotations (NumPy) --------------------------------------------------------------------

def _rotation(q) -> np.ndarray:
    """World-from-body rotation of a scalar-first unit quaternion."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _quat_mul(a, b) -> np.ndarray:
    a0, av, b0, bv = a[0], np.asarray(a[1:]), b[0], np.asarray(b[1:])
    return np.concatenate([[a0 * b0 - av @ bv], a0 * bv + b0 * av + np.cross(av, bv)])


def _quat_exp(rotvec) -> np.ndarray:
    theta = float(np.linalg.norm(rotvec))
    if theta < 1e-12:
        return np.concatenate([[1.0], 0.5 * np.asarray(rotvec)])
    return np.concatenate([[math.cos(theta / 2)], math.sin(theta / 2) * np.asarray(rotvec) / theta])


def _skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def direction_frame(z, x_hint=None) -> np.ndarray:
    """(3, 3) rotation whose columns are the frame's x, y, z axes in the world, z the unit
    ``z``.  x: ``x_hint`` made perpendicular to z when given (and not along z), else
    horizontal, ``normalize(world_z x z)`` (world x where z is vertical), so its URDF pitch
    is zero (:func:`rpy_from_matrix` then needs no gimbal-lock branch)."""
    z = _unit(z)
    x = None
    if x_hint is not None:
        x = np.asarray(x_hint, float) - (np.asarray(x_hint, float) @ z) * z
        x = None if np.linalg.norm(x) < 1e-9 else x
    if x is None:
        x = np.cross([0.0, 0.0, 1.0], z)
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z if np.linalg.norm(x) < 1e-9 else x
    x = _unit(x)
    return np.column_stack([x, np.cross(z, x), z])


def rpy_from_matrix(rotation) -> np.ndarray:
    """URDF ``rpy`` (roll, pitch, yaw) of a rotation matrix: fixed-axis X-Y-Z,
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``.  At gimbal lock (``|pitch| = pi/2``) roll is
    taken 0 and yaw carries the whole rotation about the vertical."""
    r = np.asarray(rotation, float)
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if math.hypot(r[0, 0], r[1, 0]) < 1e-12:
        return np.array([0.0, pitch, math.atan2(-r[0, 1], r[1, 1])])
    return np.array([math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])])


def matrix_from_rpy(rpy) -> np.ndarray:
    """Inverse of :func:`rpy_from_matrix`: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    roll, pitch, yaw = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


# -- what is exported ---------------------------------------------------------------------------

@dataclass
class _Entry:
    """One articulation: a fitted model, its geometry, and (when the recording is given)
    its samples."""

    model: str
    geometry: dict
    params: dict
    uncertainty: dict
    method: str | None
    samples: object = None  # Demonstration slice, or None
    start_time: float | None = None
    end_time: float | None = None
    notes: list = field(default_factory=list)


def _entries(result, demo=None) -> list[_Entry]:
    """The articulations of a FitResult (or anything with ``model``, ``geometry`` and
    ``params``), a Selection (its chosen fit), a Segment or an Inference (its kept
    segments, in time order)."""
    if hasattr(result, "segments") and hasattr(result, "rejected"):  # Inference
        out = []
        for seg in result.segments:
            out += _entries(seg, demo)
        return out
    if hasattr(result, "selection") and hasattr(result, "start_index"):  # Segment
        # its fit with standard errors (Segment.fit) where the inference computed them
        fit = getattr(result, "fit", None) or result.selection.fits[result.model]
        samples = None if demo is None else demo[result.start_index:result.end_index]
        return [_Entry(result.model, {k: np.asarray(v, float) for k, v in result.geometry.items()},
                       _numpy(getattr(fit, "params", {})), dict(getattr(fit, "uncertainty", {}) or {}),
                       getattr(fit, "method", None), samples, float(result.start_time), float(result.end_time))]
    if hasattr(result, "fits") and hasattr(result, "choices"):  # Selection
        if result.model is None:
            raise ValueError("the selection chose no model: nothing to export")
        return _entries(result.fits[result.model], demo)
    if not hasattr(result, "model") or not hasattr(result, "geometry"):
        raise TypeError(f"expected a FitResult, Selection or Inference, got {type(result).__name__}")
    times = (None, None) if demo is None or not len(demo) else (float(demo.time[0]), float(demo.time[-1]))
    return [_Entry(str(result.model), {k: np.asarray(v, float) for k, v in result.geometry.items()},
                   _numpy(getattr(result, "params", {}) or {}), dict(getattr(result, "uncertainty", {}) or {}),
                   getattr(result, "method", None), demo, *times)]


def _contact_text(entry) -> str:
    """The contact point on the tool as a comment writes it: ``body frame x y z m``."""
    contact = entry.geometry.get("contact_point_body")
    return "body frame " + ("" if contact is None else " ".join(f"{c:.6g}" for c in contact)) + " m"


def _numpy(tree) -> dict:
    return {k: np.asarray(v, float) for k, v in dict(tree).items()}


def _axis_and_point(entry: _Entry) -> tuple[np.ndarray | None, np.ndarray]:
    """The fitted direction (plane normal, line direction, joint axis; None for a ball
    joint) and a fitted point on the plane / line / axis (a ball joint's pivot):
    ``normal * offset`` for a plane, the line's point nearest the world origin, the
    hinge centre."""
    g = entry.geometry
    if "normal" in g and "offset" in g:
        n = _unit(g["normal"])
        return n, n * float(g["offset"]) / float(np.linalg.norm(g["normal"]))
    for key in ("direction", "axis"):
        if key in g:
            point = g.get("point", g.get("center"))
            if point is None:
                raise ValueError(f"model {entry.model!r}: a direction without a point")
            return _unit(g[key]), np.asarray(point, float)
    if "center" in g:
        return None, np.asarray(g["center"], float)
    raise ValueError(f"model {entry.model!r}: no plane, line, axis or centre in its geometry ({', '.join(g)})")


def _tracked_points(entry: _Entry, position, quat) -> np.ndarray:
    """(N, 3) world position of the point the constraint holds: the contact point
    ``r + A(q) s_bar`` for a point contact, the body origin otherwise."""
    position = np.atleast_2d(np.asarray(position, float))
    if entry.model in _CONTACT_MODELS and "contact_point_body" in entry.geometry:
        quat = np.atleast_2d(np.asarray(quat, float))
        return position + np.einsum("nij,j->ni", np.stack([_rotation(q) for q in quat]),
                                    entry.geometry["contact_point_body"])
    return position


# -- joint values over a segment -------------------------------------------------------------------

def _twist_angles(quat, axis) -> np.ndarray:
    """Rotation about ``axis`` (swing-twist) of each orientation relative to the first,
    unwrapped (rad)."""
    q0_conj = np.asarray(quat[0], float) * np.array([1.0, -1.0, -1.0, -1.0])
    rel = np.stack([_quat_mul(np.asarray(q, float), q0_conj) for q in quat])  # world-frame rotation since q0
    return np.unwrap(2.0 * np.arctan2(rel[:, 1:] @ axis, rel[:, 0]))


def revolute_angles(entry: _Entry, frame: np.ndarray, center: np.ndarray) -> tuple[np.ndarray, str]:
    """The joint angle (rad) at every sample of the entry's segment, and how it was
    measured: the angle from the joint frame's x to the tracked point's offset from the
    axis, about z, unwrapped (a door's handle off its hinge); where that point keeps
    within 1 mm of the axis, the body's rotation about the axis since the segment's
    first sample."""
    s = entry.samples
    rel = _tracked_points(entry, s.position, s.quat) - center
    radial = rel - np.outer(rel @ frame[:, 2], frame[:, 2])
    if np.median(np.linalg.norm(radial, axis=1)) > 1e-3:
        return np.unwrap(np.arctan2(radial @ frame[:, 1], radial @ frame[:, 0])), \
            "angle of the body origin about the axis from the joint frame's x"
    return _twist_angles(s.quat, frame[:, 2]), "rotation about the axis since the segment's first sample"


def prismatic_positions(entry: _Entry, frame: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """The joint position (m) at every sample: the tracked point's projection on the
    axis, from the joint's origin (a drawer's travel)."""
    s = entry.samples
    return (_tracked_points(entry, s.position, s.quat) - origin) @ frame[:, 2]


# -- URDF --------------------------------------------------------------------------------------------

@dataclass
class _Joint:
    name: str
    kind: str
    origin: np.ndarray
    frame: np.ndarray  # columns x, y, z of the joint frame in the world (z: the axis)
    parent: str
    child: str
    limit: tuple | None = None
    comments: list = field(default_factory=list)
    axis: tuple = (0.0, 0.0, 1.0)  # in the joint frame


def _f(x) -> str:
    """A float as XML text that reads back to the same double."""
    x = float(x)
    return repr(0.0 if x == 0.0 else x)


def _errors_comment(entry: _Entry) -> str:
    unc = {k: v for k, v in entry.uncertainty.items() if k != "unidentified"}
    if not unc:
        return ("standard errors: not computed for this fit (a selection's fits skip them; "
                "cj.fit(recording, model) gives them)")
    text = ", ".join(f"{k} = {float(v):.4g}" for k, v in unc.items())
    missing = entry.uncertainty.get("unidentified") or []
    return f"standard errors: {text}" + (f"; not identified by the data: {', '.join(missing)}" if missing else "")


def _limit(values, unit: str) -> tuple[tuple, str]:
    lo, hi = float(np.min(values)), float(np.max(values))
    return (lo, hi), f"limits: the range the recording covered, {lo:.6g} to {hi:.6g} {unit}"


# Without the recording the range a prismatic joint covered is unknown: a range no
# workspace reaches stands for "unbounded" (URDF requires a prismatic joint's limits).
UNBOUNDED_TRAVEL = 1000.0  # m


def _joints_of(entry: _Entry, prefix: str) -> list[_Joint]:
    """The URDF joints of one articulation (see :func:`to_urdf` for each mapping)."""
    model = entry.model
    axis, point = _axis_and_point(entry)
    child = f"{prefix}_link"
    base = [f"{model}" + (f", {entry.start_time:.6g} s to {entry.end_time:.6g} s" if entry.start_time is not None else "")
            + (f" (fitted by the {entry.method} method)" if entry.method else ""), _errors_comment(entry)]
    if model == "ball_joint":
        names = [f"{prefix}_x", f"{prefix}_y", f"{prefix}_z"]
        links = [f"{prefix}_x_link", f"{prefix}_y_link", child]
        notes = base + ["ball joint: URDF has no spherical joint; written as three continuous revolute joints "
                        "through the pivot about x, y, z (intrinsic X-Y-Z Euler angles; gimbal lock where the "
                        "middle angle is +-90 deg).  Not 'floating': that would also free the three "
                        "translations the pivot forbids"]
        eye = np.eye(3)
        notes.append(f"pivot: {' '.join(_f(p) for p in point)}; joint axes x, y, z of the world at zero angles")
        return [_Joint(names[0], "continuous", point, eye, "world", links[0], comments=notes, axis=(1.0, 0.0, 0.0)),
                _Joint(names[1], "continuous", np.zeros(3), eye, links[0], links[1], axis=(0.0, 1.0, 0.0)),
                _Joint(names[2], "continuous", np.zeros(3), eye, links[1], links[2], axis=(0.0, 0.0, 1.0))]
    frame = direction_frame(axis)
    comments = list(base)
    if model in ("axial", "axial_relaxed", "screw"):
        kind, limit = "continuous", None
        if entry.samples is not None and len(entry.samples) > 1:
            angles, how = revolute_angles(entry, frame, point)
            kind = "revolute"
            limit, text = _limit(angles, "rad")
            comments.append(f"{text} ({how})")
        else:
            comments.append("continuous: the recording was not given, so the angle range it covered is unknown")
        if model == "axial_relaxed":
            comments.append("axial_relaxed: the body origin rides a circle about this axis "
                            f"(radius {float(entry.geometry.get('radius', float('nan'))):.6g} m) while the "
                            "orientation is free; the joint carries the origin's turn only")
        if model == "screw":
            pitch = float(entry.geometry.get("pitch", float("nan")))
            comments.append(f"screw: not representable in URDF (no helical joint); written as the nearest joint, "
                            f"a revolute about the screw axis; the body also advances {pitch:.6g} m/rad along the "
                            f"axis ({2 * math.pi * pitch * 1000:.4g} mm per turn, right-handed positive), which "
                            "this joint does not carry")
            warnings.warn(f"screw ({prefix}): URDF has no helical joint; wrote a revolute joint about its axis "
                          f"(pitch {pitch:.6g} m/rad not represented)", ExportWarning, stacklevel=3)
    elif model in ("prismatic", "prismatic_relaxed", "point_on_line", "cylindrical"):
        kind = "prismatic"
        if entry.samples is not None and len(entry.samples) > 1:
            limit, text = _limit(prismatic_positions(entry, frame, point), "m")
            comments.append(text + " (the " + ("contact point's" if model == "point_on_line" else "body origin's")
                            + " projection on the axis, from the joint origin)")
        else:
            limit = (-UNBOUNDED_TRAVEL, UNBOUNDED_TRAVEL)
            comments.append(f"limits +-{UNBOUNDED_TRAVEL:g} m stand for 'unbounded': the recording was not given, so "
                            "the travel it covered is unknown")
        if model == "prismatic_relaxed":
            comments.append("prismatic_relaxed: the body origin slides along this line while the orientation is "
                            "free; the joint carries the slide only")
        if model == "point_on_line":
            comments.append(f"point_on_line: the contact point ({_contact_text(entry)}) slides along this line and "
                            "the body turns freely about it; the joint carries the slide only")
        if model == "cylindrical":
            comments.append("cylindrical: not representable by one URDF joint (no cylindrical joint); written as "
                            "the nearest joint, a prismatic along the axis; the turn about the axis is not carried")
            warnings.warn(f"cylindrical ({prefix}): URDF has no cylindrical joint; wrote a prismatic joint along "
                          "its axis (the rotation about it not represented)", ExportWarning, stacklevel=3)
    elif model in _PLANES:
        kind, limit = "planar", None
        if model == "point_on_plane":
            comments.append(f"point_on_plane: the contact point ({_contact_text(entry)}) rides the plane and the "
                            "body tilts freely about it; the planar joint carries the slide in the plane and the "
                            "turn about its normal")
        elif model == "planar_relaxed":
            comments.append("planar_relaxed: the body origin slides on the plane while the orientation is free; the "
                            "planar joint carries the slide and the turn about the normal")
    else:
        raise ValueError(f"no URDF joint for model {model!r} (built-in models only)")
    comments.append(f"axis in the world: {' '.join(_f(a) for a in frame[:, 2])}; point: "
                    f"{' '.join(_f(p) for p in point)}")
    return [_Joint(prefix, kind, point, frame, "world", child, limit, comments)]


def _comment(text: str) -> str:
    return "<!-- " + text.replace("--", "- -") + " -->"


def to_urdf(result, *, name: str = "cinfer", demo=None) -> str:
    """The articulations of ``result`` as a URDF document (a string).

    ``result``: a FitResult, a Selection (its chosen fit) or an Inference (each kept
    segment one joint, all children of the ``world`` link).  ``demo``: the recording
    (for an inference, the whole one it ran on), for the joint limits.

    Mappings, and why (URDF 1.0 has revolute, continuous, prismatic, fixed, floating and
    planar joints, none spherical, helical or cylindrical):

    * axial, axial_relaxed: ``revolute`` about the fitted axis through the hinge centre,
      limited to the angle range the recording covered; ``continuous`` without the
      recording.  (The relaxed model's free orientation is no joint's: said in a comment.)
    * prismatic, prismatic_relaxed: ``prismatic`` along the line through its fitted
      point, limited to the range of the body origin's projection on it.
    * planar, planar_relaxed: ``planar`` with axis the plane normal (URDF's planar joint
      moves in the plane perpendicular to its axis) through ``normal * offset``.
    * point_on_plane: ``planar`` in the plane, with a comment: the contact point rides
      the plane and the body tilts freely about it, which one joint cannot carry.
    * point_on_line: ``prismatic`` along the line, the contact point's travel; comment.
    * ball_joint: three ``continuous`` revolutes about x, y, z through the pivot (two
      massless links between): exactly the three rotations a pivot allows; ``floating``
      would free its translations too.
    * screw: not representable; the nearest joint, a ``revolute`` about the axis, a
      comment with the pitch, and an :class:`ExportWarning`.
    * cylindrical: not representable by one joint; the nearest, a ``prismatic`` along
      the axis, a comment, and an :class:`ExportWarning`.

    Each joint's ``<origin>`` puts the fitted point at ``xyz`` and, by ``rpy``, the frame of
    :func:`direction_frame` (z the fitted direction); ``<axis xyz="0 0 1">``.  The fitted
    standard errors are in a comment.  Revolute and prismatic limits carry
    ``effort="0" velocity="0"``: a recorded articulation is passive (no actuator)."""
    entries = _entries(result, demo)
    if not entries:
        raise ValueError("nothing to export: no segment was kept")
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>",
             "  " + _comment(f"written by cinfer_jax.export: {len(entries)} articulation(s) inferred from a "
                             "recording; directions and points in the recording's world frame (m, rad)"),
             '  <link name="world"/>']
    multi = len(entries) > 1
    for i, entry in enumerate(entries):
        prefix = f"{name}_{i}_{entry.model}" if multi else f"{name}_{entry.model}"
        for joint in _joints_of(entry, prefix):
            lines.append("")
            lines += ["  " + _comment(c) for c in joint.comments]
            rpy = rpy_from_matrix(joint.frame)
            lines += [f"  <link name={quoteattr(joint.child)}/>",
                      f"  <joint name={quoteattr(joint.name)} type={quoteattr(joint.kind)}>",
                      f"    <parent link={quoteattr(joint.parent)}/>",
                      f"    <child link={quoteattr(joint.child)}/>",
                      f'    <origin xyz="{" ".join(_f(x) for x in joint.origin)}" rpy="{" ".join(_f(a) for a in rpy)}"/>',
                      f'    <axis xyz="{" ".join(_f(a) for a in joint.axis)}"/>']
            if joint.limit is not None:
                lines.append(f'    <limit lower="{_f(joint.limit[0])}" upper="{_f(joint.limit[1])}" effort="0" '
                             'velocity="0"/>')
            lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_urdf(result, path, *, name: str = "cinfer", demo=None) -> Path:
    """Write :func:`to_urdf` to ``path``; returns the path."""
    path = Path(path)
    text = to_urdf(result, name=name, demo=demo)  # before opening: a failure leaves no file
    path.write_text(text)
    return path


# -- task frames -----------------------------------------------------------------------------------

_PROGRAMS: dict = {}


def _program(kind: str, model):
    """One jitted program per model and purpose (kept for the process)."""
    key = (kind, id(model))
    if key not in _PROGRAMS:
        if kind == "jacobians":
            def run(r, q, alpha):
                return phi_and_jacobians(model.phi, r, q, alpha)
        else:
            def one(r, q, v, omega, force, moment, alpha):
                phi_r, phi_pi = constraint_jacobians(model.phi, r, q, alpha)
                force_r, moment_r = model.friction(r, q, v, omega, force, moment, alpha)
                lam = multiplier_lsq(phi_r, phi_pi, force_r, moment_r).multipliers
                return -phi_r.T @ lam, force - force_r

            def run(r, q, v, omega, force, moment, alpha):
                return jax.vmap(one, in_axes=(0, 0, 0, 0, 0, 0, None))(r, q, v, omega, force, moment, alpha)
        _PROGRAMS[key] = (model, jax.jit(run))
    return _PROGRAMS[key][1]


def _on_constraint(model, alpha, r, q, iterations: int = 30) -> tuple[np.ndarray, np.ndarray, float]:
    """The pose nearest ``(r, q)`` (minimum-norm Gauss-Newton steps in position and a
    world-frame rotation vector) where ``phi = 0``, and the ``max |phi|`` left there: the
    Jacobians at such a pose span the constraint's reaction exactly, not up to the
    recording's noise."""
    program = _program("jacobians", model)
    r, q = np.asarray(r, float), _unit(q)
    for _ in range(iterations + 1):
        value, phi_r, phi_pi = (np.asarray(x) for x in program(jnp.asarray(r), jnp.asarray(q), alpha))
        if np.max(np.abs(value)) < 1e-13:
            break
        step = -np.linalg.pinv(np.concatenate([phi_r, phi_pi], axis=1), rcond=1e-10) @ value
        r, q = r + step[:3], _unit(_quat_mul(_quat_exp(step[3:]), q))
    return r, q, float(np.max(np.abs(value)))


def _representative_pose(entry: _Entry, model, alpha) -> tuple[np.ndarray, np.ndarray, str]:
    """A pose on the constraint: the segment's sample nearest its mean position, moved
    onto ``phi = 0``; without the recording, a pose 5 cm off the fitted point with the
    world's orientation, moved there."""
    if entry.samples is not None and len(entry.samples):
        s = entry.samples
        i = int(np.argmin(np.linalg.norm(s.position - s.position.mean(axis=0), axis=1)))
        r, q, left = _on_constraint(model, alpha, s.position[i], s.quat[i])
        where = f"the sample nearest the segment's mean position (t = {float(s.time[i]):.6g} s)"
    else:
        _, point = _axis_and_point(entry)
        r, q, left = _on_constraint(model, alpha, point + np.array([0.03, 0.04, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
        where = "a pose on the constraint near the fitted point (no recording given)"
    if left > 1e-9:
        where += f" (not brought onto the constraint: |phi| = {left:.3g} left; the selection is approximate)"
    return r, q, where


def constraint_frame(model: str, geometry: dict, r, q) -> tuple[np.ndarray, np.ndarray, str]:
    """``(origin (3,), axes (3, 3) rows x, y, z in the world, note)`` of a model's task frame
    at the pose ``(r, q)`` on the constraint.

    z is the fitted normal / axis / line direction (its sign as fitted); the origin is
    where the reaction force acts, so that each of the six task directions is either
    free or constrained: the tracked point (contact point or body origin) on the plane
    or line, the axis point nearest the body origin, the body origin on an
    axial-relaxed circle (x radial, valid at that pose), a ball joint's pivot (z towards
    the body origin).  Other models: world axes at the body origin."""
    entry = _Entry(model, {k: np.asarray(v, float) for k, v in geometry.items()}, {}, {}, None)
    tracked = _tracked_points(entry, r, q)[0]
    if model in _PLANES:
        n, point = _axis_and_point(entry)
        origin = tracked - ((tracked - point) @ n) * n
        return origin, direction_frame(n).T, "the tracked point on the plane"
    if model in _LINES or model == "axial":
        z, point = _axis_and_point(entry)
        origin = point + ((tracked - point) @ z) * z
        return origin, direction_frame(z).T, "the tracked point's projection on the axis"
    if model == "axial_relaxed":
        z, _ = _axis_and_point(entry)
        return np.asarray(r, float), direction_frame(z, x_hint=np.asarray(r) - geometry["center"]).T, \
            "the body origin on the circle (x radial: this frame holds at this pose)"
    if model == "ball_joint":
        c = np.asarray(geometry["center"], float)
        arm = np.asarray(r, float) - c
        return c, direction_frame(arm if np.linalg.norm(arm) > 1e-9 else [0.0, 0.0, 1.0]).T, \
            "the pivot (z towards the body origin)"
    return np.asarray(r, float), np.eye(3), "world axes at the body origin (no frame convention for this model)"


def selection_of(phi_r, phi_pi, r, origin, axes, dof: int) -> dict:
    """Which task-frame directions are free (position-controlled) and which constrained
    (force-controlled), from the constraint Jacobians at a pose on the constraint.

    The admissible twists are the null space of ``[Phi_r, Phi_pi]`` (the time derivative
    of ``phi = 0``; ``Phi_pi`` for a world-frame rotation, twists at the body origin).
    Taken at the task frame's origin ``o`` and in its axes (``v_r = v_o + omega x (r - o)``),
    ``J_task = [Phi_r R, (Phi_pi - Phi_r skew(r - o)) R]``; its null space ``N`` (``dof``
    columns, SI units: m and rad) is the position-controlled subspace and its rows' span
    the force-controlled one.  ``p_i = |N^T e_i|^2`` is 1 for a free direction and 0 for
    a constrained one; the ``dof`` directions of largest ``p_i`` are marked
    position-controlled.  ``decoupled``: every ``p_i`` within 1e-6 of 0 or 1 (the frame
    diagonalises the constraint); otherwise (a screw: turning moves along the axis) the
    free twists are given too."""
    rot = np.asarray(axes, float).T  # columns: task axes in the world
    jac = np.concatenate([phi_r @ rot, (phi_pi - phi_r @ _skew(np.asarray(r) - np.asarray(origin))) @ rot], axis=1)
    norms = np.linalg.norm(jac, axis=1, keepdims=True)
    jac = jac / np.where(norms > 0, norms, 1.0)
    _, _, vt = np.linalg.svd(jac)
    null = vt[6 - dof:].T if dof > 0 else np.zeros((6, 0))
    share = np.sum(null**2, axis=1)
    chosen = set(np.argsort(-share, kind="stable")[:dof].tolist())
    diagonal = [1 if i in chosen else 0 for i in range(6)]
    out = {"selection_matrix": diagonal,
           "position_controlled": [DIRECTIONS[i] for i in range(6) if diagonal[i]],
           "force_controlled": [DIRECTIONS[i] for i in range(6) if not diagonal[i]],
           "decoupled": bool(np.all(np.minimum(share, 1.0 - share) < 1e-6))}
    if not out["decoupled"]:
        out["free_twists"] = [[float(x) for x in col] for col in null.T]
    return out, share


def _wrench_summary(entry: _Entry, model, alpha) -> tuple[dict, list]:
    """``normal_force`` (mean |F_r|, N) and ``friction`` (sliding coefficient) from the
    recording's wrench with the fit's parameters, and notes on what was left out."""
    out, notes = {}, []
    s = entry.samples
    if s is None or not len(s):
        notes.append("normal_force omitted: the recording was not given (a fit keeps no multipliers; pass demo=)")
        return {"friction": None}, notes + ["friction: null, the recording was not given"]
    if not has_wrench(s):
        return {"friction": None}, ["normal_force omitted: the recording has no wrench (pose only)",
                                    "friction: null, the recording has no wrench"]
    program = _program("reaction", model)
    reaction, friction_force = (np.asarray(x) for x in program(
        jnp.asarray(s.smooth_position), jnp.asarray(s.smooth_quat), jnp.asarray(s.velocity),
        jnp.asarray(s.angular_velocity), jnp.asarray(s.force), jnp.asarray(s.moment), alpha))
    magnitude = np.linalg.norm(reaction, axis=1)
    out["normal_force"] = float(np.mean(magnitude))
    notes.append("normal_force: the mean magnitude of the reaction force -Phi_r^T lam, lam the per-sample "
                 "multipliers of the fit's constraint with friction removed by its law (for a plane the normal "
                 "force; for a line or joint the force across it)")
    if model.name not in _SLIDING:
        out["friction"] = None
        notes.append(f"friction: null, {model.name}'s friction law resists by a couple or thread, not a sliding "
                     "force: no coefficient")
        return out, notes
    # The tracked point's velocity from the recording's estimated twist (smoothed, not
    # raw differences, whose noise at 120 Hz is about the 1 cm/s threshold itself).
    lever = _tracked_points(entry, s.position, s.quat) - s.position
    tracked_speed = np.linalg.norm(s.velocity + np.cross(s.angular_velocity, lever), axis=1)
    moving = (tracked_speed > 0.01) & (magnitude > 1e-9)  # sliding above 1 cm/s
    if moving.sum() < 10:
        out["friction"] = None
        notes.append("friction: null, fewer than 10 samples slide faster than 1 cm/s")
        return out, notes
    out["friction"] = float(np.sum(np.linalg.norm(friction_force[moving], axis=1)) / np.sum(magnitude[moving]))
    notes.append("friction: sliding coefficient estimated here, sum |F_friction| / sum |F_reaction| over the samples "
                 "sliding faster than 1 cm/s, F_friction the force the model's friction law removed (the fit "
                 "itself estimates no coefficient: it removes friction by its direction)")
    return out, notes


def task_frame(result, *, demo=None) -> dict:
    """The task frames of ``result`` (FitResult, Selection or Inference) for a hybrid
    force/position controller, as a dict (schema: ``docs/exports.md``):

    ``{"schema": ..., "frame": "world", "directions": [tx, ty, tz, rx, ry, rz],
    "segments": [{"model", "dof", "start_time", "end_time", "origin", "axes", "pose",
    "selection_matrix", "position_controlled", "force_controlled", "decoupled",
    "normal_force", "friction", "notes", ...}]}``.

    The frame and selection come from the model's constraint Jacobians at a pose on the
    constraint (:func:`constraint_frame`, :func:`selection_of`); ``demo`` (the recording,
    for an inference the whole one) gives that pose, the times and the wrench."""
    entries = _entries(result, demo)
    segments = []
    for entry in entries:
        model = get_model(entry.model)
        if not entry.params:
            raise ValueError(f"{entry.model}: the result holds no fitted parameters (task frames need them)")
        alpha = {k: jnp.asarray(v) for k, v in entry.params.items()}
        r, q, where = _representative_pose(entry, model, alpha)
        origin, axes, origin_note = constraint_frame(entry.model, entry.geometry, r, q)
        _, phi_r, phi_pi = (np.asarray(x) for x in _program("jacobians", model)(jnp.asarray(r), jnp.asarray(q), alpha))
        selection, _ = selection_of(phi_r, phi_pi, r, origin, axes, model.dof)
        seg = {"model": entry.model, "dof": int(model.dof)}
        if entry.start_time is not None:
            seg |= {"start_time": entry.start_time, "end_time": entry.end_time}
        seg |= {"origin": [float(x) for x in origin], "axes": [[float(x) for x in row] for row in axes],
                "pose": {"position": [float(x) for x in r], "quat": [float(x) for x in q]}}
        seg |= selection
        wrench, notes = _wrench_summary(entry, model, alpha)
        seg |= wrench
        if entry.model == "screw":
            seg["pitch"] = float(entry.geometry["pitch"])
        seg["notes"] = [f"origin: {origin_note}, at {where}",
                        *(["screw: turning about z advances along it by the pitch (m/rad): tz and rz are coupled, "
                           "free_twists gives the admissible twist"] if entry.model == "screw" else []),
                        *notes]
        segments.append(seg)
    return {"schema": f"cinfer_jax task frame {SCHEMA_VERSION}", "frame": "world",
            "units": {"length": "m", "angle": "rad", "force": "N"}, "directions": list(DIRECTIONS),
            "segments": segments}


def write_task_frame(result, path, *, demo=None) -> Path:
    """Write :func:`task_frame` to ``path`` as YAML (PyYAML); returns the path."""
    import yaml  # noqa: PLC0415  (PyYAML: hydra-core's dependency, imported where used)

    path = Path(path)
    text = yaml.safe_dump(task_frame(result, demo=demo), sort_keys=False, default_flow_style=None, width=120)
    path.write_text(text)
    return path

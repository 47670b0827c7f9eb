"""CSV recordings.

One file, one header row, columns ``t,px,py,pz,qw,qx,qy,qz,fx,fy,fz,mx,my,mz`` (any order;
``t,px,py,pz,qw,qx,qy,qz`` alone is a pose-only recording: its wrench is zero, and every
fit of it is kinematic and says so),
or two files on their own clocks: a pose file ``t,px,py,pz,qw,qx,qy,qz`` and a wrench
file ``t,fx,fy,fz,mx,my,mz`` (``wrench_csv=``; see :mod:`cinfer_jax.data.streams`).

Units: seconds, metres (``units="mm"``: millimetres), a unit quaternion world-from-body,
N, N m.  The wrench is about the measurement-frame (body) origin, in world axes by default
or in the sensor's axes with ``wrench_frame="body"``.

**Quaternion order.**  ``quat_order="wxyz"`` (the default): the columns named ``qw`` ..
``qz`` are read by name.  Files that are scalar-last are common (ROS, Eigen's storage,
scipy): ``quat_order="xyzw"`` reads the four quaternion columns, *in the order they appear
in the file*, as ``(x, y, z, w)``, whatever their names.  Without an explicit
``quat_order``, a header listing ``qx,qy,qz,qw`` is refused (say which you mean), and a
quaternion whose ``qw`` column is mostly near 0 while ``qz`` is mostly near +-1 (what a
near-identity scalar-last orientation looks like under scalar-first names) is read as
named with a :class:`~cinfer_jax.data.demonstration.RecordingWarning` naming the other option: a
scalar-first recording turned half a turn about z looks the same, and refusing it
refused legal data.

A UTF-8 byte-order mark is accepted; missing, duplicated or unknown columns, text, NaN/inf,
rows of the wrong length are one-line :class:`DemonstrationError`\\ s.  Gaps in time (steps
longer than :data:`~cinfer_jax.data.demonstration.GAP_FACTOR` sample periods) split the recording and are
warned about (:class:`~cinfer_jax.data.demonstration.RecordingWarning`).  Parsing is vectorised
(``np.loadtxt``); the slow per-cell scan runs only to locate an error.
"""

from __future__ import annotations

import csv
import io as _io
import warnings
from pathlib import Path

import numpy as np

from cinfer_jax.data.demonstration import (
    GAP_FACTOR, Demonstration, DemonstrationError, RecordingWarning, from_arrays_split, rotate_wrench)
from cinfer_jax.data.streams import align

COLUMNS = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz", "fx", "fy", "fz", "mx", "my", "mz")
POSE_COLUMNS = COLUMNS[:8]
WRENCH_COLUMNS = ("t",) + COLUMNS[8:]
QUAT_COLUMNS = ("qw", "qx", "qy", "qz")
QUAT_ORDERS = ("wxyz", "xyzw")
UNITS = {"m": 1.0, "mm": 1e-3}
_NEAR_ZERO, _NEAR_ONE = 0.2, 0.8  # scalar-last detection: median |qw| below, median |qz| above


def _check_path(path: Path) -> None:
    if path.is_dir():
        raise DemonstrationError(f"{path}: is a directory, expected a CSV file")
    if not path.exists():
        raise DemonstrationError(f"{path}: no such file")
    if not path.is_file():
        raise DemonstrationError(f"{path}: not a regular file")


def _read_text(path: Path) -> str:
    _check_path(path)
    try:
        return path.read_text(encoding="utf-8-sig")  # strips a byte-order mark
    except UnicodeDecodeError:
        raise DemonstrationError(f"{path}: not UTF-8 text (is it a CSV file?)") from None
    except OSError as exc:
        raise DemonstrationError(f"{path}: cannot read ({exc.strerror or exc})") from None


def read_table(path, columns: tuple[str, ...], what: str = "CSV") -> tuple[list[str], np.ndarray]:
    """``(header, data)`` with ``data`` (N, len(columns)) in the order of ``columns``."""
    path = Path(path)
    text = _read_text(path)
    lines = text.splitlines()
    head = next((i for i, line in enumerate(lines) if line.strip()), None)
    if head is None:
        raise DemonstrationError(f"{path}: empty file")
    header = [c.strip().strip('"').strip() for c in next(csv.reader([lines[head]]))]
    missing = [c for c in columns if c not in header]
    extra = sorted({c for c in header if c not in columns})
    duplicated = sorted({c for c in header if header.count(c) > 1})
    if missing or extra or duplicated:
        parts = ([f"missing columns {','.join(missing)}"] if missing else []) + \
                ([f"unexpected columns {','.join(extra)}"] if extra else []) + \
                ([f"duplicated columns {','.join(duplicated)}"] if duplicated else [])
        raise DemonstrationError(f"{path}: {'; '.join(parts)} (expected a {what} with columns {','.join(columns)})")
    body = "\n".join(lines[head + 1:])
    order = [header.index(c) for c in columns]
    try:
        data = np.loadtxt(_io.StringIO(body), delimiter=",", ndmin=2, comments=None, dtype=float)
    except ValueError:
        data = None
    if data is None or data.shape[1] != len(header) or not np.isfinite(data).all():
        _locate_error(path, lines, head, header, columns, order)
        raise DemonstrationError(f"{path}: cannot parse")  # pragma: no cover (the scan always finds it)
    return header, data[:, order] if len(data) else np.zeros((0, len(columns)))


def _locate_error(path, lines, head, header, columns, order) -> None:
    """The slow scan, only to name the first bad line and column."""
    for lineno, line in enumerate(lines[head + 1:], start=head + 2):
        if not line.strip():
            continue
        row = next(csv.reader([line]))
        if len(row) != len(header):
            raise DemonstrationError(f"{path}: line {lineno} has {len(row)} fields, expected {len(header)}")
        for name, col in zip(columns, order):
            text = row[col].strip()
            try:
                value = float(text)
            except ValueError:
                raise DemonstrationError(f"{path}: line {lineno}, column {name}: not a number ({text!r})") from None
            if not np.isfinite(value):
                raise DemonstrationError(f"{path}: line {lineno}, column {name}: non-finite value ({text})")
        for col, text in enumerate(row):  # columns we read are fine; is another one broken?
            try:
                float(text)
            except ValueError:
                raise DemonstrationError(f"{path}: line {lineno}, column {header[col]}: not a number ({text!r})") from None


def _quaternion(path, header: list[str], data: np.ndarray, columns: tuple[str, ...], quat_order: str | None) -> np.ndarray:
    """(N, 4) scalar-first quaternions from the q columns (see the module docstring)."""
    if quat_order not in (None, *QUAT_ORDERS):
        raise DemonstrationError(f"quat_order must be 'wxyz' or 'xyzw', got {quat_order!r}")
    named = data[:, [columns.index(c) for c in QUAT_COLUMNS]]  # by name: w, x, y, z
    in_file = sorted(QUAT_COLUMNS, key=header.index)  # names in file order
    if quat_order == "xyzw":
        positional = data[:, [columns.index(c) for c in in_file]]  # x, y, z, w by position
        return positional[:, [3, 0, 1, 2]]
    if quat_order is None:
        if in_file == ["qx", "qy", "qz", "qw"]:
            raise DemonstrationError(
                f"{path}: the quaternion columns are in scalar-last order (qx,qy,qz,qw); pass --quat-order xyzw "
                "(quat_order='xyzw') to read them as (x, y, z, w), or --quat-order wxyz to read them by name "
                "(default wxyz: scalar first)")
        if len(named):
            med = np.median(np.abs(named), axis=0)
            if med[0] < _NEAR_ZERO and med[3] > _NEAR_ONE:
                # A warning, not a refusal: a scalar-first quaternion near a half turn
                # about z looks exactly like this, and the header names the order.
                warnings.warn(RecordingWarning(
                    f"{path}: the quaternion may be scalar-last: column qw is mostly near 0 (median |qw| "
                    f"{med[0]:.2f}) and column qz near +-1 (median |qz| {med[3]:.2f}), read as named (w, x, y, z); "
                    "if the file is (x, y, z, w) pass --quat-order xyzw (quat_order='xyzw')"), stacklevel=3)
    return named


def _pose_only_header(path: Path) -> bool:
    """Whether a file's header names the pose columns and none of the wrench's (a
    recording without a force/torque sensor, e.g. camera tracking)."""
    lines = _read_text(path).splitlines()
    head = next((line for line in lines if line.strip()), "")
    header = {c.strip().strip('"').strip() for c in next(csv.reader([head]))} if head else set()
    return set(POSE_COLUMNS) <= header and not header & set(COLUMNS[8:])


def _scale(units: str) -> float:
    if units not in UNITS:
        raise DemonstrationError(f"units must be one of {', '.join(UNITS)} (positions), got {units!r}")
    return UNITS[units]


# A hand-held tool or a robot's end effector moves within a few metres of the tracking
# origin; positions spread over more than this (m) read as millimetres in metres.  A
# physical bound for a warning that changes no answer, not chosen on any data.
PLAUSIBLE_SPREAD_M = 20.0


def _check_units(path, position: np.ndarray, units: str) -> None:
    """Warn (one line) where the positions spread over more than
    :data:`PLAUSIBLE_SPREAD_M` metres: read as metres, millimetres put a plane hundreds
    of metres away, and the fit converges there without knowing why."""
    if len(position) < 2:
        return
    spread = float(np.linalg.norm(np.ptp(position, axis=0)))
    if spread > PLAUSIBLE_SPREAD_M:
        hint = "pass --units mm (units='mm')" if units == "m" else "check the position columns' units"
        warnings.warn(RecordingWarning(
            f"{path}: the positions spread over {spread:.4g} m, more than a tool moves "
            f"({PLAUSIBLE_SPREAD_M:g} m); if they are millimetres, {hint}"), stacklevel=3)


def load_csv(path, wrench_frame: str = "world", *, wrench_csv=None, quat_order: str | None = None,
             units: str = "m", time_offset: float = 0.0, rate: float | None = None,
             gap_factor: float = GAP_FACTOR, **kwargs) -> Demonstration:
    """Read a recording; every problem is a :class:`DemonstrationError` with a one-line reason.

    ``wrench_csv``: a separate wrench file (``t,fx,fy,fz,mx,my,mz``) on its own clock; then
    ``path`` is the pose file (``t,px,py,pz,qw,qx,qy,qz``) and the two are aligned on the
    pose clock by :func:`cinfer_jax.data.streams.align` (``time_offset`` added to the wrench
    stamps, ``rate`` for a uniform clock instead).  ``units``: ``"m"`` or ``"mm"`` for
    positions.  Extra keyword arguments go to :meth:`Demonstration.from_arrays`.
    """
    path = Path(path)
    scale = _scale(units)
    if wrench_csv is None:
        if time_offset or rate is not None:
            raise DemonstrationError("time_offset and rate need a separate wrench file (wrench_csv / --wrench-csv)")
        columns = POSE_COLUMNS if _pose_only_header(path) else COLUMNS
        header, data = read_table(path, columns, "pose CSV" if columns is POSE_COLUMNS else "CSV")
        quat = _quaternion(path, header, data, columns, quat_order)
        if columns is POSE_COLUMNS:  # no sensor: an all-zero wrench, which every fit reads as pose only
            data = np.concatenate([data, np.zeros((len(data), 6))], axis=1)
        _check_units(path, data[:, 1:4] * scale, units)
        try:
            return from_arrays_split(data[:, 0], data[:, 1:4] * scale, quat, data[:, 8:11], data[:, 11:14],
                                     wrench_frame=wrench_frame, gap_factor=gap_factor, source=str(path), **kwargs)
        except DemonstrationError as exc:
            raise DemonstrationError(f"{path}: {exc}") from None

    wrench_path = Path(wrench_csv)
    header, pose = read_table(path, POSE_COLUMNS, "pose CSV")
    quat = _quaternion(path, header, pose, POSE_COLUMNS, quat_order)
    _check_units(path, pose[:, 1:4] * scale, units)
    _, wrench = read_table(wrench_path, WRENCH_COLUMNS, "wrench CSV")
    try:
        demo, _ = align(pose[:, 0], pose[:, 1:4] * scale, quat, wrench[:, 0], wrench[:, 1:4], wrench[:, 4:7],
                        wrench_frame=wrench_frame, time_offset=time_offset, rate=rate, gap_factor=gap_factor,
                        source=str(path), **kwargs)
    except DemonstrationError as exc:
        raise DemonstrationError(f"{path} + {wrench_path}: {exc}") from None
    return demo


def save_csv(demo: Demonstration, path, wrench_frame: str = "world") -> Path:
    """Write a recording (velocities are not stored: they are re-estimated on load)."""
    force, moment = demo.force, demo.moment
    if wrench_frame == "body":
        force, moment = rotate_wrench(demo.quat, force, moment, to="body")
    elif wrench_frame != "world":
        raise DemonstrationError(f"wrench_frame must be 'world' or 'body', got {wrench_frame!r}")
    path = Path(path)
    table = np.column_stack([demo.time, demo.position, demo.quat, force, moment])
    with path.open("w", newline="") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        np.savetxt(fh, table, delimiter=",", fmt="%.10g")
    return path


def save_streams_csv(pose_path, wrench_path, pose: tuple, wrench: tuple) -> tuple[Path, Path]:
    """Write a two-file recording: ``pose = (t, position, quat)``, ``wrench = (t, force, moment)``."""
    pose_path, wrench_path = Path(pose_path), Path(wrench_path)
    for p, cols, arrays in [(pose_path, POSE_COLUMNS, pose), (wrench_path, WRENCH_COLUMNS, wrench)]:
        with p.open("w", newline="") as fh:
            fh.write(",".join(cols) + "\n")
            np.savetxt(fh, np.column_stack(arrays), delimiter=",", fmt="%.10g")
    return pose_path, wrench_path

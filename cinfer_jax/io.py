"""CSV recordings: one header row, columns ``t,px,py,pz,qw,qx,qy,qz,fx,fy,fz,mx,my,mz``.

Units: seconds, metres, a scalar-first unit quaternion (world-from-body), N, N m.  The
wrench is about the measurement-frame (body) origin, in world axes by default or in the
sensor's axes with ``wrench_frame="body"``.  Columns may come in any order; missing,
duplicated or unknown columns are refused.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from cinfer_jax.data import Demonstration, DemonstrationError, rotate_wrench

COLUMNS = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz", "fx", "fy", "fz", "mx", "my", "mz")


def load_csv(path, wrench_frame: str = "world", **kwargs) -> Demonstration:
    """Read a recording; every problem is a :class:`DemonstrationError` with a one-line reason.

    Extra keyword arguments go to :meth:`Demonstration.from_arrays`.
    """
    path = Path(path)
    if not path.is_file():
        raise DemonstrationError(f"{path}: no such file")
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise DemonstrationError(f"{path}: cannot read ({exc})") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise DemonstrationError(f"{path}: empty file")
    header = [c.strip() for c in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    extra = sorted({c for c in header if c not in COLUMNS})
    duplicated = sorted({c for c in header if header.count(c) > 1})
    if missing or extra or duplicated:
        parts = ([f"missing columns {','.join(missing)}"] if missing else []) + \
                ([f"unexpected columns {','.join(extra)}"] if extra else []) + \
                ([f"duplicated columns {','.join(duplicated)}"] if duplicated else [])
        raise DemonstrationError(f"{path}: {'; '.join(parts)} (expected {','.join(COLUMNS)})")
    order = [header.index(c) for c in COLUMNS]
    data = np.empty((len(rows) - 1, len(COLUMNS)))
    for i, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise DemonstrationError(f"{path}: line {i + 2} has {len(row)} fields, expected {len(header)}")
        for j, col in enumerate(order):
            text = row[col].strip()
            try:
                value = float(text)
            except ValueError:
                raise DemonstrationError(f"{path}: line {i + 2}, column {COLUMNS[j]}: not a number ({text!r})") from None
            if not np.isfinite(value):
                raise DemonstrationError(f"{path}: line {i + 2}, column {COLUMNS[j]}: non-finite value ({text})")
            data[i, j] = value
    try:
        return Demonstration.from_arrays(data[:, 0], data[:, 1:4], data[:, 4:8], data[:, 8:11], data[:, 11:14],
                                         wrench_frame=wrench_frame, **kwargs)
    except DemonstrationError as exc:
        raise DemonstrationError(f"{path}: {exc}") from None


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

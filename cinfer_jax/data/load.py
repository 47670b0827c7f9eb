"""One reader for every recording, used by the Python API (``cj.load``) and the CLI.

:func:`load` reads a CSV (one clock, or poses and a wrench CSV on two) or a bag / MCAP
file (by what the path is), applies the sensor compensation of a
:class:`~cinfer_jax.data.sensor.SensorSetup` (an offset F/T sensor, its bias, the tool's
weight) and a noise figure the user knows (a data sheet), and reports what it did in a
JSON-ready ``info``.  Options that do not apply to the file are an error naming them
(:class:`LoadOptionError`), never silently ignored.
"""

from __future__ import annotations

import glob
from pathlib import Path

from cinfer_jax.data import bags
from cinfer_jax.data import noise as noise_model
from cinfer_jax.data.demonstration import GAP_FACTOR, Demonstration, gap_spans
from cinfer_jax.data.io import load_csv
from cinfer_jax.data.sensor import SensorSetup, compensate

BAG_ONLY = ("pose_topic", "wrench_topic", "parent_frame", "child_frame")
CSV_ONLY = ("quat_order", "wrench_csv")
_BAG_REPORT = ("pose_topic", "wrench_topic", "frames", "time_origin_ns", "pose_rate_hz", "wrench_rate_hz",
               "filter_samples")


class LoadOptionError(ValueError):
    """Options that do not apply to this recording; ``options`` names them (the CLI
    prints them as its flags)."""

    def __init__(self, options, message: str):
        self.options = tuple(options)
        self.reason = message
        super().__init__(f"{', '.join(self.options)}: {message}")


def load(path, *, wrench_frame: str | None = None, wrench_csv=None, quat_order: str | None = None, units: str = "m",
         pose_topic: str | None = None, wrench_topic: str | None = None, parent_frame: str | None = None,
         child_frame: str | None = None, clock: str = "header", time_offset: float = 0.0, rate: float | None = None,
         gap_factor: float = GAP_FACTOR, sensor: SensorSetup | None = None,
         noise: dict | None = None) -> tuple[Demonstration, dict]:
    """``(demo, info)`` of the recording at ``path``.

    Arguments:
        path: a CSV file, a ROS 1 ``.bag``, a ROS 2 bag directory or an ``.mcap`` file.
        wrench_frame: ``"world"`` or ``"body"`` axes of the wrench (default: world for
            CSV, body for bags, where it is a sensor's).
        wrench_csv, quat_order, units: CSV only (:func:`~cinfer_jax.data.io.load_csv`).
        pose_topic, wrench_topic, parent_frame, child_frame, clock: bags only
            (:func:`~cinfer_jax.data.bags.load_bag`).
        time_offset, rate: two clocks (a bag, or a CSV with ``wrench_csv``).
        sensor: compensation applied to the wrench as loaded (read back in body axes).
        noise: ``{"force": N, "moment": N m, ...}`` figures that replace the estimate.

    Returns the demonstration and ``info`` (format, topics, compensation report, the
    given noise, samples, duration, gaps).  Raises ``FileNotFoundError``,
    :class:`LoadOptionError` or the readers' ``DemonstrationError``.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or directory")
    given = {"pose_topic": pose_topic, "wrench_topic": wrench_topic, "parent_frame": parent_frame,
             "child_frame": child_frame, "quat_order": quat_order, "wrench_csv": wrench_csv}
    named = lambda names: [n for n in names if given.get(n) is not None]  # noqa: E731
    if bags.is_bag(path) and not wrench_csv:
        wrong = named(CSV_ONLY) + (["units"] if units != "m" else [])
        if wrong:
            raise LoadOptionError(wrong, f"only for CSV input; {path} is a bag")
        demo, report = bags.load_bag(path, pose_topic, wrench_topic, wrench_frame=wrench_frame or "body",
                                     parent_frame=parent_frame, child_frame=child_frame, time_offset=time_offset,
                                     rate=rate, clock=clock, gap_factor=gap_factor, return_report=True)
        info = {"path": str(path), "format": "bag", **{k: report[k] for k in _BAG_REPORT}}
    else:
        if named(BAG_ONLY):
            raise LoadOptionError(named(BAG_ONLY), f"only for bag / MCAP input; {path} is read as CSV")
        if clock != "header":
            raise LoadOptionError(["clock"], "only for bag / MCAP input")
        if not wrench_csv and (time_offset or rate is not None):
            raise LoadOptionError(["time_offset", "rate"], "need two clocks: a bag, or a pose CSV with a wrench CSV")
        demo = load_csv(path, wrench_frame=wrench_frame or "world", wrench_csv=wrench_csv, quat_order=quat_order,
                        units=units, time_offset=time_offset, rate=rate, gap_factor=gap_factor)
        info = {"path": str(path), "format": "csv"} | ({"wrench_csv": str(wrench_csv)} if wrench_csv else {})
    if sensor is not None:
        demo, report = compensate(demo, sensor)
        info |= {"compensation": report}
    if noise:
        demo = noise_model.with_given_noise(demo, **noise)
        info |= {"noise_given": dict(noise)}
    gaps = gap_spans(demo.time, gap_factor)
    return demo, info | {"samples": len(demo), "duration_s": demo.duration, "gaps": [list(g) for g in gaps]}


RECORDING_SUFFIXES = (".csv", ".bag", ".mcap")


def expand_recordings(paths) -> list[Path]:
    """The recordings that ``paths`` name, in order: a file itself; a directory's CSV,
    ``.bag`` and ``.mcap`` files and ROS 2 bag directories (sorted; a ROS 2 bag
    directory given itself is one recording); a glob pattern (``data/*.csv``, quoted so
    the shell leaves it) its sorted matches.  Raises ``FileNotFoundError`` naming a path
    that names none."""
    out: list[Path] = []
    for text in map(str, paths):
        path = Path(text)
        if path.is_dir() and not bags.is_bag(path):
            found = sorted(p for p in path.iterdir()
                           if (p.is_file() and p.suffix.lower() in RECORDING_SUFFIXES) or (p.is_dir() and bags.is_bag(p)))
            if not found:
                raise FileNotFoundError(f"{path}: a directory with no recording (.csv, .bag, .mcap, ROS 2 bag)")
            out += found
        elif path.exists():
            out.append(path)
        elif any(ch in text for ch in "*?["):
            matches = sorted(Path(p) for p in glob.glob(text))
            if not matches:
                raise FileNotFoundError(f"{text}: no file matches")
            out += matches
        else:
            raise FileNotFoundError(f"{path}: no such file or directory")
    return out

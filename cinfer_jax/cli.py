"""``cinfer``: the command line.

    cinfer fit RECORDING --model NAME [--method wrench|kinematic] [--restarts N] [--wrench-frame world|body]
    cinfer select RECORDING [--models a,b] [--selector combined|kinematic|penalized|bic|bic_kinematic]
    cinfer infer RECORDING [--models a,b] [--selector NAME] [--segmentation force|changepoint] [--figure FIG.png]
    cinfer fit|infer ... [--urdf OUT.urdf] [--task-frame OUT.yaml]   (cinfer_jax.export, docs/exports.md)
    cinfer topics BAG                     (pose and wrench topics of a ROS bag / MCAP file)
    cinfer generate --model NAME --out DEMO.csv|DEMO.bag|DEMO.mcap|DIR [--seed S] [--duration T]
    cinfer demo [--seed S] [--figure FIG.png]
    cinfer recovery
    cinfer warmup [--samples N,N] [--models a,b] [--commands select,fit]   (compile and save programs ahead)
    cinfer models

A RECORDING is a CSV file (``t,px,py,pz,qw,qx,qy,qz,fx,fy,fz,mx,my,mz``), a pose CSV with
``--wrench-csv W.csv``, a ROS 1 ``.bag``, a ROS 2 bag directory (sqlite3 or MCAP) or an
``.mcap`` file (``--pose-topic``, ``--wrench-topic``; one candidate of each is picked
automatically).  ``--models-from FILE.py|module`` imports user-registered models first.

stdout carries only the result (JSON; a table for ``demo`` and ``recovery``); logs,
warnings and figure paths go to stderr (``--quiet`` silences logs and progress, not
warnings).  Bad input is one line on stderr and exit status 2, never a traceback; a
reader that leaves before the output is written (``| head``) ends it quietly, status 141.
``select`` and ``infer`` exit with status 3 when no candidate explains the recording
(the JSON's ``verdict`` / ``explained`` say so and why; ``--best-anyway`` answers with
the best, exit 0); before that they try the recording's other readings (the wrench in
the other axes, the other quaternion order) and name one that explains it, or use it
with ``--wrench-frame auto`` / ``--quat-order auto``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import cinfer_jax as cj
from cinfer_jax import __version__, save_csv
from cinfer_jax.core import progress
from cinfer_jax.data import bags, noise, sensor, streams
from cinfer_jax.data.demonstration import GAP_FACTOR
from cinfer_jax.data.io import save_streams_csv
from cinfer_jax.data.load import BAG_ONLY, LoadOptionError, expand_recordings, load
from cinfer_jax.inference.contact import wrench_at_noise_level
from cinfer_jax.export import write_task_frame, write_urdf
from cinfer_jax.fitting.config import FitConfig
from cinfer_jax.fitting.objectives import METHODS  # the names of objectives.Method, checked once there
from cinfer_jax.inference.evaluation import summarize_errors
from cinfer_jax.inference.segmentation import SEGMENTATIONS, InferenceConfig
from cinfer_jax.inference import warmup
from cinfer_jax.inference.selection import SELECTORS, UNEXPLAINED_CAUSES
from cinfer_jax.jit import programs
from cinfer_jax.models import default_candidates, get_model, list_models
from cinfer_jax.models import import_models as models_import  # the CLI's import_models wraps it
from cinfer_jax.plotting import plot_fit, plot_inference
from cinfer_jax.studies.paper import espresso_inference
from cinfer_jax.synthetic import composite
from cinfer_jax.synthetic import generator as synthetic

# The defaults of fit and infer live in their dataclasses; the CLI's options read them.
_FIT, _INFER = FitConfig(), InferenceConfig()
WRENCH_FRAMES = ("world", "body")
QUAT_ORDERS = ("wxyz", "xyzw")
AUTO = "auto"  # --wrench-frame auto / --quat-order auto: the reading that explains the recording
EXIT_UNEXPLAINED = 3  # select / infer: no candidate explains the recording (--best-anyway: the best, exit 0)
UNITS = ("m", "mm")
CLOCKS = ("header", "receive")
GENERATE_FORMATS = ("csv", "ros1", "ros2-mcap", "ros2-sqlite3", "mcap")
POSE_TYPES = ("PoseStamped", "TransformStamped", "tf")


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        raise CliError(f"{message} (try '{self.prog} --help')")


_state = {"quiet": False}


def _log(msg: str) -> None:
    if not _state["quiet"]:
        print(msg, file=sys.stderr, flush=True)


def _warn_line(message, category, filename, lineno, file=None, line=None):  # warnings.showwarning
    print(f"cinfer: warning: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def setup_compilation_cache() -> None:
    """Persistent program caches (on by default; CINFER_CACHE_DIR=off disables them):
    XLA executables and traced programs under ``~/.cache/cinfer_jax`` (see
    :mod:`cinfer_jax.jit.programs`)."""

    if programs.default_cache_root() is not None and programs.enable_persistent_cache() is None:
        _log(f"warning: cannot use the program cache at {programs.default_cache_root()}")


def import_models(spec: str) -> None:
    """``--models-from``: :func:`cinfer_jax.models.import_models`, any failure one line."""
    try:
        models_import([spec])
    except FileNotFoundError:
        raise CliError(f"--models-from {spec}: no such file") from None
    except Exception as exc:  # noqa: BLE001  (user code: any failure is one line)
        raise CliError(f"--models-from {spec}: cannot import ({type(exc).__name__}: {' '.join(str(exc).split())})") from None


def _model_name(name: str) -> str:
    """Validate the name up front (before reading files); UnknownModelError is one line."""

    return get_model(name).name


def _models_arg(text):
    if text is None:
        return None

    names = tuple(get_model(m.strip()).name for m in text.split(",") if m.strip())
    if not names:
        raise CliError("--models: give at least one model name")
    return names


# --- reading a recording -------------------------------------------------------------------

def _sensor_setup(args):
    """The :class:`~cinfer_jax.data.sensor.SensorSetup` of --sensor-pose / --bias /
    --tool-mass / --tool-com (``None`` when none is given)."""
    pose, bias = getattr(args, "sensor_pose", None), getattr(args, "bias", "none")
    mass, com = getattr(args, "tool_mass", None), getattr(args, "tool_com", None)
    if pose is None and bias == "none" and mass is None and com is None:
        return None
    try:
        setup = sensor.SensorSetup(sensor_pose=sensor.parse_pose(pose) if pose else None, bias=bias,
                                   tool_mass=mass if (mass is not None or bias != "auto") else None,
                                   tool_com=sensor.parse_vector(com, "--tool-com") if com else
                                   (None if bias == "auto" else (0.0, 0.0, 0.0)))
        if setup.tool_mass is None:
            setup = sensor.SensorSetup(setup.sensor_pose, setup.bias, None, setup.tool_com)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return setup


def load_recording(args):
    """``(demo, info)`` from the input options, by :func:`cinfer_jax.data.load.load`;
    ``info`` goes into the JSON output."""
    setup = _sensor_setup(args)
    try:
        given = noise.check_figures(noise.parse_noise(args.noise)) if getattr(args, "noise", None) else None
    except ValueError as exc:
        raise CliError(f"--noise: {exc}") from None
    options = {"wrench_frame": _stated(args.wrench_frame), "quat_order": _stated(getattr(args, "quat_order", None))}
    options |= {name: getattr(args, name, None) for name in (*BAG_ONLY, "wrench_csv")}
    options |= {name: getattr(args, name, default) for name, default in
                (("units", "m"), ("clock", "header"), ("time_offset", 0.0), ("rate", None), ("gap_factor", GAP_FACTOR))}
    with warnings.catch_warnings():
        warnings.simplefilter("always", sensor.CompensationWarning)
        try:
            demo, info = load(args.demo, sensor=setup, noise=given, **options)
        except FileNotFoundError as exc:
            raise CliError(str(exc)) from None
        except LoadOptionError as exc:
            flags = [f"--{name.replace('_', '-')}" for name in exc.options]
            raise CliError(f"{' and '.join(flags) if len(flags) == 2 else ', '.join(flags)}: {exc.reason}") from None
    gaps = info["gaps"]
    _log(f"read {args.demo}: {len(demo)} samples, {demo.duration:.2f} s"
         + (f", {len(gaps)} gap{'s' * (len(gaps) != 1)} (split there)" if gaps else ""))
    return demo, info


def _stated(value):
    """An option's value as the readers take it (``auto`` starts from their default)."""
    return None if value == AUTO else value


def _is_bag(args) -> bool:
    return bags.is_bag(Path(args.demo)) and not args.wrench_csv


def _other_readings(args) -> list:
    """``[(flags, args)]``: the recording read the other ways its file cannot tell apart by
    values: the wrench in the other axes (not with sensor compensation, whose wrench is
    the sensor's by definition), the other quaternion order (CSV only), and both."""

    bag = _is_bag(args)
    frame = _stated(args.wrench_frame) or ("body" if bag else "world")
    order = _stated(getattr(args, "quat_order", None)) or "wxyz"
    compensated = getattr(args, "sensor_pose", None) or getattr(args, "bias", "none") != "none" or \
        getattr(args, "tool_mass", None) is not None or getattr(args, "tool_com", None)
    frames = [frame] + ([] if compensated else [f for f in WRENCH_FRAMES if f != frame])
    orders = [order] + ([] if bag else [o for o in QUAT_ORDERS if o != order])
    out = []
    for f in frames:
        for o in orders:
            if (f, o) == (frame, order):
                continue
            other = copy.copy(args)
            other.wrench_frame, other.quat_order = f, (None if bag else o)
            flags = ([f"--wrench-frame {f}"] if f != frame else []) + ([f"--quat-order {o}"] if o != order else [])
            out.append((" ".join(flags), other, {"wrench_frame": f != frame, "quat_order": o != order}))
    return out


def _answer(args, run, explained, poor_of):
    """``(result, info, readings)``: ``run(demo)`` on the recording as stated; when its
    result does not explain the data (``explained``), the other readings
    (:func:`_other_readings`) are run too.  One that explains it with at most half the
    poor samples (``poor_of``) is *used* when the options it changes were ``auto``, and
    otherwise named in ``readings`` (the result stays the stated reading's).  Why: a
    sensor-frame wrench read as world, or scalar-last quaternions under ``qw..qz``
    headers, give a confident wrong model with nothing in the file to tell; the physics
    tells (only the right reading is explained by a constraint)."""
    demo, info = load_recording(args)
    result = run(demo)
    info = info | {"wrench_frame": _stated(args.wrench_frame) or ("body" if _is_bag(args) else "world")} | \
        ({} if _is_bag(args) else {"quat_order": _stated(args.quat_order) or "wxyz"})
    if explained(result):
        return result, info, None
    progress.step("the result explains the data poorly: trying the other readings of the recording")
    tried, best = [], None
    # A force at its noise level reads the same in any axes: only the quaternion order
    # can then change the answer (a cheap check first, so a refusal comes sooner).
    quiet = noise.has_wrench(demo) and wrench_at_noise_level(demo)
    for flags, other, changes in _other_readings(args):
        if quiet and changes["wrench_frame"]:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                demo_other, info_other = load_recording(other)
            except (CliError, ValueError):
                continue
        alternative = run(demo_other)
        row = {"reading": flags, "explained": bool(explained(alternative)), "poor_fraction": float(poor_of(alternative))}
        tried.append(row)
        if row["explained"] and row["poor_fraction"] <= 0.5 * poor_of(result) and \
                (best is None or row["poor_fraction"] < best[0]["poor_fraction"]):
            best = (row, alternative, info_other, other, changes)
    progress.done()
    readings = {"stated_poor_fraction": float(poor_of(result)), "tried": tried, "explains": None, "used": None}
    if best is not None:
        row, alternative, info_other, other, changes = best
        readings["explains"] = row["reading"]
        auto = {"wrench_frame": args.wrench_frame == AUTO, "quat_order": getattr(args, "quat_order", None) == AUTO}
        if all(auto[k] for k, changed in changes.items() if changed):
            readings["used"] = row["reading"]
            _log(f"auto: read with {row['reading']} (explained: {row['poor_fraction']:.0%} poor samples; as stated "
                 f"{readings['stated_poor_fraction']:.0%})")
            info_other = info_other | {"wrench_frame": other.wrench_frame} | \
                ({} if _is_bag(other) else {"quat_order": other.quat_order or "wxyz"})
            return alternative, info_other | {"auto": row["reading"]}, readings
    return result, info, readings


def _unexplained_lines(message: str, readings: dict | None) -> list:
    if readings and readings.get("explains"):
        return [message, f"read with {readings['explains']} the recording is explained: rerun with "
                         f"{readings['explains']} (or 'auto')"]
    tried = "; the other readings were no better (" + ", ".join(r["reading"] for r in readings["tried"]) + ")" \
        if readings and readings.get("tried") else ""
    return [message + tried, "likely causes: " + "; ".join(UNEXPLAINED_CAUSES)]


# --- commands ------------------------------------------------------------------------------

def _each_recording(command):
    """``command`` over every recording the ``RECORDING`` arguments name
    (:func:`cinfer_jax.data.load.expand_recordings`), one JSON line each, in this process:
    the programs the first builds or loads serve the rest.  One recording: ``command``
    as it is.  Several: a recording that fails prints ``{"recording": {"path": ...},
    "error": ...}`` and the others go on; the exit status is the largest."""

    def run(args) -> int:
        paths = []
        for text in args.demo:
            try:
                paths += expand_recordings([text])
            except FileNotFoundError as exc:
                if len(args.demo) == 1:
                    raise CliError(str(exc)) from None
                paths.append(Path(text))  # its own error line, in its place
        if len(paths) == 1:
            return command(_with_demo(args, paths[0]))
        wrench_csv = getattr(args, "wrench_csv", None)
        for option in ("figure", "urdf", "task_frame", "html"):
            if getattr(args, option, None):
                raise CliError(f"--{option.replace('_', '-')} takes one recording; {len(paths)} were given")
        if wrench_csv:
            raise CliError(f"--wrench-csv takes one pose recording; {len(paths)} were given")
        status = 0
        for k, path in enumerate(paths):
            progress.step(f"recording {k + 1}/{len(paths)}: {path}")
            try:
                code = command(_with_demo(args, path))
            except (CliError, ValueError, OSError) as exc:
                print(f"cinfer: error: {path}: {' '.join(str(exc).split())}", file=sys.stderr)
                print(json.dumps({"recording": {"path": str(path)}, "error": " ".join(str(exc).split())}))
                code = 2
            sys.stdout.flush()
            status = max(status, code)
        return status

    run.__doc__ = command.__doc__
    return run


def _with_demo(args, path):
    one = copy.copy(args)
    one.demo = str(path)
    return one


def cmd_fit(args) -> int:
    model = _model_name(args.model)
    t0 = time.perf_counter()
    demo_of = {}  # id(result) -> the reading it was fitted to (the figure draws that one)

    def run(demo):
        progress.step(f"fitting {model} ({args.method}) to {len(demo)} samples")
        fitted = cj.fit(demo, model, args.method, restarts=args.restarts, irls_iterations=args.irls_iterations,
                        seed=args.seed)
        progress.done()
        demo_of[id(fitted)] = demo
        return fitted

    result, info, readings = _answer(args, run, lambda r: not r.poor, lambda r: r.quality["poor_fraction"])
    _log(f"fitted {model} ({result.method}) to {result.num_samples} samples in {time.perf_counter() - t0:.2f} s"
         + ("; the recording has no wrench (pose only), so the fit is kinematic"
            if result.method != args.method and not result.noise.get("estimate", {}).get("wrench", True) else ""))
    out = result.to_dict()
    if result.poor:
        lines = _unexplained_lines(f"the {model} fit explains the data poorly ({result.quality['poor_fraction']:.0%} "
                                   "of samples above 5x the noise scales)", readings)
        for line in lines:
            print(f"warning: {line}", file=sys.stderr)
    print(json.dumps({k: out[k] for k in ("model", "method", "objective", "params", "geometry")} |
                     {"status": out["status"], "num_samples": out["num_samples"], "noise": out["noise"],
                      "quality": out["quality"], "uncertainty": out["uncertainty"], "recording": info}
                     | ({"readings": readings} if readings else {})))
    if args.figure:
        _log(f"figure: {plot_fit(demo_of[id(result)], result, args.figure)}")
    _write_exports(args, result, demo_of[id(result)])
    return 0


def _write_exports(args, result, demo) -> None:
    """``--urdf`` and ``--task-frame`` (:mod:`cinfer_jax.export`) of a fit or an inference,
    with the recording it was made on (the joint limits, the reaction force); an
    inference that kept no segment writes neither (said on stderr)."""
    if not (getattr(args, "urdf", None) or getattr(args, "task_frame", None)):
        return
    if hasattr(result, "segments") and not result.segments:
        print("warning: no segment was kept: --urdf / --task-frame not written", file=sys.stderr)
        return
    if args.urdf:
        _log(f"urdf: {write_urdf(result, args.urdf, demo=demo)}")
    if args.task_frame:
        _log(f"task frame: {write_task_frame(result, args.task_frame, demo=demo)}")


def cmd_select(args) -> int:
    models = _models_arg(args.models)
    sel, info, readings = _answer(args, lambda demo: cj.select(demo, models, selector=args.selector),
                                  lambda s: s.explained, lambda s: s.fits[s.model].quality["poor_fraction"])
    out = sel.to_dict() | {"recording": info}
    for note in sel.notes:
        _log(f"note: {note}")
    if readings:
        out["verdict"]["readings"] = readings
    if sel.explained:
        print(json.dumps(out))
        return 0
    for line in _unexplained_lines(out["verdict"]["message"], readings):
        print(f"cinfer: {line}", file=sys.stderr)
    if args.best_anyway:
        print(json.dumps(out))
        return 0
    print(json.dumps(out | {"model": None}))
    return EXIT_UNEXPLAINED


def cmd_infer(args) -> int:
    models = _models_arg(args.models)

    demos = {}

    def run(demo):
        inference = cj.infer(demo, models, config=InferenceConfig(selector=args.selector,
                                                                  force_threshold=args.force_threshold),
                             segmentation=args.segmentation)
        demos[id(inference)] = demo
        return inference

    # Every contact piece rejected and none kept is doubtful too (a sensor-frame wrench
    # read as world fails the moment tally everywhere): the other readings are tried, and
    # one that keeps constraints where this reading kept none is named.
    inference, info, readings = _answer(args, run, lambda i: i.explained and (bool(i.segments) or not i.rejected),
                                        _unkept_share)
    if args.figure:
        _log(f"figure: {plot_inference(demos[id(inference)], inference, args.figure)}")
    out = inference.to_dict() | {"recording": info} | ({"readings": readings} if readings else {})
    print(json.dumps(out))
    _write_exports(args, inference, demos[id(inference)])
    if inference.explained and not (readings and readings.get("explains") and not readings.get("used")):
        return 0
    if inference.explained:  # as stated nothing was kept; another reading keeps constraints
        for line in _unexplained_lines("no constraint kept in this recording (every contact piece was rejected)",
                                       readings):
            print(f"cinfer: {line}", file=sys.stderr)
        return 0 if args.best_anyway else EXIT_UNEXPLAINED
    worst = max((r for r in inference.rejected if r.kind == "unexplained"), key=lambda r: r.end_index - r.start_index)
    for line in _unexplained_lines(f"no candidate explains any contact in this recording ({worst.reason})", readings):
        print(f"cinfer: {line}", file=sys.stderr)
    return 0 if args.best_anyway else EXIT_UNEXPLAINED


def _unkept_share(inference) -> float:
    """The share of the contact pieces' samples not kept as a constraint (rejected for
    any reason): what a better reading of the recording lowers."""
    spans = [(p.start_index, p.end_index) for p in (*inference.segments, *inference.rejected)]
    total = sum(b - a for a, b in spans)
    kept = sum(s.end_index - s.start_index for s in inference.segments)
    return 1.0 - kept / total if total else 0.0


def cmd_topics(args) -> int:
    path = Path(args.bag)
    if not path.exists():
        raise CliError(f"{path}: no such file or directory")
    if not bags.is_bag(path):
        raise CliError(f"{path}: not a ROS bag (.bag, a ROS 2 bag directory) or an MCAP file")
    rows = bags.list_topics(path)
    if not args.all:
        rows = [r for r in rows if r["role"]]
    print(json.dumps(rows))
    return 0


def cmd_generate(args) -> int:
    out = Path(args.out)
    fmt = args.format or {".csv": "csv", ".bag": "ros1", ".mcap": "mcap"}.get(out.suffix)
    if fmt is None:
        raise CliError(f"--out {out}: cannot tell the format from the name; use .csv, .bag or .mcap, or --format")
    if fmt != "csv" and out.exists():
        raise CliError(f"--out {out}: exists already (bags are never overwritten)")
    if args.model == "espresso":
        demo, spans = composite.espresso_task(seed=args.seed)
        truth = {"spans": [{"start_index": s.start_index, "end_index": s.end_index, "kind": s.kind, "model": s.model}
                           for s in spans if s.kind != "free"]}
    else:
        model = _model_name(args.model)
        demo, t = synthetic.generate(model, seed=args.seed, config=synthetic.SyntheticConfig(duration=args.duration))
        truth = {"geometry": {k: np.asarray(v).tolist() for k, v in t.geometry.items()}}
    frame = args.wrench_frame or ("world" if fmt == "csv" else "body")  # the readers' defaults
    written = {"path": str(out)}
    if fmt == "csv" and not args.wrench_out:
        save_csv(demo, out, wrench_frame=frame)
    else:
        wrench = streams.upsample_wrench(demo, args.wrench_rate, frame)
        pose = (demo.time, demo.position, demo.quat)
        if fmt == "csv":
            save_streams_csv(out, args.wrench_out, pose, wrench)
            written["wrench_path"] = str(args.wrench_out)
        elif fmt == "mcap":  # a bare MCAP file: the storage file of a ROS 2 MCAP bag

            with tempfile.TemporaryDirectory() as tmp:
                bag = bags.write_bag(Path(tmp) / "bag", pose, wrench, format="ros2-mcap", pose_type=args.pose_type)
                shutil.move(str(next(bag.glob("*.mcap"))), out)
        else:
            bags.write_bag(out, pose, wrench, format=fmt, pose_type=args.pose_type)
        written |= {"wrench_rate_hz": args.wrench_rate, "wrench_frame": frame}
    print(json.dumps({"model": args.model, **written, "num_samples": len(demo), **truth}))
    return 0


def cmd_warmup(args) -> int:
    """Build and save the programs of select (and fit) for the given recording lengths."""
    if programs.default_cache_root() is None:
        raise CliError("warmup saves programs for later processes, but the persistent cache is off "
                       "(CINFER_CACHE_DIR=off); set CINFER_CACHE_DIR to a directory")
    models = _models_arg(args.models)
    for row in warmup.warmup(args.samples, models, args.commands, on_step=progress.step):
        print(json.dumps(row), flush=True)
    progress.done()
    return 0


def cmd_models(args) -> int:
    rows = []
    for name in list_models():
        m = get_model(name)
        rows.append({"name": name, "dof": m.dof, "equations": m.num_equations, "paper_param_count": m.paper_param_count,
                     "params": {p: list(spec.shape) for p, spec in m.params.items()}})
    print(json.dumps(rows))
    return 0


def cmd_recovery(args) -> int:
    """Generate a synthetic demonstration of every model, fit it both ways, print a table."""

    print(f"{'model':<18} {'method':<10} {'angle err (deg)':>15} {'offset err (mm)':>16} {'time (s)':>9}")
    for i, name in enumerate(cj.list_models()):
        demo, truth = synthetic.generate(name, seed=args.seed + i, config=synthetic.SyntheticConfig(duration=args.duration))
        for method in METHODS:
            t0 = time.perf_counter()
            fit = cj.fit(demo, name, method, restarts=args.restarts)
            dt = time.perf_counter() - t0
            angle, offset = geometry_errors(truth.geometry, fit.geometry)
            print(f"{name:<18} {method:<10} {angle:>15.3f} {offset * 1e3:>16.3f} {dt:>9.2f}", flush=True)
    return 0


def cmd_demo(args) -> int:
    """The main job on a built-in default: a synthetic espresso task, inferred end to end."""

    t0 = time.perf_counter()
    demo, spans = composite.espresso_task(seed=args.seed)
    _log(f"generated a synthetic espresso task: {len(demo)} samples, {demo.duration:.1f} s")
    inference = cj.infer(demo, config=espresso_inference())
    elapsed = time.perf_counter() - t0
    print("ground truth:")
    for s in spans:
        if s.kind != "free":
            print(f"  {demo.time[s.start_index]:6.2f}-{demo.time[s.end_index - 1]:6.2f} s  {s.model or 'loaded carry (no constraint)'}")
    print("inferred:")
    print(f"  {'time (s)':<16} {'model':<18} {'likelihoods':<44} geometry")
    for seg in inference.segments:
        lik = ", ".join(f"{m}={p:.2f}" for m, p in sorted(seg.likelihoods.items(), key=lambda kv: -kv[1])[:3])
        geo = "; ".join(f"{k}=" + np.array2string(np.asarray(v), precision=3, suppress_small=True)
                        for k, v in seg.geometry.items())
        name = seg.model + (f" (tie: {', '.join(seg.selection.tie)})" if seg.selection.tie else "")
        print(f"  {seg.start_time:6.2f}-{seg.end_time:6.2f}    {name:<18} {lik:<44} {geo}")
    for rej in inference.rejected:
        print(f"  {demo.time[rej.start_index]:6.2f}-{demo.time[rej.end_index - 1]:6.2f}    rejected: {rej.reason}")
    print(f"time: {elapsed:.1f} s")
    if args.figure:
        figure = plot_inference(demo, inference, args.figure, title="cinfer demo: synthetic espresso task")
        _log(f"figure: {figure}")
    return 0


def geometry_errors(truth: dict, fitted: dict) -> tuple[float, float]:
    """(worst direction error in degrees, worst point/offset error in metres), sign-agnostic."""

    errs = summarize_errors(truth, fitted)
    return errs["angle_deg"], errs["distance_m"]


# --- the parser ----------------------------------------------------------------------------

def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _samples_arg(text: str) -> tuple[int, ...]:
    """Comma-separated integers (warmup.warmup checks their range)."""
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated sample counts, got {text!r}") from None


def _positive_float(text: str) -> float:
    value = _number(text)
    if not value > 0 or not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _finite_float(text: str) -> float:
    value = _number(text)
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def _common(parser: argparse.ArgumentParser, top: bool) -> None:
    """Options accepted before and after the command (after: they override)."""
    default = None if top else argparse.SUPPRESS
    parser.add_argument("-q", "--quiet", action="store_true", default=False if top else argparse.SUPPRESS,
                        help="no progress or log lines on stderr (warnings and errors still print)")
    parser.add_argument("--models-from", action="append", metavar="FILE.py|MODULE", default=default,
                        help="import a Python file or module that registers models with @cinfer_jax.register_model "
                             "first (repeatable); its models can then be named like built-in ones")


def _input_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("demo", metavar="RECORDING", nargs="+",
                   help="a CSV file (t,px,py,pz,qw,qx,qy,qz,fx,fy,fz,mx,my,mz), a pose CSV (t,px,py,pz,qw,qx,qy,qz) "
                        "with --wrench-csv, a ROS 1 .bag, a ROS 2 bag directory (sqlite3 or MCAP) or an .mcap file; "
                        "several, a directory of them or a quoted glob: one JSON line each, in one process (the "
                        "programs load once)")
    p.add_argument("--wrench-frame", choices=(*WRENCH_FRAMES, AUTO), default=None,
                   help="axes of the recorded wrench: world, or body (the sensor's, as an F/T sensor reports; its "
                        "origin is the pose's body origin), or auto (the default's, and if the result explains the "
                        "data poorly the other where that explains it; reported). Default: world for CSV files "
                        "(one or two), body for bags")
    p.add_argument("--noise", metavar="force=N,moment=NM,...", default=None,
                   help="per-axis noise standard deviations from the data sheets (force N, moment N m, position m, "
                        "orientation rad), used as given; default: estimated (poses: fourth differences; wrench: "
                        "what the fitted constraint leaves unexplained)")
    s = p.add_argument_group("wrench sensor compensation (cinfer_jax.data.sensor)")
    s.add_argument("--sensor-pose", metavar="x,y,z,qw,qx,qy,qz", default=None,
                   help="the F/T sensor's origin and axes in the body frame; the wrench (sensor axes, about the "
                        "sensor origin: use --wrench-frame body) is moved to the body origin, N = N_s + p x F")
    s.add_argument("--bias", choices=("auto", "none"), default="none",
                   help="auto: estimate the sensor's constant bias (and the tool weight unless given) by least "
                        "squares from free-space samples at several orientations; none (default): no bias")
    s.add_argument("--tool-mass", type=float, metavar="KG", default=None,
                   help="mass of the tool below the sensor, whose weight is subtracted (default: 0, or estimated "
                        "with --bias auto)")
    s.add_argument("--tool-com", metavar="x,y,z", default=None,
                   help="the tool's centre of mass in the sensor frame, metres (default: origin, or estimated "
                        "with --bias auto)")
    g = p.add_argument_group("CSV input")
    g.add_argument("--wrench-csv", metavar="WRENCH.csv", default=None,
                   help="wrench on its own clock (t,fx,fy,fz,mx,my,mz); RECORDING is then the pose CSV")
    g.add_argument("--quat-order", choices=(*QUAT_ORDERS, AUTO), default=None,
                   help="quaternion component order: wxyz (default: scalar first, columns read by name), xyzw "
                        "(the four q columns, in file order, are x, y, z, w) or auto (wxyz, and if the result "
                        "explains the data poorly xyzw where that explains it; reported)")
    g.add_argument("--units", choices=UNITS, default="m", help="unit of the positions px, py, pz (default m)")
    g = p.add_argument_group("bag / MCAP input")
    g.add_argument("--pose-topic", metavar="TOPIC", default=None,
                   help="PoseStamped, TransformStamped or tf topic (default: the only one; see 'cinfer topics')")
    g.add_argument("--wrench-topic", metavar="TOPIC", default=None,
                   help="WrenchStamped topic (default: the only one)")
    g.add_argument("--parent-frame", metavar="FRAME", default=None,
                   help="tf/TransformStamped: the world frame (header.frame_id); default: the only one")
    g.add_argument("--child-frame", metavar="FRAME", default=None,
                   help="tf/TransformStamped: the tool frame (child_frame_id); default: the only one")
    g.add_argument("--clock", choices=CLOCKS, default="header",
                   help="time stamps: header (message header stamps, default) or receive (the bag's record times)")
    g = p.add_argument_group("two clocks (bags, --wrench-csv)")
    g.add_argument("--time-offset", type=_finite_float, default=0.0, metavar="SECONDS",
                   help="added to the wrench stamps before alignment (a known sync delay; default 0)")
    g.add_argument("--rate", type=_positive_float, default=None, metavar="HZ",
                   help="resample onto a uniform clock at this rate (poses by slerp) instead of the pose stamps")
    g.add_argument("--gap-factor", type=_positive_float, default=GAP_FACTOR, metavar="K",
                   help=f"a step in time longer than K sample periods is a gap: the recording is split there "
                        f"(default {GAP_FACTOR:g})")


def _export_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--urdf", default=None, metavar="OUT.urdf",
                   help="write the constraint(s) as URDF joints here (children of a 'world' link; docs/exports.md)")
    p.add_argument("--task-frame", dest="task_frame", default=None, metavar="OUT.yaml",
                   help="write the task frame(s) here: origin, axes, which directions are position- or "
                        "force-controlled, reaction force, friction (YAML; docs/exports.md)")


def build_parser() -> argparse.ArgumentParser:
    models = list_models()
    parser = _Parser(prog="cinfer", description="Infer geometric constraints from pose and wrench recordings. "
                     "stdout carries only results (JSON); logs and warnings go to stderr.")
    parser.add_argument("--version", action="version", version=f"cinfer {__version__}")
    _common(parser, top=True)
    common = _Parser(add_help=False)
    _common(common, top=False)
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    p = sub.add_parser("fit", parents=[common], help="fit one constraint model to a recording")
    _input_options(p)
    p.add_argument("--model", required=True, metavar="NAME", help=f"the model: {', '.join(models)}")
    p.add_argument("--method", choices=METHODS, default=_FIT.method.value,
                   help="wrench (kinematic + wrench, the paper's method) or kinematic (default %(default)s)")
    p.add_argument("--restarts", type=_positive_int, default=_FIT.restarts, metavar="N",
                   help="random restarts (default %(default)s)")
    p.add_argument("--irls-iterations", type=_positive_int, default=_FIT.irls_iterations, metavar="N",
                   help="robust reweighting iterations (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the restarts (default 0)")
    p.add_argument("--figure", default=None, metavar="FIG.png",
                   help="write a figure of the fit here (trajectory, constraint, 95%% error cones of its directions)")
    _export_options(p)
    p.set_defaults(func=_each_recording(cmd_fit))

    for name, func, text in [("select", cmd_select, "select the best model for a recording (one segment)"),
                             ("infer", cmd_infer, "segment a recording and infer its constraints")]:
        p = sub.add_parser(name, parents=[common], help=text)
        _input_options(p)
        p.add_argument("--models", default=None, metavar="A,B,...",
                       help=f"comma-separated candidate models, of: {', '.join(models)} (default: "
                            f"{', '.join(default_candidates())})")
        p.add_argument("--selector", default=_INFER.selector, choices=SELECTORS,
                       help="bic (robust BIC on kinematic + wrench residuals, default; bic_kinematic for a "
                            "pose-only recording), bic_kinematic (poses only), combined (the paper's kinematic + "
                            "wrench tallies), kinematic or penalized")
        p.add_argument("--best-anyway", action="store_true",
                       help=f"when no candidate explains the recording, still answer with the best (exit 0; "
                            f"otherwise the JSON's model is null and the exit status {EXIT_UNEXPLAINED})")
        if name != "select":
            p.add_argument("--figure", default=None, metavar="FIG.png", help="write a figure of the inference here")
            _export_options(p)
            p.add_argument("--segmentation", default=_INFER.segmentation, choices=SEGMENTATIONS,
                           help="force (cut only where the force drops, the paper's) or changepoint "
                                "(force runs also cut where the constraint changes); default %(default)s")
            p.add_argument("--force-threshold", type=_positive_float, default=_INFER.force_threshold, metavar="N",
                           help="contact where the smoothed force norm exceeds this many newtons (default: twice "
                                "the noise the force's own second differences suggest; give one above your "
                                "sensor's noise when the contact force varies from sample to sample)")
        p.set_defaults(func=_each_recording(func))

    p = sub.add_parser("topics", parents=[common], help="list the pose and wrench topics of a bag or MCAP file (JSON)")
    p.add_argument("bag", metavar="BAG", help="a ROS 1 .bag, a ROS 2 bag directory or an .mcap file")
    p.add_argument("--all", action="store_true", help="list every topic, not only pose and wrench candidates")
    p.set_defaults(func=cmd_topics)

    targets = [*models, "espresso"]
    p = sub.add_parser("generate", parents=[common], help=f"write a synthetic recording: {', '.join(targets)}",
                       description="Write a synthetic recording with ground truth (printed as JSON). NAME is a model "
                                   f"({', '.join(models)}) or espresso (a composite task: slide a cup, pull a drawer, "
                                   "carry a pod, close a lever). Bags (.bag, .mcap, ROS 2 directories) and --wrench-out "
                                   "get a second clock: the wrench at --wrench-rate Hz in sensor axes.")
    p.add_argument("--model", required=True, metavar="NAME", help=f"what to generate: {', '.join(targets)}")
    p.add_argument("--out", required=True, metavar="PATH",
                   help="output: .csv (one clock), .bag (ROS 1), .mcap (MCAP file), or a directory with --format")
    p.add_argument("--format", choices=GENERATE_FORMATS, default=None,
                   help="output format (default: from the --out suffix); ros2-mcap / ros2-sqlite3 write a ROS 2 "
                        "bag directory")
    p.add_argument("--wrench-out", metavar="WRENCH.csv", default=None,
                   help="CSV only: write the wrench to this second file on its own clock (--out gets the poses)")
    p.add_argument("--wrench-rate", type=_positive_float, default=1000.0, metavar="HZ",
                   help="rate of the wrench stream in bags and --wrench-out (default 1000)")
    p.add_argument("--pose-type", choices=POSE_TYPES, default="PoseStamped",
                   help="message type of the pose stream in bags (default PoseStamped)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--duration", type=_positive_float, default=10.0, metavar="SECONDS",
                   help="length of a model's recording (default 10; espresso has its own)")
    p.add_argument("--wrench-frame", choices=WRENCH_FRAMES, default=None,
                   help="axes of the written wrench (default: world for CSV, body for bags, as the readers assume)")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("demo", parents=[common], help="built-in default: a synthetic espresso task, inferred end to end")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--figure", default="cinfer_demo.png", metavar="FIG.png",
                   help="figure path (default cinfer_demo.png; empty: none); printed on stderr")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("recovery", parents=[common], help="synthetic demonstrations of every model, fitted both ways")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--duration", type=_positive_float, default=10.0, metavar="SECONDS",
                   help="length of each recording (default 10)")
    p.add_argument("--restarts", type=_positive_int, default=_FIT.restarts, metavar="N",
                   help="random restarts (default %(default)s)")
    p.set_defaults(func=cmd_recovery)

    p = sub.add_parser("warmup", parents=[common], help="build and save the programs select/fit run, before the first "
                       "recording (a later command of that length only loads them)",
                       description="Compile the programs that select (and fit) run on recordings of the given lengths "
                                   "and save them in the persistent cache ($CINFER_CACHE_DIR, default "
                                   "~/.cache/cinfer_jax), so a later command on a recording padded to the same length "
                                   "loads them instead of compiling. Prints one JSON line per command and length.")
    p.add_argument("--samples", type=_samples_arg, default=warmup.DEFAULT_SAMPLES, metavar="N,N,...",
                   help="recording lengths in samples; each warms its padding bucket (default "
                        f"{','.join(map(str, warmup.DEFAULT_SAMPLES))}: 5, 10 and 20 s at 120 Hz)")
    p.add_argument("--models", default=None, metavar="A,B,...",
                   help=f"candidates of select and models of fit (default: {', '.join(default_candidates())})")
    p.add_argument("--commands", type=lambda text: tuple(v.strip() for v in text.split(",") if v.strip()),
                   default=("select",), metavar="select,fit",
                   help="which commands' programs to build (default select)")
    p.set_defaults(func=cmd_warmup)

    p = sub.add_parser("models", parents=[common], help="list the registered models (JSON)")
    p.set_defaults(func=cmd_models)
    return parser


def _prescan_models_from(argv: list[str]) -> list[str]:
    """``--models-from`` values, imported before the parser is built (its help lists them)."""
    found = []
    for i, arg in enumerate(argv):
        if arg == "--models-from" and i + 1 < len(argv):
            found.append(argv[i + 1])
        elif arg.startswith("--models-from="):
            found.append(arg.split("=", 1)[1])
    return found


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    old_showwarning = warnings.showwarning
    warnings.showwarning = _warn_line
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", UserWarning)
            warnings.showwarning = _warn_line
            for spec in _prescan_models_from(argv):
                import_models(spec)
            parser = build_parser()
            try:
                args = parser.parse_args(argv)
            except SystemExit as exc:  # --help, --version
                return int(exc.code or 0)
            if args.command is None:
                raise CliError("missing command; try 'cinfer --help' (commands: fit, select, infer, topics, generate, "
                               "demo, recovery, warmup, models)")
            _state["quiet"] = bool(args.quiet)
            progress.quiet(bool(args.quiet))
            setup_compilation_cache()
            return args.func(args)
    except CliError as exc:
        print(f"cinfer: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # stdout's reader left (``| head``): stop quietly, as a tool killed by SIGPIPE
        _drop_stdout()
        return SIGPIPE_EXIT
    except (ValueError, OSError) as exc:  # DemonstrationError, FitError, UnknownModelError; unreadable files
        text = " ".join(str(exc).split()) if not isinstance(exc, OSError) or not exc.filename else \
            f"{exc.filename}: {exc.strerror or exc}"
        print(f"cinfer: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        warnings.showwarning = old_showwarning


SIGPIPE_EXIT = 141  # 128 + SIGPIPE: the status a shell reports for a writer whose reader left


def _drop_stdout() -> None:
    """Point stdout at /dev/null, so flushing what is still buffered cannot fail again."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real file descriptor (a test's captured stdout)
        pass


def run() -> None:
    """The ``cinfer`` command: :func:`main`, then exit without tearing the interpreter
    down.  Freeing the compiled programs' executables at exit took a noticeable share of
    a warm ``select`` (figures: benchmarks/README.md, cinfer_jax.cli), and nothing is
    left to write by then (program caches and output files are written and closed
    before :func:`main` returns)."""
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except BrokenPipeError:  # stdout closed by its reader (``| head``): nothing to flush to
        code = code or SIGPIPE_EXIT
    except ValueError:  # stdout already closed
        pass
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()

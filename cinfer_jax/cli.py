"""``cinfer``: the command line.

    cinfer fit DEMO.csv --model NAME [--method wrench|kinematic] [--restarts N] [--wrench-frame world|body]
    cinfer select DEMO.csv [--models a,b] [--selector combined|kinematic|penalized]
    cinfer infer DEMO.csv [--models a,b] [--figure FIG.png]
    cinfer generate --model NAME --out DEMO.csv [--seed S] [--duration T]   (NAME may be "espresso")
    cinfer demo [--seed S] [--figure FIG.png]
    cinfer recovery
    cinfer models

stdout carries only the result (JSON for ``fit``, ``models``; a table for ``demo``); logs
and warnings go to stderr.  Bad input is one line on stderr and exit status 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import os
import sys
import time


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        raise CliError(message)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def setup_compilation_cache() -> None:
    """Persistent program caches (on by default; CINFER_CACHE_DIR=off disables them):
    XLA executables and traced programs under ``~/.cache/cinfer_jax`` (see
    :mod:`cinfer_jax.programs`)."""
    from cinfer_jax import programs  # noqa: PLC0415

    if programs.default_cache_root() is not None and programs.enable_persistent_cache() is None:
        _log(f"warning: cannot use the program cache at {programs.default_cache_root()}")


def _model_name(name: str) -> str:
    """Validate the name up front (before reading files); UnknownModelError is one line."""
    from cinfer_jax.models import get_model  # noqa: PLC0415

    return get_model(name).name


def cmd_fit(args) -> int:
    import cinfer_jax as cj  # noqa: PLC0415

    model = _model_name(args.model)
    demo = cj.load_csv(args.demo, wrench_frame=args.wrench_frame)
    t0 = time.perf_counter()
    result = cj.fit(demo, model, args.method, restarts=args.restarts, irls_iterations=args.irls_iterations,
                    seed=args.seed)
    _log(f"fitted {model} ({args.method}) to {len(demo)} samples in {time.perf_counter() - t0:.2f} s")
    out = result.to_dict()
    print(json.dumps({k: out[k] for k in ("model", "method", "objective", "params", "geometry")} |
                     {"status": out["status"], "num_samples": out["num_samples"]}))
    return 0


def cmd_generate(args) -> int:
    from cinfer_jax import composite, save_csv, synthetic  # noqa: PLC0415

    if args.model == "espresso":
        demo, spans = composite.espresso_task(seed=args.seed)
        truth = {"spans": [{"start_index": s.start_index, "end_index": s.end_index, "kind": s.kind, "model": s.model}
                           for s in spans if s.kind != "free"]}
    else:
        model = _model_name(args.model)
        demo, t = synthetic.generate(model, seed=args.seed, config=synthetic.SyntheticConfig(duration=args.duration))
        truth = {"geometry": {k: v.tolist() for k, v in t.geometry.items()}}
    save_csv(demo, args.out, wrench_frame=args.wrench_frame)
    print(json.dumps({"model": args.model, "path": str(args.out), "num_samples": len(demo), **truth}))
    return 0


def cmd_models(args) -> int:
    from cinfer_jax.models import get_model, list_models  # noqa: PLC0415

    rows = []
    for name in list_models():
        m = get_model(name)
        rows.append({"name": name, "dof": m.dof, "equations": m.num_equations, "paper_param_count": m.paper_param_count,
                     "params": {p: list(spec.shape) for p, spec in m.params.items()}})
    print(json.dumps(rows))
    return 0


def cmd_recovery(args) -> int:
    """Generate a synthetic demonstration of every model, fit it both ways, print a table."""
    import cinfer_jax as cj  # noqa: PLC0415
    from cinfer_jax import synthetic  # noqa: PLC0415

    print(f"{'model':<18} {'method':<10} {'angle err (deg)':>15} {'offset err (mm)':>16} {'time (s)':>9}")
    for i, name in enumerate(cj.list_models()):
        demo, truth = synthetic.generate(name, seed=args.seed + i, config=synthetic.SyntheticConfig(duration=args.duration))
        for method in ("wrench", "kinematic"):
            t0 = time.perf_counter()
            fit = cj.fit(demo, name, method, restarts=args.restarts)
            dt = time.perf_counter() - t0
            angle, offset = geometry_errors(truth.geometry, fit.geometry)
            print(f"{name:<18} {method:<10} {angle:>15.3f} {offset * 1e3:>16.3f} {dt:>9.2f}", flush=True)
    return 0


def _models_arg(text):
    if text is None:
        return None
    from cinfer_jax.models import get_model  # noqa: PLC0415

    return tuple(get_model(m.strip()).name for m in text.split(",") if m.strip())


def cmd_select(args) -> int:
    import cinfer_jax as cj  # noqa: PLC0415

    models = _models_arg(args.models)
    demo = cj.load_csv(args.demo, wrench_frame=args.wrench_frame)
    sel = cj.select(demo, models, selector=args.selector)
    print(json.dumps(sel.to_dict()))
    return 0


def _espresso_config():
    from cinfer_jax import composite, segmentation, selection  # noqa: PLC0415

    return segmentation.InferenceConfig(selection=selection.SelectionConfig(
        models=composite.ESPRESSO_MODELS, methods=composite.ESPRESSO_METHODS))


def cmd_infer(args) -> int:
    import cinfer_jax as cj  # noqa: PLC0415

    models = _models_arg(args.models)
    demo = cj.load_csv(args.demo, wrench_frame=args.wrench_frame)
    inference = cj.infer(demo, models)
    if args.figure:
        from cinfer_jax.plotting import plot_inference  # noqa: PLC0415

        _log(f"figure: {plot_inference(demo, inference, args.figure)}")
    print(json.dumps(inference.to_dict()))
    return 0


def cmd_demo(args) -> int:
    """The main job on a built-in default: a synthetic espresso task, inferred end to end."""
    import cinfer_jax as cj  # noqa: PLC0415
    from cinfer_jax import composite  # noqa: PLC0415
    from cinfer_jax.plotting import plot_inference  # noqa: PLC0415

    t0 = time.perf_counter()
    demo, spans = composite.espresso_task(seed=args.seed)
    _log(f"generated a synthetic espresso task: {len(demo)} samples, {demo.duration:.1f} s")
    inference = cj.infer(demo, config=_espresso_config())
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
        print(f"  {seg.start_time:6.2f}-{seg.end_time:6.2f}    {seg.model:<18} {lik:<44} {geo}")
    for rej in inference.rejected:
        print(f"  {demo.time[rej.start_index]:6.2f}-{demo.time[rej.end_index - 1]:6.2f}    rejected: {rej.reason}")
    figure = plot_inference(demo, inference, args.figure, title="cinfer demo: synthetic espresso task")
    print(f"figure: {figure}")
    print(f"time: {elapsed:.1f} s")
    return 0


def geometry_errors(truth: dict, fitted: dict) -> tuple[float, float]:
    """(worst direction error in degrees, worst point/offset error in metres), sign-agnostic."""
    from cinfer_jax.evaluation import summarize_errors  # noqa: PLC0415

    errs = summarize_errors(truth, fitted)
    return errs["angle_deg"], errs["distance_m"]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="cinfer", description="Infer geometric constraints from pose and wrench recordings.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    p = sub.add_parser("fit", help="fit one constraint model to a recording")
    p.add_argument("demo", help="CSV recording (t,px,py,pz,qw,qx,qy,qz,fx,fy,fz,mx,my,mz)")
    p.add_argument("--model", required=True)
    p.add_argument("--method", default="wrench")
    p.add_argument("--restarts", type=int, default=8)
    p.add_argument("--irls-iterations", type=int, default=10)
    p.add_argument("--wrench-frame", default="world")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_fit)
    p = sub.add_parser("generate", help="write a synthetic recording of a model")
    p.add_argument("--model", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--wrench-frame", default="world")
    p.set_defaults(func=cmd_generate)
    for name, func, text in [("select", cmd_select, "select the best model for a recording (one segment)"),
                             ("infer", cmd_infer, "segment a recording and infer its constraints")]:
        p = sub.add_parser(name, help=text)
        p.add_argument("demo")
        p.add_argument("--models", default=None, help="comma-separated candidate models (default: all)")
        p.add_argument("--wrench-frame", default="world")
        if name == "select":
            p.add_argument("--selector", default="combined", choices=["combined", "kinematic", "penalized"])
        else:
            p.add_argument("--figure", default=None, help="write a figure of the inference here (PNG)")
        p.set_defaults(func=func)
    p = sub.add_parser("demo", help="built-in default: a synthetic espresso task, inferred end to end")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure", default="cinfer_demo.png")
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("recovery", help="synthetic demonstrations of every model, fitted both ways")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--restarts", type=int, default=8)
    p.set_defaults(func=cmd_recovery)
    p = sub.add_parser("models", help="list the registered models")
    p.set_defaults(func=cmd_models)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            raise CliError("missing command; try 'cinfer --help' (commands: fit, select, infer, generate, demo, recovery, models)")
        if getattr(args, "method", "wrench") not in ("wrench", "kinematic"):
            raise CliError(f"unknown method {args.method!r}; expected wrench or kinematic")
        if getattr(args, "wrench_frame", "world") not in ("world", "body"):
            raise CliError(f"unknown wrench frame {args.wrench_frame!r}; expected world or body")
        if getattr(args, "restarts", 1) < 1:
            raise CliError("--restarts must be at least 1")
        setup_compilation_cache()
        return args.func(args)
    except CliError as exc:
        print(f"cinfer: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # DemonstrationError, FitError, UnknownModelError
        print(f"cinfer: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

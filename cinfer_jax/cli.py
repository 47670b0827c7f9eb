"""``cinfer``: the command line.

    cinfer fit DEMO.csv --model NAME [--method wrench|kinematic] [--restarts N] [--wrench-frame world|body]
    cinfer generate --model NAME --out DEMO.csv [--seed S] [--duration T]
    cinfer demo [--seed S]
    cinfer models

stdout carries only the result (JSON for ``fit``, ``models``; a table for ``demo``); logs
and warnings go to stderr.  Bad input is one line on stderr and exit status 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import json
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


def _setup_jax() -> None:
    """Persistent compilation cache (on by default; CINFER_CACHE_DIR=off disables it)."""
    cache = os.environ.get("CINFER_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "cinfer_jax", "xla"))
    import jax  # noqa: PLC0415

    if cache.lower() not in ("", "off", "0", "none"):
        try:
            os.makedirs(cache, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        except OSError:
            _log(f"warning: cannot use compilation cache at {cache}")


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
    from cinfer_jax import save_csv, synthetic  # noqa: PLC0415

    model = _model_name(args.model)
    demo, truth = synthetic.generate(model, seed=args.seed, config=synthetic.SyntheticConfig(duration=args.duration))
    save_csv(demo, args.out, wrench_frame=args.wrench_frame)
    print(json.dumps({"model": model, "path": str(args.out), "num_samples": len(demo),
                      "geometry": {k: v.tolist() for k, v in truth.geometry.items()}}))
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


def cmd_demo(args) -> int:
    """Generate a synthetic demonstration of every model, fit it both ways, print a table."""
    import numpy as np  # noqa: PLC0415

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
    p = sub.add_parser("demo", help="built-in default: synthetic demonstrations of every model, fitted")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--restarts", type=int, default=8)
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("models", help="list the registered models")
    p.set_defaults(func=cmd_models)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            raise CliError("missing command; try 'cinfer fit --help' (commands: fit, generate, demo, models)")
        if getattr(args, "method", "wrench") not in ("wrench", "kinematic"):
            raise CliError(f"unknown method {args.method!r}; expected wrench or kinematic")
        if getattr(args, "wrench_frame", "world") not in ("world", "body"):
            raise CliError(f"unknown wrench frame {args.wrench_frame!r}; expected world or body")
        if getattr(args, "restarts", 1) < 1:
            raise CliError("--restarts must be at least 1")
        _setup_jax()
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

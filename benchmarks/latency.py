"""Latency: where a command's time goes (trace, lower, compile, run) and the CLI end to end.

    python benchmarks/latency.py [--quick]

1. In process, per model (10 s synthetic recording at 120 Hz, default ``FitConfig``): the
   fitting program and the metrics program split into trace / lower / XLA compile /
   first run / warm run, with an empty persistent cache (XLA compilation is real).
   The arithmetic of one Levenberg-Marquardt step per lane and sample (XLA's own
   ``cost_analysis`` flop count of the compiled step) against its measured time.
2. The CLI as fresh processes (``cinfer fit`` planar, ``cinfer select`` all eight models,
   ``cinfer infer`` of the espresso composite): cold (empty caches in a temp dir) and
   warm (the median of the next three runs with the same cache); the same for a Python
   script calling ``cj.fit`` and ``cj.select`` (``python -c``).  Per command, what its
   cache holds afterwards: executables, their bytes and the seconds to load them one
   after another (:func:`cache_contents`).

Writes ``benchmarks/results/latency.json``; the last line printed is
``RESULT fit_warm_s=.. select_warm_s=.. select_cold_s=.. infer_warm_s=.. trace_s=.. api_fit_vs_cli=..
api_select_vs_cli=..`` (``trace_s``: the planar fitting program's trace + lower time in process;
``api_*_vs_cli``: a script's ``cj.fit`` / ``cj.select`` in a second process, the
persistent cache on by default, over the warm CLI's time).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import cinfer_jax as cj
from cinfer_jax.synthetic import composite
from cinfer_jax import fitting
from cinfer_jax.fitting.api import seed_key
from cinfer_jax.fitting.assembly import fit_lanes
from cinfer_jax.fitting.results import chosen_restarts, summaries, summary_static
from cinfer_jax.fitting.starts import starts_lanes
from cinfer_jax.data.batch import batch_from_demo
from cinfer_jax.inference import metrics
from cinfer_jax.fitting import objectives
from cinfer_jax.jit import programs
from cinfer_jax.fitting import solvers
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.data.batch import stack_batches
from jax.flatten_util import ravel_pytree

HERE = Path(__file__).parent


def split_program(fn, *args, one_shot=None):
    """Trace, lower, compile and run ``jit(fn)`` (``one_shot``: the package function
    whose compiler options apply, see ``programs.one_shot``)."""
    jitted = jax.jit(fn)
    t0 = time.perf_counter()
    traced = jitted.trace(*args)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile(compiler_options=programs.compiler_options(one_shot))
    t3 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    t4 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    t5 = time.perf_counter()
    return {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2, "first_run_s": t4 - t3, "run_s": t5 - t4,
            **program_size(jitted, args, lowered, compiled, programs.compiler_options(one_shot))}


def program_size(jitted, args, lowered, compiled, options) -> dict:
    """How big a program is: StableHLO operations as lowered, HLO instructions and fusions
    (XLA:CPU kernels) after optimisation, and the bytes of its serialized executable
    (what a warm process reads and loads, ~0.1 s per MB here: figures,
    benchmarks/README.md, cinfer_jax.jit.programs).

    The bytes are those of the program as the persistent cache holds it, compiled from its
    ``jax.export`` form (one more compilation, not timed): XLA:CPU cannot serialize the
    directly jitted fitting programs ("`LessThan` is not serializable", their sorts'
    comparator), while the exported ones, which every process with the cache on runs,
    serialize."""
    hlo = compiled.as_text()
    client = jax.devices()[0].client
    try:
        blob = client.serialize_executable(compiled.runtime_executable())
    except Exception:  # noqa: BLE001
        exported = jax.jit(jax.export.export(jitted)(*args).call).lower(*args).compile(compiler_options=options)
        blob = client.serialize_executable(exported.runtime_executable())
    return {"stablehlo_ops": len(re.findall(r"= stablehlo\.|^\s*stablehlo\.", lowered.as_text(), re.M)),
            "hlo_instructions": len(re.findall(r"^\s+(?:ROOT )?%\S+ = ", hlo, re.M)),
            "fusions": len(re.findall(r" fusion\(", hlo)),
            "executable_mb": None if blob is None else len(blob) / 1e6}


def lm_step_arithmetic(model, demo, method="wrench"):
    """Flops of one LM step of one lane over all samples (XLA cost analysis), its time,
    and the achieved rate."""
    batch = batch_from_demo(demo)
    flat, unravel = ravel_pytree(model.constrain(model.zeros()))
    scales = objectives.ObjectiveScales()

    def res(x, b, w):
        return objectives.residuals(unravel(x), b, w, model, objectives.Method(method), scales)

    solver = solvers.LevenbergMarquardt()
    weights = batch.mask / batch.mask.sum()
    x = flat + 0.1
    state = solver.init(res, x, batch, weights)
    step = jax.jit(lambda s, b, w: solver.step(res, s, b, w)).lower(state, batch, weights).compile()
    cost = step.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    flops = float(cost.get("flops", float("nan")))
    jax.block_until_ready(step(state, batch, weights))
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        out = step(state, batch, weights)
    jax.block_until_ready(out)
    seconds = (time.perf_counter() - t0) / reps
    n = int(batch.mask.shape[0])
    return {"padded_samples": n, "flops_per_step": flops, "flops_per_sample": flops / n, "step_s": seconds,
            "us_per_sample": 1e6 * seconds / n, "gflops_per_s": flops / seconds / 1e9}


def in_process(models):
    rows = []
    for name in models:
        model = cj.get_model(name)
        demo, _ = synthetic.generate(name, seed=0)
        config = fitting.FitConfig()
        batch = stack_batches([demo])
        keys = seed_key(0)[None]
        # The three programs of a fit (guesses, the IRLS loop, the chosen fit's summary),
        # then the metrics program that scores it.
        starts_fn = functools.partial(starts_lanes, model, config.restarts, config.method.uses_wrench)
        starts = split_program(starts_fn, keys, batch, one_shot=starts_lanes)
        guesses = jax.jit(starts_fn)(keys, batch)
        fit = split_program(functools.partial(fit_lanes, model, config), guesses, batch)
        chosen = chosen_restarts(fitting.run_many(model, config, keys, batch), np.zeros(1, int))
        summary = split_program(functools.partial(summaries, model, *summary_static(config)),
                                chosen.params, batch, chosen.weights, one_shot=summaries)
        alpha = chosen.params
        met = split_program(functools.partial(metrics._constrained_metrics, model, metrics.MetricConfig()), alpha, batch,
                            one_shot=metrics._constrained_metrics)
        arith = lm_step_arithmetic(model, demo)
        rows.append({"model": name, "starts": starts, "fit": fit, "summary": summary, "metrics": met, "lm_step": arith})
        print(f"{name:18s} starts: compile {starts['compile_s']:.2f} | fit: trace {fit['trace_s']:.2f} lower "
              f"{fit['lower_s']:.2f} compile {fit['compile_s']:.2f} run {fit['run_s']:.3f} s | summary: trace "
              f"{summary['trace_s']:.2f} compile {summary['compile_s']:.2f} run {summary['run_s']:.3f} s | "
              f"metrics: trace {met['trace_s']:.2f} compile {met['compile_s']:.2f} "
              f"run {met['run_s']:.3f} s | LM step {arith['us_per_sample']:.2f} us/sample, "
              f"{arith['flops_per_sample']:.0f} flop/sample, {arith['gflops_per_s']:.2f} GFLOP/s", flush=True)
    return rows


WARM_RUNS = 3


API_SCRIPTS = {  # a researcher's script: the Python API with its defaults (the persistent cache on)
    "api_fit": "import cinfer_jax as cj; cj.fit(cj.load_csv('planar.csv'), 'planar')",
    "api_select": "import cinfer_jax as cj; cj.select(cj.load_csv('planar.csv'))",
}


def cli(args, cache, cwd):
    env = dict(os.environ, CINFER_CACHE_DIR=str(cache), CINFER_QUIET="1")
    t0 = time.perf_counter()
    command = [sys.executable, "-c", API_SCRIPTS[args[0]]] if args[0] in API_SCRIPTS else \
        [sys.executable, "-m", "cinfer_jax.cli", *args]
    proc = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"cinfer {' '.join(args)} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return elapsed


def cache_contents(cache: Path) -> dict:
    """What a command left in its cache: XLA executables (count, bytes compressed on
    disk and serialized, and the seconds to deserialize them all one after another in
    this process: what a warm process pays to load them) and the traced programs saved
    with ``jax.export``."""
    from jax._src import compilation_cache, compiler  # noqa: PLC0415  (private: a benchmark's look inside)
    from jax._src.lib import xla_client  # noqa: PLC0415

    backend = jax.devices()[0].client
    devices = xla_client.DeviceList(tuple(backend.devices()[:1]))
    options = compiler.get_compile_options(num_replicas=1, num_partitions=1)
    entries = sorted((cache / "xla").glob("*-cache"))
    raw, load_s = 0, 0.0
    for path in entries:
        data = path.read_bytes()
        serialized, _ = compilation_cache.extract_executable_and_time(compilation_cache.decompress_executable(data))
        raw += len(serialized)
        t0 = time.perf_counter()
        backend.deserialize_executable(serialized, devices, options)
        load_s += time.perf_counter() - t0
    exported = list((cache / "programs").glob("*.jaxexport"))
    return {"executables": len(entries), "compressed_bytes": sum(p.stat().st_size for p in entries),
            "executable_bytes": raw, "serial_load_s": load_s, "exported_programs": len(exported),
            "exported_bytes": sum(p.stat().st_size for p in exported)}


def end_to_end(tmp: Path):
    demo, _ = synthetic.generate("planar", seed=0)
    cj.save_csv(demo, tmp / "planar.csv")
    task, _ = composite.espresso_task(seed=0)
    cj.save_csv(task, tmp / "espresso.csv")
    models = ",".join(composite.ESPRESSO_MODELS)
    commands = {"fit": ["fit", "planar.csv", "--model", "planar"],
                "select": ["select", "planar.csv"],
                "infer": ["infer", "espresso.csv", "--models", models],
                "api_fit": ["api_fit"], "api_select": ["api_select"]}
    out = {}
    for key, args in commands.items():
        cache = tmp / f"cache_{key}"
        cold = cli(args, cache, tmp)
        warm_runs = [cli(args, cache, tmp) for _ in range(WARM_RUNS)]
        warm = float(np.median(warm_runs))  # one run varies by ~1 s on a shared 2-core machine
        command = f"python -c \"{API_SCRIPTS[key]}\"" if key in API_SCRIPTS else "cinfer " + " ".join(args)
        out[key] = {"command": command, "cold_s": cold, "warm_s": warm, "warm_runs_s": warm_runs,
                    "cache": cache_contents(cache)}
        c = out[key]["cache"]
        print(f"{key:10s} cold {cold:6.1f} s  warm {warm:5.1f} s  {c['executables']} executables, "
              f"{c['executable_bytes'] / 1e6:.1f} MB, loaded one by one in {c['serial_load_s']:.2f} s", flush=True)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="in-process splits for planar only")
    args = parser.parse_args()
    programs.disable_persistent_cache(xla=True)  # in process: compile times are real, not loads from disk
    models = ("planar",) if args.quick else tuple(cj.list_models()[:8])
    report = {"date": time.strftime("%Y-%m-%d"), "machine": platform.processor() or platform.machine(),
              "cpus": os.cpu_count(),
              "devices": str(jax.devices()), "jax": jax.__version__}
    report["in_process"] = in_process(models)
    with tempfile.TemporaryDirectory() as tmp:
        report["cli"] = end_to_end(Path(tmp))
    planar = next(r for r in report["in_process"] if r["model"] == "planar")
    report["summary"] = {"fit_warm_s": report["cli"]["fit"]["warm_s"], "select_warm_s": report["cli"]["select"]["warm_s"],
                         "select_cold_s": report["cli"]["select"]["cold_s"],
                         "infer_warm_s": report["cli"]["infer"]["warm_s"],
                         "trace_s": planar["fit"]["trace_s"] + planar["fit"]["lower_s"],
                         # A script's second process against the warm CLI (issue 30: within 1.5x).
                         "api_fit_vs_cli": report["cli"]["api_fit"]["warm_s"] / report["cli"]["fit"]["warm_s"],
                         "api_select_vs_cli": report["cli"]["api_select"]["warm_s"] / report["cli"]["select"]["warm_s"]}
    path = HERE / "results" / ("latency_quick.json" if args.quick else "latency.json")
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(report, indent=2))
    s = report["summary"]
    print(f"RESULT fit_warm_s={s['fit_warm_s']:.2f} select_warm_s={s['select_warm_s']:.2f} "
          f"select_cold_s={s['select_cold_s']:.1f} infer_warm_s={s['infer_warm_s']:.2f} trace_s={s['trace_s']:.2f} "
          f"api_fit_vs_cli={s['api_fit_vs_cli']:.2f} api_select_vs_cli={s['api_select_vs_cli']:.2f}")


if __name__ == "__main__":
    main()

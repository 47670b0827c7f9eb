"""Fitting speed: scipy baselines, a loop of jitted single fits, and the batched path.

    python benchmarks/fitting_speed.py [--quick]

Workload (the fit-vs-samples sweep at reduced size): for each model in
point_on_plane, planar_relaxed, prismatic (1 DOF) and each N in {12, 60, 240}, 16 random
contiguous windows of a synthetic 10 s recording, 8 initial guesses each (restart 0
data-driven, the rest random), the wrench method, IRLS with the default FitConfig
(10 iterations).  One "fit" below is one IRLS run from one initial guess.

(a) scipy.optimize.minimize(method="BFGS") on the NumPy objective of
    benchmarks/numpy_objective.py, finite-difference gradients, a Python loop over fits
    (a subset of the fits is timed: see ``scipy_subset``);
(b) the same with exact gradients from a jitted JAX ``value_and_grad``;
(c) our jitted single fit (``single_program``) in a Python loop over all fits;
(d) our batched path (``fitting.run_many``): windows x restarts in one jitted call per
    (model, N).
All four start from the same initial guesses and run the same IRLS (reweighting
``w = 1 / (1 + E)`` between solves).  Accuracy: the best restart's geometry of (a),
(b) and (d) on the subset windows is compared pairwise and against the truth.

Writes benchmarks/results/fitting_speed[_quick].json; the last line printed is
``RESULT speedup_vs_scipy_fd=<a/d> speedup_vs_scipy_jaxgrad=<b/d> batched_vs_loop=<c/d> compile_s=<s>``.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import platform
import resource
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
from jax.flatten_util import ravel_pytree

import cinfer_jax as cj
from cinfer_jax import fitting
from cinfer_jax.fitting.assembly import fit_many_program, single_program
from cinfer_jax.fitting.starts import initial_guesses, starts_lanes
from cinfer_jax.data.batch import data_stats, stack_batches
from cinfer_jax.fitting import objectives
from cinfer_jax.jit import programs
from cinfer_jax.synthetic import generator as synthetic
from cinfer_jax.inference.evaluation import summarize_errors

HERE = Path(__file__).parent
_spec = importlib.util.spec_from_file_location("numpy_objective", HERE / "numpy_objective.py")
numpy_objective = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(numpy_objective)

MODELS = ("point_on_plane", "planar_relaxed", "prismatic")
SAMPLE_COUNTS = (12, 60, 240)


def windows(demo, n, count, rng):
    starts = rng.integers(0, len(demo) - n + 1, count)
    return [demo[int(s):int(s) + n] for s in starts]


def lane(tree, *idx):
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def numpy_batch(batch):
    return {k: np.asarray(v) for k, v in batch._asdict().items()}


def scipy_irls(value, grad, errors, x0, mask, iterations):
    """Algorithm 1 around scipy BFGS, as a researcher would write it."""
    x, weights, best = np.asarray(x0, float), mask.copy(), np.inf
    for _ in range(iterations):
        weights = weights / weights.sum()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "precision loss" notes of FD BFGS
            res = scipy.optimize.minimize(value, x, args=(weights,), jac=grad, method="BFGS")
        x, best = res.x, res.fun
        weights = mask / (1.0 + np.maximum(errors(x), 0.0))
    return x, best


def numpy_fns(name, batch_np, n_real):
    def value(x, w):
        return numpy_objective.objective(name, x, batch_np, w, "wrench")

    def errors(x):
        alpha = numpy_objective.constrain(name, numpy_objective.unflatten(name, x))
        kin, wre = numpy_objective.sample_errors(name, alpha, batch_np, "wrench")
        return kin / 1e-3**2 + wre / 0.3**2

    return value, None, errors


@functools.lru_cache(maxsize=None)
def jax_programs(name):
    """Jitted value-and-gradient and per-sample errors of one model's objective; data
    are arguments, so one compiled program serves every window of a padded size."""
    model = cj.get_model(name)
    _, unravel = ravel_pytree(model.zeros())
    scales = objectives.ObjectiveScales()
    value_and_grad = jax.jit(lambda x, b, w: jax.value_and_grad(
        lambda y: objectives.objective(unravel(y), b, w, model, "wrench", scales))(x))
    errors = jax.jit(lambda x, b: objectives.combined_errors(model, "wrench", model.constrain(unravel(x)), b, scales))
    return value_and_grad, errors


def jax_fns(name, batch):
    """scipy callbacks around :func:`jax_programs` for one window."""
    value_and_grad, errors_jit = jax_programs(name)
    cache = {}

    def value(x, w):
        v, g = value_and_grad(jnp.asarray(x), batch, jnp.asarray(w))
        cache["g"] = np.asarray(g)
        return float(v)

    def grad(x, w):  # scipy asks for the gradient right after the value at the same x
        return cache["g"]

    def errors(x):
        return np.asarray(errors_jit(jnp.asarray(x), batch))

    return value, grad, errors


def geometry_of(model, x, unravel):
    return {k: np.asarray(v) for k, v in model.geometry(model.constrain(unravel(jnp.asarray(x)))).items()}


def compare(a, b):
    err = summarize_errors(a, b)
    return {"angle_deg": float(err.get("angle_deg", 0.0)), "distance_mm": 1e3 * float(err.get("distance_m", 0.0))}


def within_tolerance(err):
    return err["angle_deg"] <= 1.0 and err["distance_mm"] <= 2.0


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true",
                        help="planar_relaxed and prismatic, N in {12, 240}, 2 windows, 1 scipy fit per cell (< 2 min)")
    args = parser.parse_args()
    n_windows = 2 if args.quick else 16
    restarts = 8
    # --quick: two models (one 1-DOF), two sample counts, 2 windows; compilation is most of it.
    sample_counts = (12, 240) if args.quick else SAMPLE_COUNTS
    models = ("planar_relaxed", "prismatic") if args.quick else MODELS
    # No persistent caches (the library's default would load programs from disk): compile times are real.
    programs.disable_persistent_cache(xla=True)
    scipy_windows, scipy_restarts = (1, 1) if args.quick else (2, 4)
    config = fitting.FitConfig(restarts=restarts)
    rng = np.random.default_rng(0)
    report = {"machine": platform.processor() or platform.machine(), "devices": str(jax.devices()),
              "quick": args.quick, "models": models, "sample_counts": sample_counts, "windows": n_windows,
              "restarts": restarts, "irls_iterations": config.irls_iterations, "solver": repr(config.solver),
              "scipy_subset": f"{scipy_windows} windows x {scipy_restarts} restarts per (model, N)", "cases": []}
    totals = {k: 0.0 for k in ("a", "b", "c", "d")}
    compile_total = 0.0
    for name in models:
        model = cj.get_model(name)
        demo, truth = synthetic.generate(name, seed=5)
        for n in sample_counts:
            wins = windows(demo, n, n_windows, rng)
            batch = stack_batches(wins)
            keys = jax.random.split(jax.random.PRNGKey(n), n_windows)
            lanes = n_windows * restarts

            # (d) batched: compile (its two programs: the guesses, then the fit), then time
            # one call of all windows x restarts.
            program = fit_many_program(model, config)
            t0 = time.perf_counter()
            program.starts.lower(keys, batch).compile(compiler_options=programs.compiler_options(starts_lanes))
            compiled = program.lower(keys, batch).compile()
            compile_d = time.perf_counter() - t0
            memory = compiled.memory_analysis()
            fitting.run_many(model, config, keys, batch)  # warm-up (dispatch path)
            t0 = time.perf_counter()
            out = fitting.run_many(model, config, keys, batch)
            t_d = (time.perf_counter() - t0) / lanes

            # The same initial guesses, lane by lane, for (a)-(c).
            draw = jax.jit(lambda key, b: initial_guesses(model, key, data_stats(b, True), restarts))
            guesses = [draw(keys[i], lane(batch, i)) for i in range(n_windows)]
            single = single_program(model, config)
            one = lane(batch, 0)
            t0 = time.perf_counter()
            jax.block_until_ready(single(lane(guesses[0], 0), one))
            compile_c = time.perf_counter() - t0
            pairs = [(lane(guesses[i], j), jax.tree_util.tree_map(jnp.asarray, lane(batch, i)))
                     for i in range(n_windows) for j in range(restarts)]
            t0 = time.perf_counter()
            for g, b in pairs:
                res = single(g, b)
            jax.block_until_ready(res)
            t_c = (time.perf_counter() - t0) / lanes

            # (a), (b) on a subset of windows and restarts.
            _, unravel = ravel_pytree(lane(guesses[0], 0))
            geo = {"a": {}, "b": {}, "d": {}}
            t_a = t_b = 0.0
            jb = jax.tree_util.tree_map(jnp.asarray, lane(batch, 0))
            t0 = time.perf_counter()
            jax.block_until_ready(jax_programs(name)[0](ravel_pytree(lane(guesses[0], 0))[0], jb, jb.mask))
            compile_b = time.perf_counter() - t0
            for i in range(scipy_windows):
                b_np = numpy_batch(lane(batch, i))
                jb = jax.tree_util.tree_map(jnp.asarray, lane(batch, i))
                fns = {"a": numpy_fns(name, b_np, n), "b": jax_fns(name, jb)}
                for key, (value, grad, errors) in fns.items():
                    best = (np.inf, None)
                    t0 = time.perf_counter()
                    for j in range(scipy_restarts):
                        x0 = np.asarray(ravel_pytree(lane(guesses[i], j))[0])
                        x, v = scipy_irls(value, grad, errors, x0, b_np["mask"], config.irls_iterations)
                        best = min(best, (v, x), key=lambda p: p[0])
                    elapsed = time.perf_counter() - t0
                    if key == "a":
                        t_a += elapsed
                    else:
                        t_b += elapsed
                    geo[key][i] = geometry_of(model, best[1], unravel)
                # (d)'s best over the same restarts, for the accuracy comparison.
                j_best = int(np.argmin(out.objective[i, :scipy_restarts]))
                geo["d"][i] = {k: np.asarray(v) for k, v in model.geometry(lane(out.params, i, j_best)).items()}
            subset = scipy_windows * scipy_restarts
            t_a, t_b = t_a / subset, t_b / subset
            accuracy = {f"{p}_vs_{q}": [compare(geo[p][i], geo[q][i]) for i in range(scipy_windows)]
                        for p, q in (("a", "d"), ("b", "d"))}
            accuracy.update({f"{p}_vs_truth": [compare(truth.geometry, geo[p][i]) for i in range(scipy_windows)]
                             for p in ("a", "b", "d")})
            case = {"model": name, "n_samples": n, "padded": int(batch.mask.shape[-1]), "lanes": lanes,
                    "per_fit_s": {"a_scipy_fd": t_a, "b_scipy_jaxgrad": t_b, "c_loop": t_c, "d_batched": t_d},
                    "ratios": {"a/d": t_a / t_d, "b/d": t_b / t_d, "c/d": t_c / t_d},
                    "compile_s": {"d": compile_d, "c": compile_c, "b": compile_b},
                    "memory_bytes": {"temp": int(memory.temp_size_in_bytes),
                                     "arguments": int(memory.argument_size_in_bytes),
                                     "outputs": int(memory.output_size_in_bytes)},
                    "accuracy": accuracy,
                    "same_accuracy": all(within_tolerance(e) for k in ("a_vs_d", "b_vs_d") for e in accuracy[k]),
                    # Where the solvers disagree (an ill-determined short window), is ours
                    # at least as close to the truth as both scipy fits?
                    "d_no_worse_than_scipy": all(
                        accuracy["d_vs_truth"][i][m] <= min(accuracy["a_vs_truth"][i][m], accuracy["b_vs_truth"][i][m]) + tol
                        for i in range(scipy_windows) for m, tol in (("angle_deg", 1.0), ("distance_mm", 2.0)))}
            report["cases"].append(case)
            compile_total += compile_d
            for k, t in (("a", t_a), ("b", t_b), ("c", t_c), ("d", t_d)):
                totals[k] += t
            print(f"{name:15s} N={n:4d}  per fit: (a) {t_a * 1e3:9.1f} ms  (b) {t_b * 1e3:8.1f} ms  "
                  f"(c) {t_c * 1e3:7.2f} ms  (d) {t_d * 1e3:7.2f} ms   a/d {t_a / t_d:7.0f}  b/d {t_b / t_d:6.1f}  "
                  f"c/d {t_c / t_d:4.2f}  compile(d) {compile_d:4.1f} s  same accuracy: {case['same_accuracy']} "
                  f"(ours no worse: {case['d_no_worse_than_scipy']})",
                  flush=True)

    # Per-fit time summed over the workload's (model, N) cells: the sweep's cost per fit.
    summary = {"speedup_vs_scipy_fd": totals["a"] / totals["d"], "speedup_vs_scipy_jaxgrad": totals["b"] / totals["d"],
               "batched_vs_loop": totals["c"] / totals["d"], "compile_s": compile_total,
               "same_accuracy_cells": sum(c["same_accuracy"] for c in report["cases"]),
               "d_no_worse_cells": sum(c["d_no_worse_than_scipy"] for c in report["cases"]),
               "cells": len(report["cases"])}
    slopes = {}
    for name in models:
        cells = [c for c in report["cases"] if c["model"] == name]
        x = np.array([c["padded"] for c in cells], float)
        y = np.array([c["per_fit_s"]["d_batched"] for c in cells])
        slope, intercept = np.polyfit(x, y, 1)
        pred = slope * x + intercept
        r2 = 1.0 - np.sum((y - pred) ** 2) / max(np.sum((y - y.mean()) ** 2), 1e-300)
        slopes[name] = {"ms_per_sample": 1e3 * slope, "intercept_ms": 1e3 * intercept, "r2": r2}
        print(f"time vs N, {name}: {1e3 * slope:.4f} ms per padded sample per fit + {1e3 * intercept:.2f} ms "
              f"(R^2 {r2:.3f})")
    summary["time_vs_n"] = slopes
    if not args.quick:
        summary["memory_vs_windows"] = memory_growth()
    summary["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report["summary"] = summary
    suffix = "_quick" if args.quick else ""
    out_path = HERE / "results" / f"fitting_speed{suffix}.json"
    out_path.parent.mkdir(exist_ok=True)
    out_path.write_text(json.dumps(report, indent=2, default=float))
    print(f"peak RSS {summary['peak_rss_mb']:.0f} MB; same accuracy in {summary['same_accuracy_cells']} of "
          f"{summary['cells']} cells, ours no worse than scipy in {summary['d_no_worse_cells']}")
    print(f"RESULT speedup_vs_scipy_fd={summary['speedup_vs_scipy_fd']:.0f} "
          f"speedup_vs_scipy_jaxgrad={summary['speedup_vs_scipy_jaxgrad']:.1f} "
          f"batched_vs_loop={summary['batched_vs_loop']:.2f} compile_s={compile_total:.1f}")


def memory_growth():
    """XLA's working memory of one call, unchunked vs chunked, as windows grow."""
    model = cj.get_model("planar_relaxed")
    config = fitting.FitConfig()
    demo, _ = synthetic.generate("planar_relaxed", seed=5)
    rows = []
    for count in (16, 64, 256):
        batch = stack_batches(windows(demo, 240, count, np.random.default_rng(1)))
        keys = jax.random.split(jax.random.PRNGKey(0), count)
        full = fit_many_program(model, config).lower(keys, batch).compile().memory_analysis()
        chunk = max(1, fitting.DEFAULT_MAX_LANE_SAMPLES // (256 * config.restarts))
        chunk = min(chunk, count)
        part = fit_many_program(model, config).lower(keys[:chunk], lane(batch, slice(0, chunk))) \
            .compile().memory_analysis()
        rows.append({"windows": count, "lanes": count * config.restarts, "unchunked_temp_mb": full.temp_size_in_bytes / 2**20,
                     "chunked_temp_mb": part.temp_size_in_bytes / 2**20, "chunk_windows": chunk})
        print(f"memory, {count} windows x 8 restarts at N=240: unchunked {rows[-1]['unchunked_temp_mb']:.0f} MB, "
              f"chunked ({chunk} windows per call) {rows[-1]['chunked_temp_mb']:.0f} MB", flush=True)
    return rows


if __name__ == "__main__":
    main()

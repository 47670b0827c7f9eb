"""LM vs jaxopt BFGS, batched restarts vs a loop of single fits, on one recording.

    python benchmarks/solver_batching.py [--quick]

Prints per-fit times and ratios; writes benchmarks/results/solver_batching.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax

import cinfer_jax as cj
from cinfer_jax import fitting
from cinfer_jax.fitting.assembly import restarts_program, single_program
from cinfer_jax.fitting.starts import initial_guesses
from cinfer_jax.data.batch import batch_from_demo, data_stats
from cinfer_jax.jit import programs
from cinfer_jax.fitting import solvers
from cinfer_jax.synthetic import generator as synthetic


def timed(fn, repeats):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    compile_and_run = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = jax.block_until_ready(fn())
    return compile_and_run, (time.perf_counter() - t0) / repeats, out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    programs.disable_persistent_cache(xla=True)  # compile times are real, not loads from disk
    restarts = 8
    demo, truth = synthetic.generate("planar_relaxed", seed=1)
    model = cj.get_model("planar_relaxed")
    batch = batch_from_demo(demo)
    results = {"machine": platform.processor() or platform.machine(), "devices": str(jax.devices()),
               "samples": len(demo), "restarts": restarts, "irls_iterations": 1}
    for name, solver in [("lm", solvers.LevenbergMarquardt()), ("bfgs", solvers.BFGS(maxiter=50, maxls=10))]:
        config = fitting.FitConfig(restarts=restarts, irls_iterations=1, solver=solver)
        stats = data_stats(batch, use_wrench=True)
        guesses = initial_guesses(model, jax.random.PRNGKey(0), stats, restarts)
        batched = restarts_program(model, config)
        single = single_program(model, config)
        c_b, t_b, out = timed(lambda: batched(guesses, batch), 1 if args.quick else 3)
        one = [jax.tree_util.tree_map(lambda x: x[i], guesses) for i in range(restarts)]
        c_s, t_s, _ = timed(lambda: [single(g, batch) for g in one], 1 if args.quick else 3)
        best = float(min(out.objective))
        results[name] = {"batched_per_fit_s": t_b / restarts, "loop_per_fit_s": t_s / restarts,
                         "batched_vs_loop": t_s / t_b, "compile_batched_s": c_b - t_b, "best_objective": best,
                         "converged_restarts": int((out.objective < best * 1.001).sum())}
        print(f"{name}: batched {t_b / restarts * 1e3:.1f} ms/fit, loop {t_s / restarts * 1e3:.1f} ms/fit, "
              f"batched_vs_loop={t_s / t_b:.2f}, compile {c_b - t_b:.1f} s, "
              f"{results[name]['converged_restarts']}/{restarts} restarts at the best objective", flush=True)
    ratio = results["bfgs"]["batched_per_fit_s"] / results["lm"]["batched_per_fit_s"]
    results["lm_vs_bfgs_batched"] = ratio
    out_path = Path(__file__).parent / "results" / "solver_batching.json"
    out_path.write_text(json.dumps(results, indent=2))
    print(f"RESULT lm_vs_bfgs_batched={ratio:.1f} lm_batched_vs_loop={results['lm']['batched_vs_loop']:.2f} "
          f"bfgs_batched_vs_loop={results['bfgs']['batched_vs_loop']:.2f}")


if __name__ == "__main__":
    main()

"""Selection and geometry on the outside recordings under effects their generator did not
add: how the default method degrades when a recording breaks an assumption it may not
make (independent samples, one clock, a tared sensor, a fixed rate).

    PYTHONPATH=. python benchmarks/robustness.py [--root ../shared/validation] [--effects none,bias,...]
                                                  [--out benchmarks/results/robustness.json]

Every effect is applied to the 24 recordings of ``select_3s/`` (8 paper models x 3,
3.33 s at 120 Hz), which are then selected among the eight default candidates by the
default selector, as ``cinfer select`` would; per effect: the accuracy, the wrong
choices, and the true model's fit error (worst direction deg, worst point/length mm,
median and worst over the recordings).  Effects (random draws seeded per effect, so a
rerun is the same data):

* ``none``: the recordings as they are (the reference);
* ``spikes``: 1 % of the samples with a 10 N force spike (per axis, Gaussian): a knock;
* ``drop``: 5 % of the samples dropped at random: irregular time steps;
* ``jitter``: time stamps jittered by 2 ms (then sorted): a host clock;
* ``lag``: the wrench 3 samples (25 ms) behind the pose: two unsynchronised streams;
* ``quatflip``: each quaternion's sign flipped at random (``q`` and ``-q`` are one rotation);
* ``decimate``: every second sample (60 Hz);
* ``bias``: a constant wrench offset in world axes (0.3 N, 0.02 N m per axis), an untared sensor;
* ``bodybias``: the same offset in the sensor's axes, turning with the tool;
* ``gravity``: an uncompensated 100 g tool, centre of mass 3 cm along body x.

The last three are what ``--bias auto`` / ``--tool-mass`` (``cinfer_jax.data.sensor``)
remove when a recording holds free-space samples; these recordings are in contact
throughout, so they show what is left when that is not done.  This is a probe, not a
target: no constant is set from it.  Last line ``RESULT effect=accuracy ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import cinfer_jax as cj
from cinfer_jax.inference import evaluation
from cinfer_jax.inference.selection import select_many
from cinfer_jax.models.sampling import rotations

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "validation"


def _signs(rng, n=3):
    return np.where(rng.random(n) < 0.5, -1.0, 1.0)


def _spikes(a, rng):
    b = a.copy()
    idx = rng.choice(len(b), len(b) // 100, replace=False)
    b[idx, 8:11] += 10.0 * rng.normal(size=(len(idx), 3))
    return b


def _drop(a, rng):
    return a[np.sort(rng.choice(len(a), int(0.95 * len(a)), replace=False))]


def _jitter(a, rng):
    b = a.copy()
    b[:, 0] = np.sort(b[:, 0] + 0.002 * rng.normal(size=len(b)))
    return b


def _lag(a, rng):
    b = a[3:].copy()
    b[:, 8:14] = a[:-3, 8:14]
    return b


def _quatflip(a, rng):
    b = a.copy()
    b[:, 4:8] *= _signs(rng, len(b))[:, None]
    return b


def _bias(a, rng):
    b = a.copy()
    b[:, 8:11] += 0.3 * _signs(rng)
    b[:, 11:14] += 0.02 * _signs(rng)
    return b


def _body_to_world(a):
    """(N, 3, 3) rotations of the rows' scalar-first quaternions (w, x, y, z)."""
    return rotations(a[:, 4:8] / np.linalg.norm(a[:, 4:8], axis=1, keepdims=True))


def _bodybias(a, rng):
    b, rot = a.copy(), _body_to_world(a)
    b[:, 8:11] += rot @ (0.3 * _signs(rng))
    b[:, 11:14] += rot @ (0.02 * _signs(rng))
    return b


def _gravity(a, rng):
    b, rot = a.copy(), _body_to_world(a)
    weight = np.array([0.0, 0.0, -0.1 * 9.81])
    b[:, 8:11] += weight
    b[:, 11:14] += np.cross(rot @ np.array([0.03, 0.0, 0.0]), weight)  # about the tracked origin
    return b


# name: (effect on one recording's rows t,px,py,pz,qw,qx,qy,qz,fx,fy,fz,mx,my,mz, what it is)
EFFECTS = {
    "none": (lambda a, rng: a, "none (the recordings as they are)"),
    "spikes": (_spikes, "1 % of samples with a 10 N force spike"),
    "drop": (_drop, "5 % of samples dropped at random"),
    "jitter": (_jitter, "time stamps jittered by 2 ms"),
    "lag": (_lag, "wrench 25 ms behind the pose"),
    "quatflip": (_quatflip, "quaternion signs flipped at random"),
    "decimate": (lambda a, rng: a[::2], "every second sample (60 Hz)"),
    "bias": (_bias, "untared sensor, world axes (0.3 N, 0.02 N m per axis)"),
    "bodybias": (_bodybias, "untared sensor, sensor axes (0.3 N, 0.02 N m per axis)"),
    "gravity": (_gravity, "uncompensated 100 g tool, centre of mass 3 cm off"),
}


def run_effect(name, raw, entries):
    rng = np.random.default_rng(list(EFFECTS).index(name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demos = [cj.Demonstration.from_arrays(b[:, 0], b[:, 1:4], b[:, 4:8], b[:, 8:11], b[:, 11:14])
                 for b in (EFFECTS[name][0](a, rng) for a in raw)]
        sels = select_many(demos, selector="bic")
    rows = []
    for e, s in zip(entries, sels):
        err = evaluation.summarize_errors(e["geometry"], s.fits[e["model"]].geometry, e["model"])
        rows.append({"file": e["file"], "truth": e["model"], "chosen": s.model,
                     "true_model_deg": float(err["angle_deg"]), "true_model_mm": 1e3 * float(err["distance_m"])})
    deg, mm = np.array([r["true_model_deg"] for r in rows]), np.array([r["true_model_mm"] for r in rows])
    return {"description": EFFECTS[name][1], "accuracy": float(np.mean([r["chosen"] == r["truth"] for r in rows])),
            "wrong": [[r["truth"], r["chosen"]] for r in rows if r["chosen"] != r["truth"]],
            "deg_median": float(np.median(deg)), "deg_worst": float(deg.max()),
            "mm_median": float(np.median(mm)), "mm_worst": float(mm.max()), "rows": rows}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    p.add_argument("--effects", default=",".join(EFFECTS))
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "robustness.json")
    args = p.parse_args(argv)
    names = args.effects.split(",")
    unknown = [n for n in names if n not in EFFECTS]
    if unknown:
        p.error(f"unknown effect(s) {', '.join(unknown)}; expected some of {', '.join(EFFECTS)}")
    if not (args.root / "truth.json").exists():
        p.error(f"no truth.json under {args.root}")
    entries = [e for e in json.loads((args.root / "truth.json").read_text()) if e["file"].startswith("select_3s/")]
    raw = [np.loadtxt(args.root / e["file"], delimiter=",", skiprows=1) for e in entries]
    out = {"date": time.strftime("%Y-%m-%d"), "recordings": len(entries), "effects": {}}
    start = time.perf_counter()
    for name in names:
        t = time.perf_counter()
        out["effects"][name] = r = run_effect(name, raw, entries)
        r["seconds"] = time.perf_counter() - t
        print(f"{name}: accuracy {r['accuracy']:.3f}, true model {r['deg_median']:.2f} deg median "
              f"({r['deg_worst']:.2f} worst), {r['mm_median']:.2f} mm ({r['mm_worst']:.2f}); wrong {r['wrong']}",
              file=sys.stderr, flush=True)
    out["seconds"] = time.perf_counter() - start
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float) + "\n")
    print("RESULT " + " ".join(f"{n}={out['effects'][n]['accuracy']:.3f}" for n in names))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Build the programs a command will run before the first real recording arrives.

A compiled program serves every recording padded to the same length (``data.batch.
bucket_size``: 16, 24, 32, 48, 64, ... samples) and is saved for later processes when
the persistent cache is on (:mod:`cinfer_jax.jit.programs`).  :func:`warmup` runs
``select`` (every candidate) and, if asked, ``fit`` (each model) on synthetic recordings
of the given lengths, so a later ``cinfer select`` of a recording in one of those buckets
only loads its programs (a warm start) instead of compiling them (a cold one).

Programs are keyed by what shapes them, not by the recording: the samples' bucket, the
candidates, the method (wrench for recordings with a wrench, kinematic for pose-only
ones) and the fit options.  So a warm-up serves recordings with the same options; a
recording of another bucket, or a run with other options, still compiles its own.
``infer`` fits pieces of many lengths (its changepoint costs on a fixed padding, the
kept pieces on theirs) and is warmed only in part by a ``select`` of the same candidates.

    >>> warmup(samples=(1200,), commands=("select",))   # doctest: +SKIP
    [{'command': 'select', 'samples': 1200, 'padded': 1536, 'seconds': 41.2, 'built': 17, 'loaded': 0}]
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

from cinfer_jax.data.batch import bucket_size
from cinfer_jax.fitting.api import fit
from cinfer_jax.inference.selection import select
from cinfer_jax.jit import programs
from cinfer_jax.models import default_candidates, get_model
from cinfer_jax.synthetic import generator as synthetic

__all__ = ["COMMANDS", "DEFAULT_SAMPLES", "warmup"]

COMMANDS = ("select", "fit")
# 5, 10 and 20 s at 120 Hz (the rate of the recordings the project was validated on): the
# buckets of 768, 1536 and 3072 padded samples.
DEFAULT_SAMPLES = (600, 1200, 2400)
# The synthetic recording's rate.  Only its length shapes a program (rates, noise and
# geometry are arguments), so any rate serves.
_RATE = 120.0


def warmup(samples: Sequence[int] = DEFAULT_SAMPLES, models: Sequence[str] | None = None,
           commands: Sequence[str] = ("select",), on_step: Callable[[str], None] | None = None) -> list[dict]:
    """Build the programs of ``commands`` for recordings of ``samples`` samples each.

    ``models``: the candidates of ``select`` and the models ``fit`` fits (default the
    default candidates).  Each ``samples`` value warms its whole bucket; values in one
    bucket are done once.  Returns one row per (command, bucket): ``{"command",
    "samples", "padded", "seconds", "built", "loaded"}`` (``built``: programs traced and
    compiled now, ``loaded``: found saved already).  ``on_step(line)`` hears one line per
    row as it starts."""
    unknown = sorted(set(commands) - set(COMMANDS))
    if unknown:
        raise ValueError(f"unknown command(s) {', '.join(unknown)} to warm up; known: {', '.join(COMMANDS)}")
    if not samples or any(int(n) < 2 for n in samples):
        raise ValueError(f"samples must be at least 2 per recording, got {list(samples)}")
    names = tuple(get_model(m).name for m in models) if models else default_candidates()
    buckets: dict[int, int] = {}
    for n in samples:
        buckets.setdefault(bucket_size(int(n)), int(n))
    rows = []
    for padded, n in sorted(buckets.items()):
        # The first candidate's own motion: any constrained recording of n samples does.
        demo, _ = synthetic.generate(names[0], seed=0, config=synthetic.SyntheticConfig(duration=n / _RATE, rate=_RATE))
        for command in commands:
            if on_step:
                on_step(f"warmup: {command} of {len(names)} model(s), {n} samples (padded to {padded})")
            before, t0 = programs.info(), time.perf_counter()
            if command == "select":
                select(demo, names)
            else:
                for name in names:
                    fit(demo, name)
            after = programs.info()
            rows.append({"command": command, "samples": n, "padded": padded,
                         "seconds": round(time.perf_counter() - t0, 2),
                         "built": after["exported"] - before["exported"], "loaded": after["loaded"] - before["loaded"]})
    return rows

"""The experiment scripts as a user runs them: a Hydra multirun (``-m``) in a subprocess,
and config errors as one line with exit status 2."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "fit_vs_samples.py"


def _run(args, cwd, timeout=300):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_readme_multirun_command_runs_at_a_tiny_size(tmp_path):
    """The README's command (``-m model.name=... fit.method=... 'n_samples=range(...)'``), tiny."""
    sweep = tmp_path / "multirun"
    res = _run(["-m", "experiment=tiny", "population.trials=1", "model.name=planar_relaxed", "fit.method=wrench",
                "n_samples=range(12,41,28)", "windows=2", "reference_stride=8", "figures=false",
                f"hydra.sweep.dir={sweep}"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    jobs = sorted(sweep.glob("*/fit_vs_samples.csv"))
    assert len(jobs) == 2
    logs = res.stdout + "".join(p.read_text() for p in sweep.glob("*/*.log"))
    assert "backend 'tpu'" not in logs, logs[-2000:]  # jax's INFO probe, quieted in configs/hydra/default.yaml
    rows = [r for job in jobs for r in csv.DictReader(job.open())]
    assert {r["method"] for r in rows} == {"wrench"} and {r["n_samples"] for r in rows} == {"12", "40"}


@pytest.mark.parametrize("override, message", [
    ("windows=many", "Value 'many' of type 'str' could not be converted to Integer; full_key: windows"),
    ("windoows=3", "Key 'windoows' not in 'FitVsSamplesConf'"),
    ("model.name=hinge", "unknown model 'hinge'"),
])
def test_config_errors_are_one_line_exit_2(tmp_path, override, message):
    res = _run([override, f"hydra.run.dir={tmp_path / 'out'}"], cwd=tmp_path, timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and res.stdout == ""
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in res.stderr, res.stderr

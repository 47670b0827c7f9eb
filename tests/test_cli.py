"""`cinfer`: JSON on stdout only, one-line errors with exit status 2."""

import json
import subprocess
import sys

import pytest

from cinfer_jax import cli, save_csv
from conftest import demo_and_truth


@pytest.fixture(scope="module")
def demo_csv(tmp_path_factory):
    demo, truth = demo_and_truth("planar_relaxed", seed=11)
    path = tmp_path_factory.mktemp("cli") / "demo.csv"
    save_csv(demo, path)
    return path, truth


def test_fit_prints_json(demo_csv, capsys, monkeypatch):
    monkeypatch.setenv("CINFER_CACHE_DIR", "off")
    path, truth = demo_csv
    assert cli.main(["fit", str(path), "--model", "planar_relaxed"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"model", "method", "objective", "params", "geometry"}
    assert out["method"] == "wrench" and out["model"] == "planar_relaxed"
    assert abs(abs(sum(a * b for a, b in zip(out["geometry"]["normal"], truth.geometry["normal"]))) - 1) < 1e-4


@pytest.mark.parametrize("argv, message", [
    (["fit", "{csv}", "--model", "hinge"], "unknown model 'hinge'"),
    (["fit", "{csv}", "--model", "planar", "--method", "magic"], "unknown method 'magic'"),
    (["fit", "{csv}", "--model", "planar", "--wrench-frame", "sensor"], "unknown wrench frame"),
    (["fit", "/no/such.csv", "--model", "planar"], "no such file"),
    (["fit", "{csv}"], "--model"),
    ([], "missing command"),
])
def test_bad_input_one_line_exit_2(demo_csv, capsys, argv, message):
    path, _ = demo_csv
    argv = [a.replace("{csv}", str(path)) for a in argv]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in captured.err


def test_console_script_end_to_end(tmp_path):
    """A real process: stdout is exactly one JSON document; a bad CSV exits 2 without a traceback."""
    gen = subprocess.run([sys.executable, "-m", "cinfer_jax.cli", "generate", "--model", "point_on_plane",
                          "--out", str(tmp_path / "p.csv"), "--duration", "3"], capture_output=True, text=True, timeout=300)
    assert gen.returncode == 0, gen.stderr
    fit = subprocess.run([sys.executable, "-m", "cinfer_jax.cli", "fit", str(tmp_path / "p.csv"), "--model", "point_on_plane",
                          "--restarts", "2"], capture_output=True, text=True, timeout=300)
    assert fit.returncode == 0, fit.stderr
    assert json.loads(fit.stdout)["model"] == "point_on_plane"
    bad = tmp_path / "bad.csv"
    bad.write_text("t,px\n0,1\n")
    res = subprocess.run([sys.executable, "-m", "cinfer_jax.cli", "fit", str(bad), "--model", "planar"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "missing columns" in res.stderr and "Traceback" not in res.stderr

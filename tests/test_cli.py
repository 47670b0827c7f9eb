"""`cinfer`: JSON on stdout only, one-line errors with exit status 2."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import cinfer_jax as cj
from cinfer_jax.inference import evaluation
from cinfer_jax import cli, save_csv
from conftest import demo_and_truth


@pytest.fixture(scope="module")
def demo_csv(tmp_path_factory):
    demo, truth = demo_and_truth("planar_relaxed", seed=11)
    path = tmp_path_factory.mktemp("cli") / "demo.csv"
    save_csv(demo, path)
    return path, truth


def test_fit_prints_json(demo_csv, capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("CINFER_CACHE_DIR", "off")
    path, truth = demo_csv
    figure = tmp_path / "fit.png"
    assert cli.main(["fit", str(path), "--model", "planar_relaxed", "--figure", str(figure)]) == 0
    assert figure.stat().st_size > 10_000  # the figure of the reading that was fitted
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"model", "method", "objective", "params", "geometry"}
    assert out["method"] == "wrench" and out["model"] == "planar_relaxed"
    assert out["status"] in ("converged", "iteration_limit_small_gradient")  # a good fit with the defaults
    assert abs(abs(sum(a * b for a, b in zip(out["geometry"]["normal"], truth.geometry["normal"]))) - 1) < 1e-4
    unc = out["uncertainty"]  # standard errors keyed by item and unit
    assert set(unc) == {"normal_deg", "offset_mm", "unidentified"} and unc["unidentified"] == []
    assert 0 < unc["normal_deg"] < 1.0 and 0 < unc["offset_mm"] < 1.0


def test_fit_with_data_sheet_noise(demo_csv, capsys, monkeypatch):
    monkeypatch.setenv("CINFER_CACHE_DIR", "off")
    path, truth = demo_csv
    assert cli.main(["fit", str(path), "--model", "planar_relaxed", "--noise", "force=0.2,moment=0.02"]) == 0
    out = json.loads(capsys.readouterr().out)
    estimate = out["noise"]["estimate"]
    assert (estimate["force"], estimate["moment"], estimate["wrench_source"]) == (0.2, 0.02, "given")
    assert out["noise"]["used"]["force_scale"] == pytest.approx(0.8)  # 4 x the given figure
    assert out["recording"]["noise_given"] == {"force": 0.2, "moment": 0.02}


@pytest.mark.parametrize("argv, message", [
    (["fit", "{csv}", "--model", "hinge"], "unknown model 'hinge'"),
    (["fit", "{csv}", "--model", "planar", "--method", "magic"], "invalid choice: 'magic' (choose from 'wrench', 'kinematic')"),
    (["fit", "{csv}", "--model", "planar", "--wrench-frame", "sensor"], "argument --wrench-frame: invalid choice"),
    (["fit", "{csv}", "--model", "planar", "--restarts", "0"], "--restarts: must be at least 1"),
    (["fit", "{csv}", "--model", "planar", "--quat-order", "zyxw"], "argument --quat-order: invalid choice"),
    (["fit", "/no/such.csv", "--model", "planar"], "no such file"),
    (["fit", "{empty}", "--model", "planar"], "a directory with no recording"),
    (["fit", "{dir}/*.nothing", "--model", "planar"], "no file matches"),
    (["fit", "{csv}", "--model", "planar", "--pose-topic", "/pose"], "--pose-topic: only for bag / MCAP input"),
    (["fit", "{csv}", "--model", "planar", "--time-offset", "0.1"], "--time-offset and --rate: need two clocks"),
    (["fit", "{csv}", "--model", "planar", "--models-from", "/no/such_models.py"], "--models-from /no/such_models.py: no such file"),
    (["fit", "{csv}", "--model", "planar", "--models-from", "no_such_module_xyz"], "cannot import (ModuleNotFoundError"),
    (["topics", "{csv}"], "not a ROS bag"),
    (["generate", "--model", "planar", "--out", "x.txt"], "cannot tell the format"),
    (["fit", "{csv}"], "--model"),
    (["fit", "{csv}", "--model", "planar", "--noise", "force:0.1"], "--noise: noise figures are name=value pairs"),
    (["fit", "{csv}", "--model", "planar", "--noise", "speed=1"], "--noise: unknown noise figures speed"),
    ([], "missing command"),
])
def test_bad_input_one_line_exit_2(demo_csv, capsys, tmp_path, argv, message):
    path, _ = demo_csv
    argv = [a.replace("{csv}", str(path)).replace("{dir}", str(path.parent)).replace("{empty}", str(tmp_path))
            for a in argv]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in captured.err


def test_several_recordings_one_json_line_each(demo_csv, capsys, tmp_path, monkeypatch):
    """Several RECORDING arguments: one JSON line per recording, in order, in one process;
    a recording that fails gets an error line and the others go on (exit status 2)."""
    monkeypatch.setenv("CINFER_CACHE_DIR", "off")
    path, truth = demo_csv
    copy = tmp_path / "copy.csv"
    copy.write_bytes(path.read_bytes())
    missing = tmp_path / "missing.csv"
    argv = ["fit", str(path), str(missing), str(copy), "--model", "planar_relaxed", "-q"]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.strip().splitlines()]
    assert [line["recording"]["path"] for line in lines] == [str(path), str(missing), str(copy)]
    assert "no such file" in lines[1]["error"] and "geometry" not in lines[1]
    assert lines[0]["geometry"] == lines[2]["geometry"]  # the same recording, the same answer
    assert cli.main(["fit", str(path), str(copy), "--model", "planar_relaxed", "--figure", "x.png"]) == 2
    assert "--figure takes one recording" in capsys.readouterr().err


@pytest.mark.slow(expected_s=15)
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


def test_help_lists_choices_and_generate_lists_espresso(capsys):
    assert cli.main(["fit", "--help"]) == 0
    text = capsys.readouterr().out
    for piece in ("{wrench,kinematic}", "{world,body,auto}", "{wxyz,xyzw,auto}", "--pose-topic TOPIC", "--time-offset SECONDS",
                  "planar_relaxed"):
        assert piece in text, piece
    assert cli.main(["generate", "--help"]) == 0
    text = capsys.readouterr().out
    assert "espresso" in text and "point_on_plane" in text
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"cinfer {cj.__version__}"


def test_every_option_has_help():
    parser = cli.build_parser()
    subparsers = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices
    for name, sub in [("cinfer", parser), *subparsers.items()]:
        for action in sub._actions:
            if action.option_strings or action.dest not in ("help", "command"):
                assert action.help, (name, action.dest)


def test_quiet_and_user_models(demo_csv, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CINFER_CACHE_DIR", "off")
    mod = tmp_path / "my_models.py"
    mod.write_text("import cinfer_jax as cj\n"
                   "from cinfer_jax import friction\n"
                   "@cj.register_model('cli_user_point', dof=3, friction=friction.frictionless,\n"
                   "                   params={'c': cj.Param((3,), init='position')}, geometry=lambda a: {'c': a['c']})\n"
                   "def cli_user_point(r, q, alpha):\n"
                   "    return r - alpha['c']\n")
    from cinfer_jax.models import base

    try:
        assert cli.main(["--models-from", str(mod), "models"]) == 0
        assert "cli_user_point" in {m["name"] for m in json.loads(capsys.readouterr().out)}
        assert cli.main(["fit", "--help", "--models-from", str(mod)]) == 0
        assert "cli_user_point" in capsys.readouterr().out
    finally:
        getattr(base, "unregister_model", lambda n: base._REGISTRY.pop(n, None))("cli_user_point")
    path, _ = demo_csv
    assert cli.main(["fit", str(path), "--model", "planar_relaxed", "--restarts", "2", "--irls-iterations", "2",
                     "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and json.loads(captured.out)["recording"]["samples"] == 1200


def test_generate_two_file_csv_and_read_it_back(tmp_path, capsys):
    pose, wrench = tmp_path / "p.csv", tmp_path / "w.csv"
    assert cli.main(["generate", "--model", "planar", "--out", str(pose), "--wrench-out", str(wrench),
                     "--duration", "2", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["wrench_rate_hz"] == 1000.0 and out["wrench_frame"] == "world"
    assert wrench.read_text().splitlines()[0] == "t,fx,fy,fz,mx,my,mz"
    demo = cj.load_csv(pose, wrench_csv=wrench)
    assert len(demo) == out["num_samples"]


@pytest.mark.slow(expected_s=19)
def test_pose_only_csv_is_selected_and_fitted_from_the_command_line(tmp_path):
    """A camera-tracked recording without a force/torque sensor: ``t,px..qz`` only."""
    demo, truth = demo_and_truth("prismatic", seed=12, duration=3.0)
    path = tmp_path / "pose.csv"
    with path.open("w") as fh:
        fh.write("t,px,py,pz,qw,qx,qy,qz\n")
        for row in zip(demo.time, *demo.position.T, *demo.quat.T):
            fh.write(",".join(f"{x:.10g}" for x in row) + "\n")
    sel = subprocess.run(["cinfer", "select", str(path), "--models", "prismatic,point_on_plane"],
                         capture_output=True, text=True, timeout=600)
    assert sel.returncode == 0, sel.stderr
    out = json.loads(sel.stdout)
    assert out["model"] == "prismatic" and out["selector"] == "bic_kinematic"
    assert "pose-only" in out["notes"][0] and out["noise"]["estimate"]["wrench_source"] == "no wrench (pose only)"
    fit = subprocess.run(["cinfer", "fit", str(path), "--model", "prismatic", "--restarts", "2"],
                         capture_output=True, text=True, timeout=600)
    assert fit.returncode == 0, fit.stderr
    fitted = json.loads(fit.stdout)
    assert fitted["method"] == "kinematic"
    err = evaluation.geometry_errors(truth.geometry, {k: np.asarray(v) for k, v in fitted["geometry"].items()}, "prismatic")
    assert err["direction"] < 1.0, err


@pytest.mark.slow(expected_s=18)
def test_warmup_builds_what_a_later_select_only_loads(tmp_path):
    """``cinfer warmup`` compiles and saves a bucket's programs; a later ``cinfer select``
    of a recording in that bucket (41 samples, padded to 48 like the warm-up's 40) traces
    nothing: every program it runs is loaded (``CINFER_PROGRAM_LOG`` lists each program a
    process traces)."""
    env = dict(os.environ, CINFER_CACHE_DIR=str(tmp_path / "cache"))
    warm = subprocess.run(["cinfer", "warmup", "--samples", "40", "--models", "planar"], capture_output=True,
                          text=True, timeout=900, env=env)
    assert warm.returncode == 0, warm.stderr
    rows = [json.loads(line) for line in warm.stdout.splitlines()]
    assert [(r["command"], r["samples"], r["padded"]) for r in rows] == [("select", 40, 48)]
    assert rows[0]["built"] >= 3 and rows[0]["loaded"] == 0  # guesses, the fit, its summary and metrics
    gen = subprocess.run(["cinfer", "generate", "--model", "planar", "--duration", "0.34", "--seed", "5",
                          "--out", str(tmp_path / "p.csv")], capture_output=True, text=True, timeout=300, env=env)
    assert gen.returncode == 0, gen.stderr
    log = tmp_path / "traced.log"
    sel = subprocess.run(["cinfer", "select", str(tmp_path / "p.csv"), "--models", "planar"], capture_output=True,
                         text=True, timeout=600, env=dict(env, CINFER_PROGRAM_LOG=str(log)))
    assert sel.returncode == 0, sel.stderr
    assert json.loads(sel.stdout)["model"] == "planar"
    assert not log.exists() or log.read_text() == "", log.read_text()
    bad = subprocess.run(["cinfer", "warmup", "--commands", "infer"], capture_output=True, text=True, timeout=300,
                         env=env)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "select, fit" in bad.stderr


@pytest.mark.slow(expected_s=240)
def test_infer_names_the_reading_that_keeps_constraints(tmp_path, capsys):
    """The espresso task with its wrench in sensor axes, read as world: every contact
    piece fails the moment tally, so nothing is kept; the other readings are tried and
    the one that keeps the constraints is named (exit 3), never "explained" silently.
    Seed 5 (held out)."""
    from cinfer_jax.synthetic.composite import espresso_task  # noqa: PLC0415

    demo, _ = espresso_task(seed=5)
    path = save_csv(demo, tmp_path / "espresso_body.csv", wrench_frame="body")
    code = cli.main(["infer", str(path), "--models", "planar_relaxed,prismatic_relaxed,axial_relaxed", "-q"])
    captured = capsys.readouterr()
    assert code == cli.EXIT_UNEXPLAINED
    assert "rerun with --wrench-frame body" in captured.err
    assert json.loads(captured.out)["readings"]["explains"] == "--wrench-frame body"

"""The program cache across processes: traced programs persisted with jax.export are
loaded by a second process (no re-trace), and stale or corrupt entries are rebuilt."""

import json
import os
import subprocess
import sys

import numpy as np

import cinfer_jax as cj
from cinfer_jax import fitting, programs
from conftest import demo_and_truth

SCRIPT = """
import json, sys
import cinfer_jax as cj
from cinfer_jax import fitting, programs, synthetic
programs.enable_persistent_cache(sys.argv[1])
demo, _ = synthetic.generate("planar_relaxed", seed=3, config=synthetic.SyntheticConfig(duration=0.5))
fit = cj.fit(demo, "planar_relaxed", config=fitting.FitConfig(method="kinematic", restarts=1, irls_iterations=1))
print(json.dumps({"info": programs.info(), "traces": programs.traces(), "objective": fit.objective}))
"""


def _run(cache):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(cache)], capture_output=True, text=True, check=True,
                         env=dict(os.environ, CINFER_QUIET="1"))
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_second_process_loads_the_traced_program(tmp_path):
    first = _run(tmp_path)
    second = _run(tmp_path)
    assert first["info"]["exported"] >= 1 and first["traces"].get("fit_lanes") == 1
    assert second["info"]["loaded"] >= 1 and second["info"]["exported"] == 0
    assert "fit_lanes" not in second["traces"]  # the fitting program was not traced again
    assert second["objective"] == first["objective"]


def test_corrupt_or_stale_entries_are_rebuilt(tmp_path):
    demo, _ = demo_and_truth("planar_relaxed", seed=3)
    config = fitting.FitConfig(method="kinematic", restarts=1, irls_iterations=1)
    previous = programs.use_program_dir(tmp_path / "programs")  # the session's XLA cache stays as it is
    try:
        programs.clear()
        before = cj.fit(demo[:40], "planar_relaxed", config=config)
        files = list((tmp_path / "programs").glob("fit_lanes-*.jaxexport"))
        assert files
        for path in files:
            path.write_bytes(b"not an exported program")
        programs.clear()
        failed = programs.info()["load_failed"]
        after = cj.fit(demo[:40], "planar_relaxed", config=config)
        assert programs.info()["load_failed"] > failed
        np.testing.assert_allclose(after.objective, before.objective, rtol=1e-12)
        assert all(path.read_bytes() != b"not an exported program" for path in files)  # rewritten
    finally:
        programs.use_program_dir(previous)
        programs.clear()

"""With several devices the batched fit shards the recording axis across them; the result
equals the single-device one.  Two CPU host devices are forced in a subprocess (the flag
must be set before JAX starts)."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from cinfer_jax import fitting
from cinfer_jax.data.batch import stack_batches
from cinfer_jax.models.base import get_model
from cinfer_jax.synthetic import generator as synthetic

SCRIPT = r"""
import json, sys
import jax
import numpy as np
from cinfer_jax import fitting
from cinfer_jax.data.batch import stack_batches
from cinfer_jax.models.base import get_model
from cinfer_jax.synthetic import generator as synthetic
assert jax.device_count() == 2, jax.devices()
demo, _ = synthetic.generate("planar_relaxed", seed=4, config=synthetic.SyntheticConfig(duration=2.0))
batch = stack_batches([demo[s:s + 20] for s in (0, 50, 100)])  # 3: not a multiple of 2
keys = jax.random.split(jax.random.PRNGKey(0), 3)
config = fitting.FitConfig(restarts=2, irls_iterations=2)
out = fitting.run_many(get_model("planar_relaxed"), config, keys, batch)
print(json.dumps({"objective": np.asarray(out.objective).tolist(),
                  "normal_rotvec": np.asarray(out.params["normal_rotvec"]).tolist()}))
"""


@pytest.mark.slow(expected_s=17)
def test_two_devices_equal_one():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    sharded = json.loads(proc.stdout.strip().splitlines()[-1])

    demo, _ = synthetic.generate("planar_relaxed", seed=4, config=synthetic.SyntheticConfig(duration=2.0))
    batch = stack_batches([demo[s:s + 20] for s in (0, 50, 100)])
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    config = fitting.FitConfig(restarts=2, irls_iterations=2)
    single = fitting.run_many(get_model("planar_relaxed"), config, keys, batch, devices=jax.devices()[:1])
    assert np.asarray(sharded["objective"]).shape == (3, 2)
    np.testing.assert_allclose(sharded["objective"], single.objective, rtol=1e-8)
    np.testing.assert_allclose(sharded["normal_rotvec"], single.params["normal_rotvec"], rtol=1e-7, atol=1e-10)

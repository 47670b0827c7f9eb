"""The model contract is checked when a model is defined: a user model that breaks it
fails at ``@register_model`` with one line naming what is wrong, never at its first fit."""

import re
import subprocess
import sys

import pytest

import cinfer_jax as cj
from cinfer_jax import friction
from cinfer_jax.models import ModelDefinitionError, Point

GOOD = dict(params={"c": cj.Param((3,), init="position")}, friction=friction.frictionless, geometry={"c": Point()})


def _phi(r, q, alpha):
    return r - alpha["c"]


@pytest.mark.parametrize("change, message", [
    ({"params": [("c", cj.Param((3,)))]}, "params must be a {name: Param} dict"),
    ({"params": {"c": (3,)}}, "params['c'] must be a Param"),
    ({"params": {"c": cj.Param((3,), init="centroid")}}, "init 'centroid' is none of"),
    ({"friction": "coulomb"}, "friction must be a Friction"),
    ({"geometry": {"centre": Point()}}, "geometry['centre'] reads parameter 'centre', which params does not define"),
    ({"sampler": "lines"}, "sampler must be a function or None"),
])
def test_a_broken_definition_fails_when_it_is_defined(change, message):
    with pytest.raises(ModelDefinitionError, match=re.escape(message)) as info:
        cj.register_model("contract_probe", **(GOOD | change))(_phi)
    assert "\n" not in str(info.value)
    assert "contract_probe" not in cj.list_models()


def test_phi_must_take_r_q_alpha():
    with pytest.raises(ModelDefinitionError, match=r"phi takes \(r, q, alpha\) or \(r, q, alpha, turned\), not \(r, q\)"):
        cj.register_model("contract_probe", **GOOD)(lambda r, q: r)
    assert "contract_probe" not in cj.list_models()


def test_a_broken_user_file_is_one_line_from_the_cli(tmp_path):
    path = tmp_path / "broken.py"
    path.write_text("import cinfer_jax as cj\nfrom cinfer_jax import friction\n"
                    "@cj.register_model('broken_probe', params={'c': cj.Param((3,), init='position')},\n"
                    "                   friction=friction.frictionless, geometry={'centre': cj.models.Point()})\n"
                    "def broken_probe(r, q, alpha):\n    return r - alpha['c']\n")
    run = subprocess.run([sys.executable, "-m", "cinfer_jax.cli", "--models-from", str(path), "models"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "geometry['centre'] reads parameter 'centre'" in lines[0] and "Traceback" not in run.stderr

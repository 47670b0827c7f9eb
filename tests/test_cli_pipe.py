"""``cinfer ... | head``: a reader that leaves before the output is written ends the
installed command quietly (no ``Broken pipe`` message or traceback), with status 141."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cinfer_jax.cli import SIGPIPE_EXIT

CINFER = shutil.which("cinfer") or str(Path(sys.executable).parent / "cinfer")


@pytest.mark.parametrize("command, status", [(["models"], SIGPIPE_EXIT), (["fit", "--help"], 0)])
def test_a_closed_stdout_ends_the_command_quietly(command, status):
    proc = subprocess.Popen([CINFER, *command], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader leaves before the command writes (it takes a second to start)
    _, err = proc.communicate(timeout=300)
    assert "Broken pipe" not in err and "Traceback" not in err and "Errno" not in err, err
    assert proc.returncode == status, err

"""A process that must trace and compile programs (not load them) says so once on
stderr, through the progress reports, so ``--quiet`` silences it."""

import os
from pathlib import Path

import pytest

from cinfer_jax.core import progress
from cinfer_jax.jit import programs


@pytest.fixture
def fresh_note():
    shown, quiet = programs._NOTE["shown"], progress._state["quiet"]
    programs._NOTE["shown"] = False
    yield
    programs._NOTE["shown"], progress._state["quiet"] = shown, quiet


def test_the_first_compile_is_announced_once(fresh_note, capsys):
    progress.quiet(False)
    where = Path(os.path.expanduser("~")) / ".cache" / "cinfer_jax" / "programs"
    programs._note_first_compile(where)
    programs._note_first_compile(where)
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["compiling programs (first run; later runs load them from ~/.cache/cinfer_jax/programs)"]


def test_quiet_silences_the_compile_note(fresh_note, capsys, tmp_path):
    progress.quiet(True)
    programs._note_first_compile(tmp_path)
    assert capsys.readouterr().err == ""

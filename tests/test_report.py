"""The README and docs: every results table is what ``experiments/report.py`` writes from
the committed results, and the README stays a guide (at most 400 lines)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MARKDOWN = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


def test_every_generated_table_is_up_to_date():
    run = subprocess.run([sys.executable, str(ROOT / "experiments" / "report.py"), "--check"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, f"stale or broken tables (run python experiments/report.py):\n{run.stderr}"


def test_readme_is_at_most_400_lines():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 400, f"README.md has {len(lines)} lines; move detail into docs/*.md"


def test_every_report_marker_is_closed():
    for path in MARKDOWN:
        text = path.read_text()
        opened = re.findall(r"<!-- report:([A-Za-z0-9_]+) -->", text)
        closed = re.findall(r"<!-- /report:([A-Za-z0-9_]+) -->", text)
        for name in opened:
            start = text.index(f"<!-- report:{name} -->")
            assert f"<!-- /report:{name} -->" in text[start:], f"{path.name}: report:{name} is never closed"
        assert sorted(opened) == sorted(closed), f"{path.name}: opening {sorted(opened)} vs closing {sorted(closed)}"

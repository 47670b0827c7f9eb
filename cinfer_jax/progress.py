"""Progress reports on stderr for anything that takes more than a moment.

Library code calls :func:`step` (one line: "fitting planar (3/8)") or wraps a loop in
:func:`track`; stdout is never touched, so a CLI's JSON output stays clean.  Where
stderr is a terminal, lines overwrite each other (a one-line status bar); in logs and
pipes each report is a plain line.  ``quiet(True)`` (the CLI's ``--quiet``) or the
environment variable ``CINFER_QUIET=1`` silences everything.

Reports are rate-limited only by the caller: call :func:`step` per unit of work that
takes at least ~0.1 s (a model, a segment, a chunk of windows), not per sample.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from typing import Iterable, Iterator, TypeVar

T = TypeVar("T")

_state = {"quiet": os.environ.get("CINFER_QUIET", "").lower() in ("1", "true", "yes"), "bar_open": False}


def quiet(value: bool = True) -> None:
    """Silence (``True``) or enable (``False``) progress reports for this process."""
    _state["quiet"] = bool(value)


def is_quiet() -> bool:
    return _state["quiet"]


def _tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def step(message: str) -> None:
    """Report one step (``"fitting planar (3/8)"``)."""
    if _state["quiet"]:
        return
    if _tty():
        sys.stderr.write("\r\x1b[2K" + message[:200])
        _state["bar_open"] = True
    else:
        sys.stderr.write(message + "\n")
    sys.stderr.flush()


def done(message: str | None = None) -> None:
    """Close a status bar (terminal) and optionally report a final line."""
    if _state["quiet"]:
        return
    if _state["bar_open"]:
        sys.stderr.write("\r\x1b[2K")
        _state["bar_open"] = False
    if message:
        sys.stderr.write(message + "\n")
    sys.stderr.flush()


def track(items: Iterable[T], label: str, total: int | None = None) -> Iterator[T]:
    """Iterate ``items`` reporting ``"label k/N"`` before each one."""
    items = list(items) if total is None else items
    total = len(items) if total is None else total
    for k, item in enumerate(items, 1):
        step(f"{label} {k}/{total}")
        yield item
    done()


@contextmanager
def timed(message: str):
    """Report ``message``, run the block, then ``message ... done in X s``."""
    step(message)
    t0 = time.perf_counter()
    try:
        yield
    finally:
        elapsed = time.perf_counter() - t0
        if _tty():
            done()
        elif not _state["quiet"]:
            sys.stderr.write(f"{message}: {elapsed:.1f} s\n")
            sys.stderr.flush()

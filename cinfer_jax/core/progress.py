"""Progress reports on stderr for anything that takes more than a moment, drawn by tqdm.

Library code calls :func:`step` (one line: "fitting planar (3/8)") and :func:`done`,
wraps a loop in :func:`track`, or calls :func:`note` for a line that must stay; stdout is
never touched, so a CLI's JSON output stays clean.  On a terminal a step is a tqdm
status line (the message and the time elapsed, overwritten by the next step) and a loop a
tqdm bar; in logs and pipes each report is a plain line, because a bar's carriage
returns make a log unreadable.  ``quiet(True)`` (the CLI's ``--quiet``) or the
environment variable ``CINFER_QUIET=1`` silences everything.

Call :func:`step` per unit of work that takes at least ~0.1 s (a model, a segment, a
chunk of windows), not per sample.
"""

from __future__ import annotations

import os
import sys
from typing import Iterable, Iterator, TypeVar

from tqdm import tqdm

T = TypeVar("T")

_state: dict = {"quiet": os.environ.get("CINFER_QUIET", "").lower() in ("1", "true", "yes"), "bar": None}


def quiet(value: bool = True) -> None:
    """Silence (``True``) or enable (``False``) progress reports for this process."""
    _state["quiet"] = bool(value)


def _tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def step(message: str) -> None:
    """Report one step (``"fitting planar (3/8)"``)."""
    if _state["quiet"]:
        return
    if not _tty():
        tqdm.write(message, file=sys.stderr)
        return
    if _state["bar"] is None:
        _state["bar"] = tqdm(bar_format="{desc} [{elapsed}]", file=sys.stderr, leave=False, dynamic_ncols=True)
    _state["bar"].set_description_str(message[:200])


def note(message: str) -> None:
    """Report one line that stays (a step's status line is overwritten by the next)."""
    if not _state["quiet"]:
        tqdm.write(message, file=sys.stderr)


def done(message: str | None = None) -> None:
    """Close the status line (terminal) and optionally report a final line."""
    if _state["quiet"]:
        return
    if _state["bar"] is not None:
        _state["bar"].close()
        _state["bar"] = None
    if message:
        tqdm.write(message, file=sys.stderr)


def track(items: Iterable[T], label: str, total: int | None = None) -> Iterator[T]:
    """Iterate ``items`` with a tqdm bar (terminal) or a ``"label k/N"`` line per item."""
    items = list(items) if total is None else items
    total = len(items) if total is None else total
    if _state["quiet"] or _tty():
        yield from tqdm(items, desc=label, total=total, file=sys.stderr, disable=_state["quiet"], leave=False)
        return
    for k, item in enumerate(items, 1):
        step(f"{label} {k}/{total}")
        yield item

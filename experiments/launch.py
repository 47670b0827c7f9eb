"""Run a Hydra entry point so that a bad config or bad input is one line on stderr
(exit status 2), not Hydra's multi-line report.  ``HYDRA_FULL_ERROR=1`` still gives the
full traceback.

    if __name__ == "__main__":
        launch(main)
"""

from __future__ import annotations

import os
import sys

_SKIP = ("object_type=", "reference_type=", "provider=", "Config search path", "Set the environment variable",
         "full_key: ''")


def one_line(exc: BaseException) -> str:
    """An exception and its cause as one line (Hydra/OmegaConf messages span several)."""
    texts = [str(exc)]
    cause = exc.__cause__ or exc.__context__
    if cause is not None and str(cause) and str(cause) not in texts[0]:
        texts.append(str(cause))
    parts: list[str] = []
    for text in texts:
        for line in text.splitlines():
            s = line.strip()
            if not s or s.startswith(_SKIP):
                continue
            if parts and parts[-1].endswith(":"):
                parts[-1] = f"{parts[-1]} {s}"
            elif parts and line.startswith(("\t", "    ")) and parts[-1].rstrip().endswith(tuple("abcdefghijklmnopqrstuvwxyz_0123456789")) and ":" in parts[-1]:
                parts[-1] = f"{parts[-1]}, {s}"  # an indented list (e.g. available options)
            else:
                parts.append(s)
    return "; ".join(parts) or type(exc).__name__


class _JobErrorLine:
    """stderr, minus Hydra's "Error executing job with overrides: [...]" line (its content
    goes into our one line instead)."""

    PREFIX = "Error executing job with overrides:"

    def __init__(self, stream):
        self._stream = stream
        self.overrides = None

    def write(self, text):
        if text.startswith(self.PREFIX):
            self.overrides = text[len(self.PREFIX):].strip()
            return len(text)
        return self._stream.write(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def launch(main) -> None:
    """Call a ``@hydra.main`` function; errors are one line, exit status 2."""
    full = os.environ.get("HYDRA_FULL_ERROR", "") not in ("", "0")
    if full:
        main()
        return
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra re-raises; we print the one line
    script = os.path.basename(sys.argv[0])
    stderr = sys.stderr = _JobErrorLine(sys.stderr)
    try:
        main()
    except KeyboardInterrupt:
        sys.exit(130)
    except Exception as exc:  # noqa: BLE001  (config and input errors: one line)
        where = f" (job overrides: {stderr.overrides})" if stderr.overrides else ""
        print(f"{script}: error: {one_line(exc)}{where}", file=stderr._stream)
        sys.exit(2)
    finally:
        sys.stderr = stderr._stream

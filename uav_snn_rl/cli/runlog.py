"""``RUN/train.log`` holds what the run printed: its tables, summary, progress lines and errors.

Hydra creates ``train.log`` for its job logging, but the trainer speaks through ``print`` (the command-line
layer's), so the file stayed empty. :class:`RunLog` copies every write to ``sys.stdout`` and ``sys.stderr`` into
it for the length of the run: into Hydra's own file handler's stream where it has one (one writer, one file
offset), else into ``train.log`` opened for appending (a resumed run adds to it). A terminal progress bar's
redraws (writes holding ``\\r``) stay on the terminal only.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

LOG_NAME = "train.log"


class _Tee:
    def __init__(self, stream, log, keep_redraws: bool):
        self._stream, self._log, self._keep_redraws = stream, log, keep_redraws

    def write(self, text: str) -> int:
        n = self._stream.write(text)
        if self._keep_redraws or "\r" not in text:
            self._log.write(text)
            self._log.flush()
        return n

    def flush(self) -> None:
        self._stream.flush()

    def __getattr__(self, name):  # isatty, fileno, encoding...: the terminal's
        return getattr(self._stream, name)


class RunLog:
    """``with RunLog(run_dir): ...``: stdout and stderr also go to ``run_dir/train.log``."""

    def __init__(self, run_dir: str | Path):
        self.path = Path(run_dir) / LOG_NAME
        self._own = None

    def _hydra_stream(self):
        target = self.path.resolve()
        for handler in logging.getLogger().handlers:
            if isinstance(handler, logging.FileHandler) and Path(handler.baseFilename).resolve() == target:
                return handler.stream
        return None

    def __enter__(self) -> RunLog:
        log = self._hydra_stream()
        if log is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            log = self._own = open(self.path, "a")
        self._saved = sys.stdout, sys.stderr
        sys.stdout = _Tee(sys.stdout, log, keep_redraws=True)
        sys.stderr = _Tee(sys.stderr, log, keep_redraws=False)
        return self

    def __exit__(self, *exc) -> bool:
        sys.stdout, sys.stderr = self._saved
        if self._own is not None:
            self._own.close()
        return False

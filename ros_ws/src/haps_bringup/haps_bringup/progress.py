"""A one-line progress display for long runs (stderr): redrawn in place on a terminal, a line
every few seconds otherwise (CI logs), and a final line when done."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

Fields = Callable[[], dict[str, str]]


class ProgressLine:
    def __init__(
        self,
        enabled: bool = True,
        stream: TextIO | None = None,
        log_period_s: float = 10.0,
        redraw_period_s: float = 0.25,
    ):
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.interactive = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period_s = redraw_period_s if self.interactive else log_period_s
        self._last = -float("inf")
        self._width = 0
        self._start = time.monotonic()

    @staticmethod
    def render(fields: dict[str, str], elapsed_s: float) -> str:
        return f"[{elapsed_s:6.1f} s] " + " | ".join(f"{k} {v}" for k, v in fields.items())

    def update(self, fields: Fields, force: bool = False) -> None:
        """Redraw if due; ``fields`` is called only then (the caller's loop runs every executor turn)."""
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < self.period_s):
            return
        self._last = now
        text = self.render(fields(), now - self._start)
        if self.interactive:
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self, fields: Fields) -> None:
        self.update(fields, force=True)
        if self.enabled and self.interactive:
            self.stream.write("\n")
            self.stream.flush()

"""A minimal progress display on stderr (no dependency): a bar for loops, a line per stage."""

from __future__ import annotations

import os
import sys
import time
from typing import Optional, TextIO


def enabled(progress: Optional[bool]) -> bool:
    """``progress`` if given, else on when stderr is a terminal and PTCOUPLING_QUIET is unset."""
    if progress is not None:
        return bool(progress)
    return sys.stderr.isatty() and not os.environ.get("PTCOUPLING_QUIET")


class Progress:
    """``with Progress("direct solve", total=F, enabled=...) as bar: bar.update()``."""

    def __init__(self, label: str, total: Optional[int] = None, enabled: bool = False,
                 stream: Optional[TextIO] = None) -> None:
        self.label = label
        self.total = total
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self._start = time.perf_counter()
        self._last = 0.0

    def __enter__(self) -> "Progress":
        self._start = time.perf_counter()
        if self.enabled and self.total is None:
            self._write(f"{self.label} ...", end="\n")
        return self

    def stage(self, text: str) -> None:
        """One line for a step of unknown length."""
        if self.enabled:
            self._write(f"{self.label}: {text} ({time.perf_counter() - self._start:.1f} s)", end="\n")

    def update(self, steps: int = 1) -> None:
        self.done += steps
        if not self.enabled or self.total is None:
            return
        now = time.perf_counter()
        if now - self._last < 0.2 and self.done < self.total:
            return
        self._last = now
        width = 30
        frac = self.done / max(self.total, 1)
        bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
        elapsed = now - self._start
        eta = elapsed / frac - elapsed if frac > 0 else float("nan")
        self._write(f"\r{self.label} [{bar}] {self.done}/{self.total} {elapsed:.1f} s (eta {eta:.0f} s)", end="")

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            elapsed = time.perf_counter() - self._start
            if self.total is not None:
                self._write(f"\r{self.label}: {self.done}/{self.total} done in {elapsed:.1f} s" + " " * 30, end="\n")
            else:
                self._write(f"{self.label}: done in {elapsed:.1f} s", end="\n")

    def _write(self, text: str, end: str) -> None:
        self.stream.write(text + end)
        self.stream.flush()

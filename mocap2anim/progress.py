"""A progress bar for long work: frames done, frames per second, time left.

Drawn on stderr only when stderr is a terminal; silent in CI, in pipes and in log files.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Count work items and redraw one terminal line at most ten times a second.

    Parameters
    ----------
    label : str
        What is being done, e.g. ``"track"``.
    total : int or None
        Expected number of items, if known (time left is shown only then).
    unit : str
        Name of an item, e.g. ``"frames"``.
    stream : text stream
        Where to draw (default stderr).
    enabled : bool, optional
        Force on or off; default: on when ``stream`` is a terminal and ``CI`` is not set.
    """

    def __init__(self, label: str, total: int | None = None, unit: str = "frames",
                 stream: TextIO | None = None, enabled: bool | None = None):
        self.label, self.total, self.unit = label, total, unit
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)()) and not os.environ.get("CI")
        self.enabled = enabled
        self.done = 0
        self._start = time.perf_counter()
        self._last_draw = 0.0

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.enabled:
            now = time.perf_counter()
            if now - self._last_draw >= 0.1:
                self._last_draw = now
                self._draw(now)

    @property
    def rate(self) -> float:
        """Items per second so far."""
        elapsed = time.perf_counter() - self._start
        return self.done / elapsed if elapsed > 0 else 0.0

    def _draw(self, now: float) -> None:
        rate = self.rate
        if self.total:
            frac = min(1.0, self.done / self.total)
            width = 24
            bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
            left = max(0.0, (self.total - self.done) / rate) if rate > 0 else float("nan")
            text = (f"{self.label} [{bar}] {self.done}/{self.total} {self.unit} {frac:4.0%} "
                    f"{rate:7.1f} {self.unit}/s {_clock(left)} left")
        else:
            text = f"{self.label} {self.done} {self.unit} {rate:7.1f} {self.unit}/s"
        self.stream.write("\r" + text + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self._draw(time.perf_counter())
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _clock(seconds: float) -> str:
    if seconds != seconds:  # NaN
        return "--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"

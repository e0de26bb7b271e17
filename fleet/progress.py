"""Progress of long work on the console: a line after about a second of work, then one per update.

Designs call :class:`DesignProgress` once per Newton iteration; nothing is printed for work that
ends within :data:`QUIET_FOR` seconds, and nothing at all with ``enabled=False`` (``--quiet``).
"""

from __future__ import annotations

import sys
import time

#: s of work before the first progress line
QUIET_FOR = 1.0


class DesignProgress:
    """``progress(iteration, J, relative gradient norm, seconds)`` of a structured design, on stderr."""

    def __init__(self, label: str, enabled: bool = True, stream=None):
        self.label, self.enabled = label, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.shown = False

    def __call__(self, iteration: int, cost: float, relative: float, seconds: float) -> None:
        if not self.enabled or time.perf_counter() - self.t0 < QUIET_FOR:
            return
        live = self.stream.isatty()
        text = (f"designing {self.label}: iteration {iteration}, J = {cost:.6g}, "
                f"relative gradient {relative:.2e}, {seconds:.1f} s")
        self.stream.write(("\r" + text + "\033[K") if live else text + "\n")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown and self.stream.isatty():
            self.stream.write("\n")
            self.stream.flush()

"""Progress of long work on the console, one convention for every command (on stderr).

* On a terminal: a tqdm bar (redrawn in place), shown once the work has lasted ``delay`` seconds.
* Anywhere else (a pipe, a log file, CI): one line every :data:`LINE_EVERY` seconds
  (``$HELILAB_PROGRESS_EVERY`` changes it), e.g.
  ``sweep liu2006_elevation_step: 12/40 scenario (30 %), 14 s, about 33 s left``, and a last line
  when the work ends, so a log shows that a long run is alive without filling with redraws;
  nothing at all for work that ends within :data:`LINE_EVERY` seconds.
* ``enabled=False`` / ``disable=True`` (``--quiet``): nothing.

:func:`bar` takes tqdm's arguments (``total``, ``desc``, ``unit``, ``disable``, ``delay``, ...).
:func:`compile_note` prints the one-line note before the simulator's kernels are compiled for the
first time (a cold kernel cache), and :class:`DesignProgress` the lines of a structured design.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable
from typing import Any, TextIO

#: s of work before the first progress line
QUIET_FOR = 1.0
#: environment variable: s between two progress lines when stderr is not a terminal (default LINE_EVERY)
EVERY_ENV = "HELILAB_PROGRESS_EVERY"
#: s between two progress lines when stderr is not a terminal
LINE_EVERY = 5.0


def line_every() -> float:
    """s between two progress lines off a terminal: ``$HELILAB_PROGRESS_EVERY`` if it is a number >= 0."""
    try:
        value = float(os.environ.get(EVERY_ENV, LINE_EVERY))
    except ValueError:
        return LINE_EVERY
    return value if value >= 0 else LINE_EVERY
#: s the first compile of the simulator's kernels takes (measured: 12.8 s of CPU with a cold numba and
#: kernel cache, docs/performance.md; longer in wall time on a loaded machine)
COMPILE_SECONDS = 15


def _count(value: float) -> str:
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"


class LineProgress:
    """The non-terminal half of :func:`bar`: tqdm's ``update``/``n``/``set_postfix_str``/``close``, as lines."""

    def __init__(self, iterable: Iterable | None = None, total: float | None = None, desc: str = "",
                 unit: str = "it", stream: TextIO | None = None, every: float | None = None):
        self.iterable, self.desc, self.unit = iterable, desc, unit.strip()
        self.every = line_every() if every is None else every
        self.total = total if total is not None or iterable is None or not hasattr(iterable, "__len__") \
            else len(iterable)
        self.stream = stream or sys.stderr
        self.n: float = 0
        self.postfix = ""
        self.t0 = self.last = time.monotonic()
        self.shown = False

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.update(1)

    def text(self, now: float) -> str:
        elapsed = now - self.t0
        done = f"{_count(self.n)}/{_count(self.total)} {self.unit}" if self.total else f"{_count(self.n)} {self.unit}"
        parts = [done + (f" ({100.0 * self.n / self.total:.0f} %)" if self.total else ""), f"{elapsed:.0f} s"]
        if self.total and 0 < self.n < self.total:
            parts.append(f"about {elapsed * (self.total - self.n) / self.n:.0f} s left")
        if self.postfix:
            parts.append(self.postfix)
        return f"{self.desc}: " + ", ".join(parts)

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text + "\n")
            self.stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: progress is never worth failing the work for
            pass

    def update(self, n: float = 1) -> None:
        self.n += n
        now = time.monotonic()
        finished = self.total is not None and self.n >= self.total  # close() writes that line
        if now - self.last >= self.every and n and not finished:
            self.last, self.shown = now, True
            self._write(self.text(now))

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        self.postfix = text

    def close(self) -> None:
        if self.shown:
            self._write(self.text(time.monotonic()) + ", done" if not self.total or self.n >= self.total
                        else self.text(time.monotonic()))
            self.shown = False

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bar(iterable: Iterable | None = None, *, total: float | None = None, desc: str = "", unit: str = "it",
        disable: bool = False, stream: TextIO | None = None, **tqdm_options: Any):
    """A progress bar of the module's convention: tqdm (with ``tqdm_options``) on a terminal, else
    :class:`LineProgress`; a disabled tqdm (which shows nothing) with ``disable``."""
    from tqdm import tqdm

    stream = stream or sys.stderr
    if disable or _isatty(stream):
        return tqdm(iterable, total=total, desc=desc, unit=unit, disable=disable, file=stream, **tqdm_options)
    return LineProgress(iterable, total, desc, unit, stream)


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def compile_note(cold: bool, enabled: bool = True, stream: TextIO | None = None) -> bool:
    """Print ``compiling the simulator (first run only, about N s)`` when ``cold`` (the kernels are not
    in the cache yet, :func:`fleet.sim.dispatch.kernels_cold`) and ``enabled``; returns whether it did."""
    if not (cold and enabled):
        return False
    stream = stream or sys.stderr
    try:
        stream.write(f"compiling the simulator (first run only, about {COMPILE_SECONDS} s; later runs load it "
                     "from the kernel cache)\n")
        stream.flush()
    except (OSError, ValueError):
        return False
    return True


class DesignProgress:
    """``progress(iteration, J, relative gradient norm, seconds)`` of a structured design, on stderr:
    nothing for designs that end within :data:`QUIET_FOR` s; then a line redrawn in place on a
    terminal, else one line every :data:`LINE_EVERY` s."""

    def __init__(self, label: str, enabled: bool = True, stream=None):
        self.label, self.enabled = label, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.last = -LINE_EVERY
        self.shown = False

    def __call__(self, iteration: int, cost: float, relative: float, seconds: float) -> None:
        now = time.perf_counter()
        if not self.enabled or now - self.t0 < QUIET_FOR:
            return
        live = _isatty(self.stream)
        if not live and now - self.last < line_every():
            return
        self.last = now
        text = (f"designing {self.label}: iteration {iteration}, J = {cost:.6g}, "
                f"relative gradient {relative:.2e}, {seconds:.1f} s")
        self.stream.write(("\r" + text + "\033[K") if live else text + "\n")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown and _isatty(self.stream):
            self.stream.write("\n")
            self.stream.flush()

"""Ctrl-C (SIGINT) and SIGTERM while a command flies a run and then writes what it recorded.

The first SIGINT raises KeyboardInterrupt, as Python's default handler does (the simulation then
keeps the chunks it flew; a bus run installs its own handlers while it flies and publishes ABORT);
from that moment on, and once the run is over (:meth:`Interrupts.writing`, entered by
:class:`Flown` the moment its backend returns), every further SIGINT and SIGTERM is only counted.
So a second Ctrl-C never cuts the clean-up or the writing short: ``report.json`` (marked
``interrupted`` when the first one ended the run) and ``log.npz`` are written whole, each to a
temporary name and renamed (:func:`fleet.output.atomic`), and the command exits 130. The handlers
are re-entrant: they only count (and the first raises). What the command still does after a signal
is said on stderr (:meth:`Interrupts.announce`: ``fleet run: interrupted: writing report.json,
log.npz ...``), and said again at every further signal. A command that flies several runs goes
back to the first phase between them (:meth:`Interrupts.flying`) as long as no signal came.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupts:
    """``with Interrupts() as guard:`` ... ``guard.writing()`` ...: see the module docstring."""

    def __init__(self) -> None:
        self.count = 0  # signals received
        self._previous: dict[int, object] = {}
        self._counting = False
        self.doing = ""  # what the command does after a signal, for the lines on stderr

    def __enter__(self) -> "Interrupts":
        if threading.current_thread() is threading.main_thread():
            self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._first)
        return self

    def writing(self) -> None:
        """From now on SIGINT and SIGTERM are counted, never raised (idempotent)."""
        if self._counting or threading.current_thread() is not threading.main_thread():
            return
        self._counting = True
        for sig in SIGNALS:
            previous = signal.signal(sig, self._count)
            self._previous.setdefault(sig, previous)

    def flying(self) -> None:
        """The next SIGINT raises KeyboardInterrupt again (a further run flies), unless a signal came."""
        if self.count or not self._counting or threading.current_thread() is not threading.main_thread():
            return
        self._counting = False
        signal.signal(signal.SIGINT, self._first)
        signal.signal(signal.SIGTERM, self._previous.get(signal.SIGTERM, signal.SIG_DFL))

    def announce(self, doing: str, interrupted: bool = False) -> None:
        """``doing`` is what the command does now; said on stderr (``interrupted: DOING``) if a signal came
        (here, or one a backend's own handlers took: ``interrupted``), else at the next one."""
        self.doing = doing
        if self.count or interrupted:
            _say(f"interrupted: {doing}")

    def _first(self, signum: int, frame: object) -> None:
        self.count += 1
        if not self._counting:
            self.writing()
            raise KeyboardInterrupt

    def _count(self, signum: int, frame: object) -> None:
        self.count += 1
        if self.doing:
            _say(f"interrupted{' again' if self.count > 1 else ''}: still {self.doing}; the command exits when "
                 "that is done")

    def __exit__(self, *exc: object) -> None:
        """The previous handlers back, unless a signal came: the command then exits 130, and one more
        Ctrl-C on its way out (the interpreter's shutdown resets Python handlers to the default, death
        by SIGINT: status -2) must not change that, so SIGINT and SIGTERM are ignored from here on."""
        for sig, handler in self._previous.items():
            signal.signal(sig, signal.SIG_IGN if self.count else handler)
        self._previous = {}


_saying = False  # a line is being written to stderr (by the main thread: the handlers run there)


def _say(text: str) -> None:
    """``text`` on stderr, after the command's name. A signal whose handler comes while a line is being
    written (signals faster than a slow stderr takes a line) is counted and says nothing: a handler
    that printed in its turn could be interrupted again, one frame deeper each time, until
    RecursionError."""
    global _saying
    from .commands import common  # its PREFIX names the command once the command line is parsed

    if _saying:
        return
    _saying = True
    try:
        print(f"{common.PREFIX}: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):  # stderr closed: the signal is still only counted
        pass
    finally:
        _saying = False


class Flown:
    """A backend (:class:`fleet.backend.Backend`) whose :meth:`fly` enters ``guard``'s writing phase
    as soon as the wrapped backend returns (or raises), and then hands the log to ``then`` (if given:
    ``fleet run`` starts writing log.npz there, while the report is computed)."""

    def __init__(self, backend, guard: Interrupts, then: Callable[[Any], None] | None = None) -> None:
        self.backend, self.guard, self.name, self.then = backend, guard, backend.name, then

    def fly(self, *args, **kwargs):
        try:
            log = self.backend.fly(*args, **kwargs)
        finally:
            self.guard.writing()
        if self.then is not None:
            self.then(log)
        return log

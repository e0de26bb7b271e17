"""The dashboard's link to the bus: it serves its page at once and reaches the router in the
background, retrying until it is there (a dashboard may be started before the router).

:class:`BusLink` stands for the :class:`~.bus_tap.BusTap` the page server and the stop use
(``fleet``, ``seq``, ``state``, :meth:`since`, :meth:`stop`): before the router lets it in, the
state says ``bus: {"connected": false, "endpoints", "error"}`` (why, from
:func:`fleet.bus.refusal.diagnose`), no frame comes and the stop answers that nothing could be
sent; once in, everything is the tap's, with ``bus.connected`` true.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Sequence

import zenoh

from ..bus.refusal import diagnose
from ..bus.security import secure_endpoints
from ..bus.session import open_session
from .bus_tap import BusTap

RETRY = 1.0  # s between two attempts to open the session
NOTICE = 3.0  # s of failed attempts before the terminal is told why (once)


class BusLink:
    """A :class:`BusTap` on a client session of ``connect``, opened by a background thread."""

    def __init__(self, connect: Sequence[str], fleet: str = "*", rate: float = 30.0, security=None,
                 lowlatency: bool = True, say: Callable[[str], None] | None = None):
        self.connect, self.fleet, self.rate = list(connect), fleet, rate
        self.security, self.lowlatency = security, lowlatency
        self.say = say or (lambda text: print(f"fleet dashboard: {text}", file=sys.stderr, flush=True))
        self.tap: BusTap | None = None
        self.session: zenoh.Session | None = None
        self.error = ""
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dashboard-connect", daemon=True)

    # the page server's and the stop's view (BusTap's interface)
    @property
    def seq(self) -> int:
        return self.tap.seq if self.tap else 0

    @property
    def state(self) -> dict:
        bus = {"connected": self.tap is not None, "endpoints": self.connect, "error": self.error}
        return {**self.tap.state, "bus": bus} if self.tap else {"seq": 0, "bus": bus}

    def since(self, seq: int, until: int | None = None) -> tuple[list[dict], int]:
        return self.tap.since(seq, until) if self.tap else ([], 0)

    def stop(self) -> dict:
        if self.tap is None:
            return {"sent": [], "failed": [{"fleet": "*", "run": 0, "error": f"not connected to the bus at "
                                            f"{', '.join(self.connect)}: {self.error or 'still trying'}"}],
                    "skipped": []}
        return self.tap.stop()

    # lifecycle
    def start(self) -> None:
        self.say(f"trying to reach the bus at {', '.join(self.connect)}")
        self._thread.start()

    def _run(self) -> None:
        t0, told = time.monotonic(), False
        while not self._closed.is_set():
            try:
                session = open_session(connect=self.connect, mode="client", security=self.security,
                                       lowlatency=self.lowlatency)
            except ConnectionError:
                self.error = diagnose(secure_endpoints(self.connect, self.security), self.security)
                if not told and time.monotonic() - t0 >= NOTICE:
                    told = True
                    self.say(f"cannot reach the bus: {self.error}; still trying every {RETRY:g} s "
                             "(the page says so too)")
                self._closed.wait(RETRY)
                continue
            except Exception as exc:  # noqa: BLE001 - a configuration zenoh refuses: said, not retried
                self.error = f"{type(exc).__name__}: {exc}"
                self.say(f"cannot open a session to {', '.join(self.connect)}: {exc}")
                return
            if self._closed.is_set():
                session.close()
                return
            self.session, self.error = session, ""
            tap = BusTap(session, self.fleet, self.rate)
            tap.start()
            self.tap = tap
            self.say(f"connected to the bus at {', '.join(self.connect)}")
            return

    def close(self) -> None:
        self._closed.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        if self.tap is not None:
            self.tap.close()
        if self.session is not None:
            with contextlib.suppress(Exception):
                self.session.close()

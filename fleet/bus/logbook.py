"""The run's log lines from the bus (``<vehicle>/log``), bounded per vehicle and per run.

Log text is what rigs and agents say about refusals, aborts and drops; any session that may
publish there can also send megabytes of it, or bytes that are not text. A :class:`LogBook`
keeps valid UTF-8 lines, each cut to :data:`LINE_BYTES`, at most :data:`VEHICLE_LINES` lines and
:data:`VEHICLE_BYTES` per vehicle and :data:`RUN_BYTES` per run (what ``report.json`` holds under
``bus_messages``); everything else is dropped and counted (``encoding``, ``log-excess``).
"""

from __future__ import annotations

from collections import Counter

from ..wire import DropCounter

LINE_BYTES = 2000
VEHICLE_LINES = 100
VEHICLE_BYTES = 32 * 1024
RUN_BYTES = 256 * 1024


class LogBook:
    def __init__(self, drops: DropCounter):
        self.drops = drops
        self.lines: list[str] = []
        self.lines_of: Counter[str] = Counter()
        self.bytes_of: Counter[str] = Counter()
        self.bytes = 0

    def add(self, vehicle: str, raw: bytes) -> str | None:
        """File one line of ``vehicle``; returns the text kept, or None (dropped and counted)."""
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            self.drops.drop("encoding", f"log of {vehicle}: not UTF-8 text")
            return None
        if len(raw) > LINE_BYTES:
            text = raw[:LINE_BYTES].decode("utf-8", "ignore") + f" [... cut, {len(raw)} bytes]"
        size = len(text.encode())
        if self.lines_of[vehicle] >= VEHICLE_LINES or self.bytes_of[vehicle] + size > VEHICLE_BYTES \
                or self.bytes + size > RUN_BYTES:
            self.drops.drop("log-excess", f"log of {vehicle}: beyond the bounds of the run's log")
            return None
        self.lines_of[vehicle] += 1
        self.bytes_of[vehicle] += size
        self.bytes += size
        self.lines.append(text)
        return text

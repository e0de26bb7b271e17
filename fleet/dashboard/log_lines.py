"""Bus log lines as a person reads them: ``{"time": "10:02:03", "text": ...}``.

Rigs and agents write lines such as ``rig heli1: landed (run completed), descent 0.42 s``; some
arrive with their sender's prefix twice (``rig heli1: rig heli1: ...``, a prefix added on the way),
typed safety events or settings as JSON, times as seconds since the epoch. :func:`tidy` says each once, an
event in words, a time as a wall-clock time (the dashboard host's local time, ``HH:MM:SS``).
"""

from __future__ import annotations

import json
import re
import time

_DOUBLED = re.compile(r"^((?:[A-Za-z]+ )?[A-Za-z0-9_+-]+): (?:\1: )+")
_EPOCH = re.compile(r"\b(1[5-9]\d{8}|2\d{9})(\.\d+)?\b")  # 2017 to 2033, s since the epoch
_EVENT_FIELDS = ("reason", "landed", "descent_s")
_JSON_TAIL = re.compile(r": (\{.*\})$")


def clock(wall: float) -> str:
    """``HH:MM:SS`` of ``wall`` (s since the epoch) in the local time."""
    return time.strftime("%H:%M:%S", time.localtime(wall))


def tidy(text: str, wall: float | None = None) -> dict:
    """One log line: its ``time`` (``wall``, or the first epoch time in it, else None) and ``text``."""
    text = text.strip()
    event = _event(text)
    if event is not None:
        text, wall = event[0], event[1] if wall is None else wall
    text = _DOUBLED.sub(r"\1: ", text)

    def epoch(match: re.Match) -> str:
        nonlocal wall
        value = float(match.group(0))
        wall = value if wall is None else wall
        return clock(value)

    text = _EPOCH.sub(epoch, _JSON_TAIL.sub(_words, text))
    return {"time": clock(wall) if wall is not None else None, "text": text}


def _words(match: re.Match) -> str:
    """A JSON object at the end of a line (``host settings: {"affinity": ...}``) as ``key value, ...``."""
    try:
        doc = json.loads(match.group(1))
    except ValueError:
        return match.group(0)
    if not isinstance(doc, dict):
        return match.group(0)
    return ": " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in doc.items())


def _event(text: str) -> tuple[str, float | None] | None:
    """A typed event's JSON line (:mod:`fleet.bus.events`) in words, and its wall time if it has one."""
    if not text.startswith("{"):
        return None
    try:
        doc = json.loads(text)
    except ValueError:
        return None
    if not isinstance(doc, dict):
        return None
    who = doc.get("vehicle", "?")
    kind = str(doc.get("kind", "message")).replace("_", " ")
    parts = []
    for key in _EVENT_FIELDS:
        value = doc.get(key)
        if value is None:
            continue
        if key == "landed":
            parts.append("landed" if value else "NOT landed")
        elif key == "descent_s":
            parts.append(f"descent {float(value):.2f} s")
        else:
            parts.append(str(value))
    rest = {k: v for k, v in doc.items() if k not in ("vehicle", "kind", "wall", *_EVENT_FIELDS)
            and isinstance(v, (str, int, float, bool))}
    words = f"{who}: {kind}" + (f" ({', '.join(parts)})" if parts else "")
    if not doc.get("kind"):
        words += " " + ", ".join(f"{k} {v}" for k, v in list(rest.items())[:8])
    wall = doc.get("wall")
    return words, float(wall) if isinstance(wall, (int, float)) else None

"""A finished run's log in the dashboard's own message shapes (``fleet dashboard DIR``).

The log is cut into :data:`BUCKETS` intervals of equal length; each becomes one frame with the
min / max / last of every signal per vehicle, exactly as the live tap sends them, so the page
draws a log with the same code as a live run. The state message comes from ``report.json``
(status, the rigs' typed ``safety_events``) and the per-tick timing of bus runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import vehicles
from ..runfolder import RunFolder, read_run
from .bus_tap import bounded, cut, finite, link_health
from .log_lines import tidy

BUCKETS = 1500
LOG_LINES = 500  # the last bus messages of a report shown (each cut like the live log's lines)


def log_view(directory: str | Path) -> dict:
    """``{"frames": [...], "state": {...}, "title": ...}`` of the run folder ``directory``."""
    run = read_run(directory)
    return finite({"frames": frames(run), "state": state(run), "title": f"{run.meta.get('experiment')} "
                   f"({run.meta.get('strategy')}) from {run.path}"})


def _key(run: RunFolder, i: int) -> str:
    return f"{run.meta.get('experiment', 'run')}/{run.vehicles[i]}"


def frames(run: RunFolder) -> list[dict]:
    a = run.arrays
    T = run.ticks
    if T == 0:
        return []
    starts = np.unique(np.linspace(0, T, min(BUCKETS, T), endpoint=False).astype(int))
    ends = np.append(starts[1:], T) - 1
    per_vehicle = []
    for i in range(len(run.vehicles)):
        groups = {"z": a["z"][:, i], "c": a["c"][:, i], "u": a["u"][:, i, : len(run.inputs(i))],
                  "x": a["x"][:, i, : len(run.states(i))]}
        per_vehicle.append({name: (np.minimum.reduceat(v, starts, axis=0).tolist(),
                                   np.maximum.reduceat(v, starts, axis=0).tolist(), v[ends].tolist())
                            for name, v in groups.items()})
    out = []
    t = a["t"].tolist()
    for b, (s, e) in enumerate(zip(starts.tolist(), ends.tolist())):
        frame = {}
        for i, groups in enumerate(per_vehicle):
            frame[_key(run, i)] = {"t": t[e], "t0": t[s], "tick": e, "n": e - s + 1,
                                   **{name: {"min": lo[b], "max": hi[b], "last": last[b]}
                                      for name, (lo, hi, last) in groups.items()}}
        out.append(frame)
    return out


def state(run: RunFolder) -> dict:
    report = run.report or {}
    status = report.get("status", run.meta.get("status", "?"))
    doc_run = _experiment_run(run)
    ticks = int(round(doc_run["duration"] * doc_run["control_rate"])) + 1 if doc_run else run.ticks
    messages = report.get("bus_messages")
    messages = messages if isinstance(messages, list) else []
    safe = _safe_events(report)
    timing = report.get("timing") or {}
    vehicles_out = {}
    for i, vid in enumerate(run.vehicles):
        vtype = vehicles.get_type(run.meta["types"][i])
        limits = run.input_limits(i)
        info = {"type": vtype.name, "outputs": run.labels("z", i), "output_units": run.output_units(i),
                "inputs": run.inputs(i), "input_units": run.units("u", i),
                "states": run.states(i), "state_units": run.units("x", i),
                "lower": limits[0] if limits else None, "upper": limits[1] if limits else None}
        rows = (np.stack([np.where(np.isfinite(run.timing["latency"][:, i]), run.timing["latency"][:, i], np.inf),
                          run.timing["miss"][:, i]], axis=1) if run.timing else [])
        link = link_health([rows], 0.0) if len(rows) else None
        if link:
            link["window_s"] = None  # the whole run
        vehicles_out[_key(run, i)] = {
            "fleet": run.meta.get("experiment"), "id": vid, "index": i, "info": info,
            "status": {"run": {"code": status.split(":")[0], "tick": run.ticks - 1}}, "safe": safe.get(vid),
            "reason": status if ":" in status else "",
            "samples": run.ticks, "tick": run.ticks - 1, "progress": run.ticks / ticks if ticks else None,
            "link": link, "replay": False, "metrics": _report_metrics(report, i, run),
            "rate_hz": doc_run["control_rate"] if doc_run else None,
        }
    fleet = run.meta.get("experiment", "run")
    return {"vehicles": vehicles_out, "rigs": [],
            "fleets": {fleet: {"name": fleet, "replay": False, "phase": "finished", "run": None,
                               "control": status.split(":")[0], "mode": timing.get("mode", "simulation"),
                               "ticks": ticks, "strategy": str(run.meta.get("strategy") or ""),
                               "duration": doc_run["duration"] if doc_run else (float(run.arrays["t"][-1]) if run.ticks else None),
                               "log": [tidy(cut(m if isinstance(m, str) else json.dumps(m, default=str)))
                                       for m in [report.get("message", ""), *messages[-LOG_LINES:]] if m]}},
            "report": {"status": status, "message": report.get("message", ""), "timing": timing or None},
            "drops": report.get("bus_drops", {})}


def _experiment_run(folder: RunFolder) -> dict | None:
    try:
        run = folder.experiment_doc["run"]  # bounded; RunFolderError names a damaged experiment.yaml
        return {"duration": float(run["duration"]), "control_rate": float(run["control_rate"])}
    except (KeyError, TypeError, ValueError):
        return None


def _safe_events(report: dict) -> dict[str, dict]:
    """The rigs' typed ``safe_state`` events, by vehicle, from a report's ``safety_events``."""
    events = report.get("safety_events")
    if not isinstance(events, dict):
        return {}
    return {str(vid): bounded(kinds["safe_state"]) for vid, kinds in events.items()
            if isinstance(kinds, dict) and isinstance(kinds.get("safe_state"), dict)}



def _report_metrics(report: dict, i: int, run: RunFolder) -> dict | None:
    """Vehicle i's tracking metrics from ``report.json``, in the live tap's shape (``BusTap``'s ``metrics``)."""
    try:
        outputs = report["vehicles"][i]["outputs"]
        out = {name: {"unit": o.get("unit"), "l2": report["errors"][name][i], "final_error": o.get("final_error"),
                      "step_response": o.get("step_response")} for name, o in outputs.items()}
    except (KeyError, IndexError, TypeError):
        return None
    t = run.arrays["t"]
    return {"since": float(t[0]) if t.size else 0.0, "until": float(t[-1]) if t.size else 0.0, "outputs": out}

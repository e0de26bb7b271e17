"""Reading a finished run folder (simulation or bus): the arrays of ``log.npz`` with their
labels and units, ``report.json``, and for bus runs the per-tick timing of ``bus/truth.chunks``.

Shared by ``fleet export``, ``fleet replay`` and ``fleet dashboard DIR``. The arrays are
exactly those of ``log.npz`` (see :mod:`fleet.output`: SI units, radians; ``r``, ``z``, ``c``,
``xi`` deviations from trim, ``x``, ``u`` absolute, NaN padding of ``x`` and ``u`` for vehicles
with fewer states or inputs than the widest one).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import vehicles
from vehicles.errors import UserError

#: the arrays of log.npz, in file order
ARRAYS = ("t", "r", "z", "c", "x", "u", "xi")
#: per-tick timing of a bus run, (T, N) each: latency state->cmd s (inf: lost), tick jitter s, miss 0/1
TIMING = ("latency", "jitter", "miss")


class RunFolderError(UserError, ValueError):
    """A folder that is not a readable run folder; the message names the file."""


@dataclass
class RunFolder:
    """One run as written by ``fleet run`` (or rebuilt by ``fleet report``)."""

    path: Path
    arrays: dict[str, np.ndarray]  # ARRAYS -> array, exactly as in log.npz
    meta: dict  # the JSON meta of log.npz
    report: dict | None  # report.json, None if absent
    timing: dict[str, np.ndarray] = field(default_factory=dict)  # TIMING -> (T, N), bus runs only

    @property
    def vehicles(self) -> list[str]:
        return list(self.meta["vehicles"])

    @property
    def outputs(self) -> list[str]:
        return list(self.meta["outputs"])

    @property
    def ticks(self) -> int:
        return int(self.arrays["t"].size)

    def states(self, i: int) -> list[str]:
        return list(self.meta["states"][i])

    def inputs(self, i: int) -> list[str]:
        return list(self.meta["inputs"][i])

    def output_units(self, i: int) -> list[str]:
        """Units of vehicle i's performance outputs (SI), from its vehicle type."""
        return [s.unit for s in vehicles.get_type(self.meta["types"][i]).outputs]

    def labels(self, name: str, i: int) -> list[str]:
        """Column names of array ``name`` for vehicle ``i`` (without the NaN padding)."""
        if name == "x":
            return self.states(i)
        if name == "u":
            return self.inputs(i)
        if name == "r":
            return self.outputs  # the reference is named by the experiment's channels (the leader's outputs)
        return [s.name for s in vehicles.get_type(self.meta["types"][i]).outputs]  # z, c, xi: its own outputs

    def units(self, name: str, i: int) -> list[str]:
        """Units of the columns :meth:`labels` names."""
        if name == "x":
            return list(self.meta["state_units"][i])
        if name == "u":
            return list(self.meta["input_units"][i])
        return self.output_units(0 if name == "r" else i)

    def input_limits(self, i: int) -> tuple[list[float], list[float]] | None:
        """Actuator limits (lower, upper) of vehicle i in input units, from experiment.yaml; None if unknown."""
        doc = _experiment_doc(self.path)
        try:
            vtype = vehicles.get_type(self.meta["types"][i])
            params = doc["fleet"][i]["params"]
            lo, hi = vtype.input_limits(vtype.make_params([params]))
            return lo[0].tolist(), hi[0].tolist()
        except (KeyError, IndexError, TypeError, ValueError):
            return None

    @property
    def start_wall(self) -> float | None:
        """Wall-clock start of a bus run (s since the epoch, from bus/run.json); None for simulations."""
        try:
            return float(json.loads((self.path / "bus" / "run.json").read_text())["started"])
        except (OSError, ValueError, KeyError):
            return None


def read_run(path: str | Path) -> RunFolder:
    """Read ``path/log.npz`` (and ``report.json``, ``bus/truth.chunks`` when present)."""
    path = Path(path)
    npz = path / "log.npz"
    if not npz.is_file():
        raise RunFolderError(f"{path}: no log.npz (is this an output directory of fleet run? "
                             "after a crash, 'fleet report DIR' rebuilds it)")
    try:
        with np.load(npz) as data:
            missing = [a for a in (*ARRAYS, "meta") if a not in data.files]
            if missing:
                raise RunFolderError(f"{npz}: missing arrays {', '.join(missing)}")
            arrays = {a: np.asarray(data[a]) for a in ARRAYS}
            meta = json.loads(str(data["meta"]))
    except (OSError, ValueError) as exc:
        raise RunFolderError(f"{npz}: not a readable log ({exc})") from None
    for key in ("vehicles", "types", "outputs", "states", "state_units", "inputs", "input_units"):
        if key not in meta:
            raise RunFolderError(f"{npz}: meta has no {key!r}")
    report = None
    if (path / "report.json").is_file():
        try:
            report = json.loads((path / "report.json").read_text())
        except ValueError as exc:
            raise RunFolderError(f"{path / 'report.json'}: not JSON ({exc})") from None
    run = RunFolder(path, arrays, meta, report)
    run.timing = _bus_timing(path, run.ticks)
    return run


def _experiment_doc(path: Path) -> dict:
    import yaml

    try:
        return yaml.safe_load((path / "experiment.yaml").read_text()) or {}
    except (OSError, yaml.YAMLError):
        return {}


def _bus_timing(path: Path, ticks: int) -> dict[str, np.ndarray]:
    """Per-tick latency, jitter and miss flags of a bus run (empty for simulations)."""
    chunks = path / "bus" / "truth.chunks"
    if not chunks.is_file() or not (path / "experiment.yaml").is_file():
        return {}
    from .bus.recorder import TruthTable, read_chunks
    from .experiment import load_experiment

    exp = load_experiment(path / "experiment.yaml")
    table = TruthTable(exp, [])  # ingest only: the design trim is not needed
    for raw in read_chunks(chunks)[0]:
        table.ingest(table.drops.decode(raw))
    return {"latency": table.latency[:ticks].copy(), "jitter": table.jitter[:ticks].copy(),
            "miss": table.miss[:ticks].astype(np.float64)}

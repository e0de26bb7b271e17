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
from typing import TYPE_CHECKING

import numpy as np

import vehicles

from .config import ConfigError
from .config.experiment import MAX_RATE
from .config.yamlfile import MAX_BYTES
from .runlog import LogFileError, read_log_arrays

if TYPE_CHECKING:
    from .experiment import Experiment

#: per-tick timing of a bus run, (T, N) each: latency state->cmd s (inf: lost), tick jitter s, miss 0/1
TIMING = ("latency", "jitter", "miss")


class RunFolderError(ConfigError):
    """A folder that is not a readable run folder; the message names the file."""


@dataclass
class RunFolder:
    """One run as written by ``fleet run`` (or rebuilt by ``fleet report``)."""

    path: Path
    arrays: dict[str, np.ndarray]  # fleet.runlog.LOG_ARRAYS -> array, as in log.npz (float64)
    meta: dict  # the JSON meta of log.npz
    report: dict | None  # report.json, None if absent
    experiment: Experiment | None = None  # experiment.yaml, loaded and checked like any experiment; None if absent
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
        if self.experiment is None:
            return None
        v = self.experiment.vehicles[i]
        lo, hi = v.vtype.input_limits(v.vtype.make_params([v.params]))
        return lo[0].tolist(), hi[0].tolist()

    @property
    def start_wall(self) -> float | None:
        """Wall-clock start of a bus run (s since the epoch, from bus/run.json); None for simulations."""
        file = self.path / "bus" / "run.json"
        try:
            started = json.loads(file.read_text())["started"]
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
            raise RunFolderError(f"{file}: no start time ({type(exc).__name__}: {exc})") from None
        if isinstance(started, bool) or not isinstance(started, (int, float)) or not 0 <= started < 2**63 / 1e9 - 1e9:
            raise RunFolderError(f"{file}: started: expected seconds since the epoch, got {started!r}")
        return float(started)

    @property
    def experiment_doc(self) -> dict:
        """experiment.yaml of the run as validated ({} if absent)."""
        return self.experiment.document if self.experiment is not None else {}

    @property
    def control_rate(self) -> float:
        """Hz: the experiment's run.control_rate, else from the logged times."""
        if self.experiment is not None:
            return self.experiment.run.control_rate
        spacing = float(np.median(np.diff(self.arrays["t"]))) if self.ticks > 1 else 0.0
        if not 1.0 / MAX_RATE <= spacing:
            raise RunFolderError(f"{self.path}: no experiment.yaml, and the logged times give no control rate")
        return 1.0 / spacing


def read_run(path: str | Path) -> RunFolder:
    """Read ``path/log.npz`` (and ``report.json``, ``experiment.yaml``, ``bus/truth.chunks`` when
    present), bounded and checked (:func:`fleet.runlog.read_log_arrays`, :func:`fleet.experiment.load_experiment`);
    :class:`RunFolderError` names the damaged file."""
    path = Path(path)
    npz = path / "log.npz"
    if not npz.is_file():
        raise RunFolderError(f"{path}: no log.npz (is this an output directory of fleet run? "
                             "after a crash, 'fleet report DIR' rebuilds it)")
    try:
        arrays, meta = read_log_arrays(npz)
    except LogFileError as exc:
        raise RunFolderError(str(exc)) from None
    run = RunFolder(path, arrays, meta, _report(path), _experiment(path))
    if run.experiment is not None:
        flown = [(v.id, v.vtype.name) for v in run.experiment.vehicles]
        if flown != list(zip(meta["vehicles"], meta["types"])):
            raise RunFolderError(f"{npz}: logs {', '.join(meta['vehicles'])}, but {path / 'experiment.yaml'} flies "
                                 f"{', '.join(vid for vid, _ in flown)} (not this run's experiment)")
        run.timing = _bus_timing(path, run.experiment, run.ticks)
    return run


#: keys of report.json the readers use, and their types
_REPORT_KEYS = {"status": str, "message": str, "bus_messages": list, "bus_drops": dict, "timing": dict}


def _report(path: Path) -> dict | None:
    """report.json (None if absent), bounded like a configuration file and checked for the keys readers use."""
    file = path / "report.json"
    if not file.is_file():
        return None
    try:
        if file.stat().st_size > MAX_BYTES:
            raise RunFolderError(f"{file}: larger than {MAX_BYTES // 1024**2} MiB; not a report of fleet run")
        report = json.loads(file.read_text())
    except (OSError, ValueError, RecursionError) as exc:
        raise RunFolderError(f"{file}: not JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(report, dict):
        raise RunFolderError(f"{file}: expected a mapping, got {type(report).__name__}")
    for key, kind in _REPORT_KEYS.items():
        if report.get(key) is not None and not isinstance(report[key], kind):
            raise RunFolderError(f"{file}: {key}: expected {kind.__name__}, got {type(report[key]).__name__}")
    if not all(isinstance(m, str) for m in report.get("bus_messages") or []):
        raise RunFolderError(f"{file}: bus_messages: expected a list of texts")
    return report


def _experiment(path: Path) -> Experiment | None:
    """experiment.yaml of the run, loaded as any experiment (bounded, validated, sized); None if absent."""
    from .experiment import ExperimentError, load_experiment

    if not (path / "experiment.yaml").is_file():
        return None
    try:
        return load_experiment(path / "experiment.yaml")
    except ExperimentError as exc:
        raise RunFolderError(str(exc)) from None


def _bus_timing(path: Path, exp: Experiment, ticks: int) -> dict[str, np.ndarray]:
    """Per-tick latency, jitter and miss flags of a bus run (empty for simulations)."""
    chunks = path / "bus" / "truth.chunks"
    if not chunks.is_file():
        return {}
    from .chunks import ChunkFileError
    from .truth import TruthTable, read_truth

    if ticks > exp.run.ticks:
        raise RunFolderError(f"{path / 'log.npz'}: {ticks} ticks, more than the {exp.run.ticks} of its experiment")
    table = TruthTable(exp, [])  # ingest only: the design trim is not needed
    try:
        read_truth(chunks, table)  # (the typed events in it are not timing)
    except ChunkFileError as exc:
        raise RunFolderError(str(exc)) from None
    return {"latency": table.latency[:ticks].copy(), "jitter": table.jitter[:ticks].copy(),
            "miss": table.miss[:ticks].astype(np.float64)}

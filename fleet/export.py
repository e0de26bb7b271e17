"""Exporting a run folder's log to formats other tools open: MCAP, MATLAB .mat, CSV, Parquet.

The values are those of ``log.npz`` unchanged (SI units, radians; ``r``, ``z``, ``c``, ``xi``
deviations from trim, ``x``, ``u`` absolute); bus runs add the per-tick timing of
``bus/truth.chunks`` (latency state->cmd s, ``inf`` = no command within two periods; tick
jitter s; deadline miss 0/1). The layouts are listed in docs/dashboard-export-replay.md ("Exporting logs").

* **mcap** -- one channel per vehicle and array (``/heli1/z``, ``/heli1/x``, ..., ``/reference``,
  ``/heli1/timing``), JSON messages ``{"t", "tick", <label>: value, ...}`` (non-finite values
  as ``null``, numbers padded with spaces to their field's width in a block) with a JSON Schema per
  channel naming the unit of every field; log time = the bus run's start (``bus/run.json``, 0 for
  simulations) + ``t``. A metadata record ``helilab`` holds the log's meta and the report. Written
  a block of ticks at a time by :class:`fleet.mcap_bulk.BulkMcapWriter` (numpy, not a Python call
  per message).
* **mat** -- the arrays under their ``log.npz`` names and shapes (``t`` as a T x 1 column),
  ``units`` (struct of cell arrays shaped like each array's vehicle x column axes), ``labels``
  (vehicles, outputs, states, inputs), ``meta`` (JSON text) and for bus runs ``latency``,
  ``jitter``, ``miss`` (T x N).
* **csv**, **parquet** -- one row per tick; columns ``t``, ``r.<output>``, then per vehicle
  ``<id>.z.<output>``, ``<id>.c.<output>``, ``<id>.x.<state>``, ``<id>.u.<input>``,
  ``<id>.xi.<output>`` (each vehicle's own output names; ``r`` is named by the experiment's channels) (and ``<id>.latency``, ``<id>.jitter``, ``<id>.miss``). CSV headers carry
  the unit in brackets (``heli1.x.elevation [rad]``); Parquet keeps it in each field's metadata
  (``unit``) and the log's meta in the schema metadata (``helilab``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .progress import bar
from .runfolder import TIMING, RunFolder, read_run

FORMATS = ("mcap", "mat", "csv", "parquet")
#: per-vehicle arrays in column order
VEHICLE_ARRAYS = ("z", "c", "x", "u", "xi")
TIMING_UNITS = {"latency": "s", "jitter": "s", "miss": "1"}
#: values converted and written at a time (MCAP, CSV, Parquet): memory stays bounded for any log size
BLOCK_VALUES = 1_000_000


def _blocks(ticks: int, width: int) -> range:
    """First ticks of the blocks of about :data:`BLOCK_VALUES` values (``width`` values per tick)."""
    return range(0, ticks, max(1, BLOCK_VALUES // max(1, width)))


def export(directory: str | Path, fmt: str, out: str | Path | None = None, progress: bool = True) -> Path:
    """Write the log of run folder ``directory`` as ``fmt``; returns the file (default ``DIR/log.<fmt>``).

    The file is written under a temporary name and renamed when complete.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    run = read_run(directory)
    target = Path(out) if out is not None else run.path / f"log.{fmt}"
    partial = target.with_name(target.name + ".part")
    try:
        {"mcap": write_mcap, "mat": write_mat, "csv": write_csv, "parquet": write_parquet}[fmt](run, partial, progress)
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
    return target


# ----------------------------------------------------------------- columns
def columns(run: RunFolder) -> Iterator[tuple[str, str, np.ndarray]]:
    """(name, unit, values (T,)) of every table column, in table order."""
    a = run.arrays
    yield "t", "s", a["t"]
    for j, (name, unit) in enumerate(zip(run.labels("r", 0), run.units("r", 0))):
        yield f"r.{name}", unit, a["r"][:, j]
    for i, vid in enumerate(run.vehicles):
        for array in VEHICLE_ARRAYS:
            for j, (label, unit) in enumerate(zip(run.labels(array, i), run.units(array, i))):
                yield f"{vid}.{array}.{label}", unit, a[array][:, i, j]
        for name in TIMING:
            if name in run.timing:
                yield f"{vid}.{name}", TIMING_UNITS[name], run.timing[name][:, i]


def write_csv(run: RunFolder, path: Path, progress: bool = False) -> None:
    import pyarrow as pa
    import pyarrow.csv as pacsv

    cols = list(columns(run))
    names = [f"{name} [{unit}]" for name, unit, _ in cols]
    schema = pa.schema([pa.field(name, pa.float64()) for name in names])
    with pacsv.CSVWriter(path, schema) as writer:
        for first in (blocks := _blocks(run.ticks, len(cols))):
            writer.write_table(pa.table([values[first:first + blocks.step] for _, _, values in cols], schema=schema))


def write_parquet(run: RunFolder, path: Path, progress: bool = False) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = list(columns(run))
    fields = [pa.field(name, pa.float64(), metadata={"unit": unit}) for name, unit, _ in cols]
    schema = pa.schema(fields, metadata={"helilab": json.dumps(run.meta)})
    with pq.ParquetWriter(path, schema) as writer:
        for first in (blocks := _blocks(run.ticks, len(cols))):
            writer.write_table(pa.table([values[first:first + blocks.step] for _, _, values in cols], schema=schema))


# --------------------------------------------------------------------- mat
def write_mat(run: RunFolder, path: Path, progress: bool = False) -> None:
    from scipy.io import savemat

    N = len(run.vehicles)
    units: dict[str, object] = {"t": "s", "r": _cell([run.units("r", 0)])}
    for array in VEHICLE_ARRAYS:
        units[array] = _cell([run.units(array, i) for i in range(N)], width=run.arrays[array].shape[2])
    data: dict[str, object] = {name: run.arrays[name] for name in ("r", *VEHICLE_ARRAYS)}
    data["t"] = run.arrays["t"].reshape(-1, 1)
    for name in TIMING:
        if name in run.timing:
            data[name] = run.timing[name]
            units[name] = TIMING_UNITS[name]
    data["units"] = units
    data["labels"] = {"vehicles": _cell([run.vehicles]), "outputs": _cell([run.outputs]),
                      "states": _cell([run.states(i) for i in range(N)], width=run.arrays["x"].shape[2]),
                      "inputs": _cell([run.inputs(i) for i in range(N)], width=run.arrays["u"].shape[2])}
    data["meta"] = json.dumps(run.meta)
    with open(path, "wb") as f:
        savemat(f, data, do_compression=True, oned_as="column")


def _cell(rows: list[list[str]], width: int | None = None) -> np.ndarray:
    """A MATLAB cell array of strings (len(rows) x width, '' padding)."""
    width = max(len(r) for r in rows) if width is None else width
    cell = np.empty((len(rows), width), dtype=object)
    cell[:] = ""
    for i, row in enumerate(rows):
        cell[i, : len(row)] = row
    return cell


# -------------------------------------------------------------------- mcap
def mcap_channels(run: RunFolder) -> list[tuple[str, list[str], list[str], np.ndarray]]:
    """(topic, field names, units, values (T, k)) of every MCAP channel."""
    a = run.arrays
    out = [("/reference", run.labels("r", 0), run.units("r", 0), a["r"])]
    for i, vid in enumerate(run.vehicles):
        for array in VEHICLE_ARRAYS:
            labels = run.labels(array, i)
            out.append((f"/{vid}/{array}", labels, run.units(array, i), a[array][:, i, : len(labels)]))
        if run.timing:
            names = [n for n in TIMING if n in run.timing]
            out.append((f"/{vid}/timing", names, [TIMING_UNITS[n] for n in names],
                        np.stack([run.timing[n][:, i] for n in names], axis=1)))
    return out


def json_schema(topic: str, names: list[str], units: list[str]) -> dict:
    props = {"t": {"type": "number", "description": "time since the start of the run, s"},
             "tick": {"type": "integer", "description": "control tick index"}}
    for name, unit in zip(names, units):
        props[name] = {"type": ["number", "null"], "description": f"unit: {unit} (null: not finite)"}
    return {"title": f"helilab{topic.replace('/', '.')}", "type": "object", "properties": props,
            "required": ["t", "tick", *names]}


def write_mcap(run: RunFolder, path: Path, progress: bool = False) -> None:
    from .mcap_bulk import BulkMcapWriter
    from .output import package_version

    t0_ns = int(round((run.start_wall or 0.0) * 1e9))
    t = run.arrays["t"]
    with open(path, "wb") as f:
        writer = BulkMcapWriter(f, library=f"helilab {package_version()}")
        channels = mcap_channels(run)
        for topic, names, units, _ in channels:
            writer.channel(topic, f"helilab{topic.replace('/', '.')}", json.dumps(json_schema(topic, names, units)).encode(),
                           names, metadata={"units": json.dumps(dict(zip(names, units)))})
        with bar(total=t.size, desc="mcap", unit="tick", disable=not progress, delay=1.0, leave=False) as shown:
            starts = _blocks(t.size, sum(2 + values.shape[1] for *_, values in channels))
            for first in starts:
                end = first + starts.step
                writer.add_block(t[first:end], first, t0_ns, [values[first:end] for *_, values in channels])
                shown.update(t[first:end].size)
        writer.add_metadata("helilab", {"meta": json.dumps(run.meta), "report": json.dumps(run.report)})
        writer.finish()

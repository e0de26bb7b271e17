"""MCAP export: fleet.mcap_bulk against the mcap library's own writer, on the same log, in this run.

A 2 s run of the elevation step (three helicopters, 200 Hz) is tiled to ``TICKS`` ticks of real
values (16 channels, one JSON message per tick and channel). Measured, in this process, as wall time
and CPU time (user + system, ``resource.getrusage(RUSAGE_SELF)``; stable on a noisy host):

* the baseline: one ``json.dumps`` and ``mcap.writer.Writer.add_message`` per message (the exporter's
  former way), on the first ``BASELINE_TICKS`` ticks only (it is slow), per message;
* ``fleet.export.write_mcap`` on all ``TICKS`` ticks, per message, and the ratio of CPU per message;
* the machine's floor for the same bytes: ``zstandard.compress`` + ``zlib.crc32`` of the file's
  uncompressed records (what any MCAP writer with zstd chunks and CRCs costs).

Run: ``python3 benchmarks/bench_export.py``.
"""

from __future__ import annotations

import json
import resource
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
TICKS, BASELINE_TICKS = 200_000, 5_000


def cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def measured(work) -> tuple[float, float]:
    """(wall s, CPU s) of ``work()``."""
    c0, t0 = cpu(), time.perf_counter()
    work()
    return time.perf_counter() - t0, cpu() - c0


def tiled_run(tmp: Path):
    from fleet.cli import main
    from fleet.runfolder import read_run

    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"].update(duration=2.0, control_rate=200)
    doc["design"]["strategies"] = ["serial"]
    doc["outputs"] = {"figures": False}
    (tmp / "e.yaml").write_text(yaml.safe_dump(doc))
    assert main(["run", str(tmp / "e.yaml"), "--out", str(tmp / "run"), "--quiet"]) == 0
    run = read_run(tmp / "run")
    reps = -(-TICKS // run.ticks)
    run.arrays = {name: np.concatenate([a] * reps)[:TICKS] for name, a in run.arrays.items()}
    run.arrays["t"] = np.arange(TICKS) / 200.0
    return run


def library_writer(run, path: Path) -> None:
    from mcap.writer import Writer

    from fleet.export import json_schema, mcap_channels

    t = run.arrays["t"][:BASELINE_TICKS].tolist()
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(library="baseline")
        channels = []
        for topic, names, units, values in mcap_channels(run):
            schema = writer.register_schema(topic, "jsonschema", json.dumps(json_schema(topic, names, units)).encode())
            channels.append((writer.register_channel(topic, "json", schema), names, values[:BASELINE_TICKS].tolist()))
        for k, time_s in enumerate(t):
            stamp = int(round(time_s * 1e9))
            for cid, names, rows in channels:
                msg = {"t": time_s, "tick": k, **{n: (v if np.isfinite(v) else None) for n, v in zip(names, rows[k])}}
                writer.add_message(cid, log_time=stamp, publish_time=stamp, sequence=k,
                                   data=json.dumps(msg, allow_nan=False).encode())
        writer.finish()


def uncompressed_records(path: Path) -> bytes:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return b"".join(m.data for _, _, m in make_reader(f).iter_messages(log_time_order=False))


def main() -> int:
    import zstandard

    from fleet.export import mcap_channels, write_mcap

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run = tiled_run(tmp)
        C = len(mcap_channels(run))
        base_wall, base_cpu = measured(lambda: library_writer(run, tmp / "base.mcap"))
        bulk_wall, bulk_cpu = measured(lambda: write_mcap(run, tmp / "bulk.mcap"))
        records = uncompressed_records(tmp / "bulk.mcap")
        floor_wall, floor_cpu = measured(lambda: (zstandard.compress(records), zlib.crc32(records)))
        base_n, bulk_n = BASELINE_TICKS * C, TICKS * C
        print(f"MCAP export, {C} channels, one JSON message per tick and channel (CPU = user + system)")
        print(f"  mcap library writer   {base_n:>9,} messages  {base_wall:7.2f} s wall  {base_cpu:7.2f} s CPU  "
              f"{base_cpu / base_n * 1e6:7.3f} us CPU/message")
        print(f"  fleet.mcap_bulk       {bulk_n:>9,} messages  {bulk_wall:7.2f} s wall  {bulk_cpu:7.2f} s CPU  "
              f"{bulk_cpu / bulk_n * 1e6:7.3f} us CPU/message")
        print(f"  floor (zstd + crc32 of the {len(records) / 1e6:,.0f} MB of message data)  {floor_wall:5.2f} s wall  "
              f"{floor_cpu:5.2f} s CPU  {floor_cpu / bulk_n * 1e6:7.3f} us CPU/message")
        print(f"  ratio: bulk / library writer CPU per message {bulk_cpu / bulk_n / (base_cpu / base_n):.3f} "
              f"({base_cpu / base_n / (bulk_cpu / bulk_n):.0f}x faster); bulk / floor {bulk_cpu / max(floor_cpu, 1e-9):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

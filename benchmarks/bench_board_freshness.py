"""Freshness of a board-paced rig's readings after a stall, on the stand-in Quanser board (a process of
its own, tests/quanser_standin): the Quanser driver (every sample due read, the newest used) against
the baseline of reading one sample per tick (the strategy before), both stalled for ``--stall`` s at
``--rate`` Hz, with the machine's floor (a bare sleep loop's lateness) measured in the same run.

Staleness of a read = the samples the board still held after it (0: the reading is the newest sample);
CPU per tick from rusage (this process) and /proc (the board process).

    python benchmarks/bench_board_freshness.py [--rate 200] [--stall 0.04] [--ticks 400]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from floors import sleep_loop_lateness  # noqa: E402
from standin_board import RIG, StandinBoard  # noqa: E402


def cpu_s(pid: int | None = None) -> float:
    if pid is None:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def fly(board: StandinBoard, rig: Path, period: float, ticks: int, stall: float, one_per_tick: bool) -> dict:
    """``ticks`` ticks, the stall at the middle; staleness per read after it (periods) and CPU per tick. The
    baseline is the rig loop before: ticks on the OS timer (overrun ticks skipped), one sample read per tick."""
    from fleet.bus.drivers import QuanserConfig, QuanserDriver

    driver = QuanserDriver(QuanserConfig.load(rig, period))
    driver.open()
    driver.enable()
    first = len(board.events("read"))
    cpu0, board0 = cpu_s(), cpu_s(board.proc.pid)
    t0, k = time.monotonic() + period, 0
    try:
        while k < ticks:
            if k == ticks // 2:
                time.sleep(stall)
                mark = len(board.events("read"))
            if one_per_tick:  # the baseline: one sample per tick, the oldest unread
                if not driver.running:
                    driver._start()
                time.sleep(max(0.0, t0 + k * period - time.monotonic()))
                late = time.monotonic() - (t0 + k * period)
                k += int(late // period) if late > period else 0  # the overrun ticks skipped
                driver._read(1)
                driver._check_watchdog()
            else:
                driver.next_sample()
                driver.read_sensors()
            driver.write_actuators(np.zeros(2))
            k += 1
    finally:
        cpu, cpu_board = cpu_s() - cpu0, cpu_s(board.proc.pid) - board0
        driver.close()
    reads = board.events("read")
    after = [e["unread"] for e in reads[mark:]]
    fresh_at = next((i for i, u in enumerate(after) if u == 0 and all(v <= 1 for v in after[i:])), len(after))
    return {"stale_after": after[:12], "periods_to_fresh": fresh_at, "stale_max_late": max(after[-ticks // 4:]),
            "cpu_us": 1e6 * cpu / ticks, "board_cpu_us": 1e6 * cpu_board / ticks, "reads": len(reads) - first}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--stall", type=float, default=0.04)
    ap.add_argument("--ticks", type=int, default=400)
    args = ap.parse_args()
    period = 1.0 / args.rate
    from vehicles import get_type, load_param_set

    vt = get_type("tandem3dof")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        board = StandinBoard(tmp, load_param_set(vt.default_param_set, vt))
        os.environ["HELILAB_STANDIN_BOARD"] = board.socket
        rig = tmp / "rig.yaml"
        rig.write_text(yaml.safe_dump({**RIG, "watchdog": 1.0, "task_buffer": 0.5}))
        try:
            late = sleep_loop_lateness(args.ticks, period)
            base = fly(board, rig, period, args.ticks, args.stall, one_per_tick=True)
            new = fly(board, rig, period, args.ticks, args.stall, one_per_tick=False)
        finally:
            board.stop()
    print(f"machine floor: bare sleep loop at {args.rate:g} Hz, lateness p50 {1e6 * np.median(late):.0f} us, "
          f"p99 {1e6 * np.percentile(late, 99):.0f} us, max {1e6 * late.max():.0f} us")
    print(f"stall {1e3 * args.stall:g} ms ({args.stall * args.rate:.0f} periods) at {args.rate:g} Hz, {args.ticks} ticks:")
    for name, r in (("one sample per tick (baseline)", base), ("Quanser driver (newest of the due)", new)):
        print(f"  {name:36s} samples left unread after the stall's reads {r['stale_after']}; reads until fresh "
              f"{r['periods_to_fresh']}; largest staleness in the last quarter {r['stale_max_late']} periods; "
              f"CPU/tick {r['cpu_us']:.0f} us (+ board process {r['board_cpu_us']:.0f} us)")
    ratio = new["cpu_us"] / base["cpu_us"] if base["cpu_us"] else float("nan")
    print(f"  ratio driver / baseline: reads until fresh {new['periods_to_fresh']} / {base['periods_to_fresh']}, "
          f"CPU per tick {ratio:.2f}x")


if __name__ == "__main__":
    main()

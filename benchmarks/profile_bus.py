"""Where the CPU goes in a realtime bus run, per process role: py-spy samples plus /proc thread times.

Flies ``experiments/liu2006_elevation_step.yaml`` (N = 3 at 1 kHz, serial strategy) with
``fleet run --backend bus --mode realtime`` in the hosts layout (``--layout hosts``, default: one rig
host and one controller host, linked directly, with bundles) or the per-vehicle layout (one rig and
one agent process per vehicle); the supervisor process hosts the router and the recorder. In a window
of the steady flight, measures every process:

* ``/proc/PID/task/*/stat``: utime and stime of every thread over the window. Threads named like
  the main thread are Python threads; the others (``rx-*``, ``tx-*``, ``acc-*``, ``app-*``,
  ``net-*``) are zenoh's runtime (Rust) threads, which in the supervisor *are* the router.
* ``py-spy record --nonblocking --format raw`` (no ``--idle``: samples of threads py-spy sees as
  active, which includes *runnable, waiting for a CPU*), every Python thread. Each stack falls in the
  class of its leaf-most frame that a rule names: ``decode`` (fleet.wire decode), ``publish``
  (Outbox.send: encoding, zenoh's ``put`` and its send system call), ``lock`` (waiting for the tick
  lock shared by a rig's main loop and its command callback), ``sleep`` (time.sleep, waits: seen as
  active when the thread is waking up or waits for a CPU on a loaded host), ``work`` (plant step and
  tick bookkeeping of a rig, the agent's control law, the recorder's writer), ``callback`` (the rest
  of a zenoh subscriber callback ``_on_*``), ``dispatch`` (a zenoh-python callback thread inside
  zenoh-python's native code: taking the sample off the channel, converting it, waking up), ``other``.
  A class's share of the Python threads' samples is scaled by the Python threads' share of the CPU
  (an approximation: a sample of a runnable thread is not CPU time).

Columns are in microseconds of CPU per control tick (window seconds x 1000 ticks) and in percent
of that role's CPU; ``kernel`` is stime / (utime + stime) over all threads (system calls: sends,
receives, futex wake-ups, timers). ``off-CPU`` is the share of the window no thread of the process
ran (as if on one core): the time it sleeps. Sampling costs CPU of its own (py-spy at ``--rate``
per process, without pausing the targets), so the run's misses are higher than without it.

Measured 2026-12-16 13:45 UTC, hosts layout (bundles, direct link, host settings), load average 0.1,
py-spy at 100 Hz: rig host 346 us per tick (kernel 10 %, zenoh runtime threads 11 %, Python: sleep /
wake-up 52 %, work 10 %, callback 7 %, dispatch 4 %, decode 3 %, publish 3 %), controller host 235
(kernel 34 %, runtime 20 %, dispatch 46 %, publish 20 %, work 8 %), supervisor 44; all three 624 us
per 1 ms tick, 0.6 % deadline misses.

Earlier, per-vehicle layout, 2-vCPU Firecracker VM, load average 16-18 from other work, py-spy at 100 Hz
(CPU us per tick per process; shares of that process's CPU): rig 209 (kernel 19 %, zenoh runtime
threads 10 %, publish 28 %, sleep/wake-up 29 %, callback thread dispatch 13 %, plant work 10 %, tick
lock 6 %), agent 160 (runtime 27 %, dispatch 45 %, publish 16 %, decode 4 %, law 4 %), supervisor 224
(router threads 81 %, kernel 54 %); all seven processes 1331 us per 1 ms tick, 99.8 % deadline misses
(99.0 % with py-spy at 1 Hz). ``--fifo 20`` over 9 s of the 13 s run: 67-70 % misses at 1455-1853 us.

Usage: ``python3 benchmarks/profile_bus.py [--seconds 14] [--window 8] [--rate 100] [--out FILE.md]``
(needs py-spy and permission to read other processes' memory: root, or ptrace_scope 0).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENT = ROOT / "experiments" / "liu2006_elevation_step.yaml"
TICK_HZ = 1000.0
CLK_TCK = os.sysconf("SC_CLK_TCK")
SPIN_LIMIT = 0.8  # of one CPU: a process above it while on SCHED_FIFO is taken off it
STATES = ("elevation", "pitch", "travel", "elevation_rate", "pitch_rate", "travel_rate")  # tandem3dof
CLASSES = ("dispatch", "callback", "decode", "publish", "work", "lock", "sleep", "other")


def frame_parts(frame: str) -> tuple[str, str]:
    """("method", "file") of one py-spy frame ``Class.method (file:line)``."""
    name, _, where = frame.partition(" (")
    return name.rsplit(".", 1)[-1], where.rsplit(":", 1)[0]


#: (class, predicate on (method, file) of one frame), tried from the leaf of each stack
RULES = (
    ("decode", lambda f, w: f == "decode" and w.endswith("wire.py")),
    ("publish", lambda f, w: (f == "send" and w.endswith("protocol.py")) or f in ("encode", "encode_fields")),
    ("lock", lambda f, w: f == "__enter__" and w == "threading.py"),
    ("sleep", lambda f, w: f in ("_sleep_until", "wait", "sleep", "select", "_wait_for_tstate_lock")),
    ("work", lambda f, w: any(part in w for part in ("drivers.py", "/laws/", "controllers.py", "/sim/", "recorder.py"))
     or f in ("_control", "open_tick", "close_tick", "final_rows", "emit")),
    ("callback", lambda f, w: f.startswith("_on_")),
)


def classify(stack: str) -> str:
    """The class of one sampled stack (root first): its leaf-most frame that a rule names; a stack that
    ends in ``Thread.run`` is a zenoh-python callback thread inside zenoh (receiving, waking up, the
    sample's conversion): ``dispatch``."""
    frames = [frame_parts(f) for f in stack.split(";") if f]
    for f, w in reversed(frames):
        for name, match in RULES:
            if match(f, w):
                return name
    if frames and frames[-1] == ("run", "threading.py"):
        return "dispatch"
    return "other"


def experiment_file(tmp: Path, seconds: float, hover: bool, layout: str = "hosts") -> Path:
    doc = copy.deepcopy(yaml.safe_load(EXPERIMENT.read_text()))
    doc["name"] = "profile-bus"
    doc["design"]["strategies"] = {"serial": None}
    doc["run"]["duration"] = seconds
    if hover:  # no step: the fleet holds its trim, so a host that misses most deadlines cannot tip it over
        doc["reference"] = {"elevation": [{"step": {"time": 1.0, "magnitude": 0.0}}]}
    # profiling, not safety: neither the watchdog nor the envelope may end the run (a loaded host
    # that misses most deadlines makes the loop unstable; the work per tick stays the same)
    wide = {name: [-1e6, 1e6] for name in STATES}
    doc["backend"] = {"type": "bus", "mode": "realtime", "layout": layout,
                      "safety": {"watchdog_time": 30.0, "startup_grace": 30.0, "envelope": wide}}
    path = tmp / "profile-bus.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (from /proc/*/stat parent ids)."""
    parent = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
                parent[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    found, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        found += kids
        frontier += kids
    return found


def role_of(pid: int) -> str | None:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    args = [a.decode() for a in argv]
    for role in ("rig", "agent"):
        if role in args:
            vehicle = "host" if "--host" in args or "--all" in args else \
                args[args.index("--id") + 1] if "--id" in args else "?"
            return f"{vehicle}-{role}"
    return None


def thread_times(pid: int) -> dict[int, tuple[str, float, float]]:
    """tid -> (name, utime s, stime s) of every thread of ``pid``."""
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat.rsplit(")", 1)[1].split()
        out[int(tid)] = (name, int(fields[11]) / CLK_TCK, int(fields[12]) / CLK_TCK)
    return out


def cpu_of(pid: int) -> float:
    return sum(u + s for _, u, s in thread_times(pid).values())


def read_raw(path: Path) -> dict[str, int]:
    """py-spy's raw (collapsed) output: one ``frame;frame;... count`` per line -> samples per class."""
    counts: dict[str, int] = defaultdict(int)
    if path.exists():
        for line in path.read_text().splitlines():
            stack, _, n = line.rpartition(" ")
            if stack and n.isdigit():
                counts[classify(stack)] += int(n)
    return counts


def wait_ticking(logs: Path, vehicles: int, timeout: float = 120.0) -> None:
    """Until every rig's log says it is running (its first tick is due), at most ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        running = 0
        for log in logs.glob("*-rig.log"):
            try:
                running += "running run" in log.read_text()
            except OSError:
                pass
        if running >= vehicles:
            return
        time.sleep(0.2)
    raise RuntimeError(f"the rigs did not start ticking within {timeout:g} s (see {logs}/*-rig.log)")


def set_policy(pid: int, policy: int, priority: int) -> int:
    """``policy`` at ``priority`` on every thread of ``pid`` from outside (as ``chrt -a -p``); threads set."""
    done = 0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0
    for tid in tids:
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
            done += 1
        except ProcessLookupError:
            pass
    return done


def slot_of(role: str) -> int:
    """The ``affinity: auto`` slot of a process (CPU slot % n): supervisor 0, rig of vehicle i 2i+1,
    agent 2i+2, so on two CPUs the router and the agents share one and the rigs the other."""
    if role == "supervisor":
        return 0
    vehicle, kind = role.rsplit("-", 1)
    i = int("".join(c for c in vehicle if c.isdigit()) or 1) - 1
    return 2 * i + (1 if kind == "rig" else 2)


def set_affinity(pid: int, cpus: set[int]) -> None:
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except OSError:
            pass


def sample_window(procs: dict[int, str], window: float, fifo: int, pin: bool) -> tuple[dict, dict, float, str]:
    """Thread times of every process before and after ``window`` s; with ``fifo``, SCHED_FIFO on every
    thread for the window only (after start-up, as RealtimeHost does around the tick loop), dropped at
    once should any process use more than SPIN_LIMIT of a CPU (a FIFO thread that spins starves a
    two-CPU host but for the kernel's RT throttling)."""
    allowed = sorted(os.sched_getaffinity(0))
    if pin:
        for p, role in procs.items():
            set_affinity(p, {allowed[slot_of(role) % len(allowed)]})
    if fifo:
        for p in procs:
            set_policy(p, os.SCHED_FIFO, fifo)
    note = f"SCHED_FIFO {fifo} on every thread during the window" if fifo else "no SCHED_FIFO"
    note += "; pinned by slot (supervisor 0, rig i 2i+1, agent i 2i+2)" if pin else "; not pinned"
    before = {p: thread_times(p) for p in procs}
    t0 = last_t = time.monotonic()
    last = {p: cpu_of(p) for p in procs}
    try:
        while (now := time.monotonic()) < t0 + window:
            time.sleep(min(0.5, t0 + window - now))
            cpu, t = {p: cpu_of(p) for p in procs}, time.monotonic()
            spinning = [procs[p] for p in procs if fifo and (cpu[p] - last[p]) / (t - last_t) > SPIN_LIMIT]
            if spinning:
                note = f"SCHED_FIFO {fifo} dropped after {t - t0:.1f} s: {', '.join(spinning)} spun (> {SPIN_LIMIT:.0%} CPU)"
                for p in procs:
                    set_policy(p, os.SCHED_OTHER, 0)
                fifo = 0
            last, last_t = cpu, t
        after = {p: thread_times(p) for p in procs}
        return before, after, time.monotonic() - t0, note
    finally:
        for p in procs:
            if fifo:
                set_policy(p, os.SCHED_OTHER, 0)
            if pin:
                set_affinity(p, set(allowed))


def profile(seconds: float, window: float, rate: int, keep: Path | None, hover: bool,
            fifo: int = 0, pin: bool = False, layout: str = "hosts") -> tuple[dict, dict]:
    py_spy = shutil.which("py-spy")
    if py_spy is None:
        sys.exit("profile_bus: py-spy not found (pip install py-spy)")
    tmp = Path(tempfile.mkdtemp(prefix="profile-bus-"))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.Popen([sys.executable, "-m", "fleet.cli", "run", str(experiment_file(tmp, seconds, hover, layout)),
                            "--out", str(tmp / "out"), "--quiet"], env=env, cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    spies: list[subprocess.Popen] = []
    procs: dict[int, str] = {}
    try:
        deadline = time.monotonic() + 120
        expected = 2 if layout == "hosts" else 6
        while len(procs) < expected and time.monotonic() < deadline and run.poll() is None:
            time.sleep(0.3)
            procs = {p: r for p in children(run.pid) if (r := role_of(p))}
        if len(procs) < expected:
            raise RuntimeError(f"found {len(procs)} of the {expected} rig and agent processes of the run")
        procs[run.pid] = "supervisor"
        wait_ticking(tmp / "out" / "bus", 1 if layout == "hosts" else 3)  # one log per rig process
        time.sleep(1.0)  # the first ticks: kernels warming up
        for p, role in procs.items():
            spies.append(subprocess.Popen([py_spy, "record", "--pid", str(p), "--duration", f"{window:g}",
                                           "--rate", str(rate), "--nonblocking", "--format", "raw",
                                           "--output", str(tmp / f"{role}.raw")],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        before, after, wall, note = sample_window(procs, window, fifo, pin)
        gone = [p for p, threads in after.items() if not threads]
        if gone:  # seen now and then on a loaded host; the others are still measured
            note += f"; {', '.join(procs[p] for p in gone)} not readable at the window's end (left out)"
            procs = {p: r for p, r in procs.items() if p not in gone}
        for spy in spies:
            spy.wait(timeout=window + 30)
        out, _ = run.communicate(timeout=seconds + 60)
        report_path = tmp / "out" / "report.json"
        report = json.loads(report_path.read_text()) if report_path.exists() else {"status": out[-500:]}
        rows = {role: measure(before[p], after[p], read_raw(tmp / f"{role}.raw"), wall)
                for p, role in procs.items()}
        report["profile_note"] = note
        return rows, report
    finally:
        for proc in [*spies, run]:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        for pid in procs:  # the rigs and agents it started, should it have been killed before ending them
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if keep is not None:
            shutil.copytree(tmp, keep, dirs_exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)


def measure(before: dict, after: dict, samples: dict[str, int], wall: float) -> dict:
    """CPU of one process over the window: total, kernel, runtime vs Python threads, and the classes."""
    main = min(after)  # the main thread's id is the process id, the lowest
    main_name = after[main][0]
    user = kernel = runtime = 0.0
    for tid, (name, u, s) in after.items():
        u0, s0 = before.get(tid, (name, 0.0, 0.0))[1:]
        du, ds = u - u0, s - s0
        user, kernel = user + du, kernel + ds
        if name != main_name:
            runtime += du + ds
    total = user + kernel
    python = total - runtime
    n = sum(samples.values()) or 1
    return {"cpu_s": total, "kernel_s": kernel, "runtime_s": runtime, "wall_s": wall,
            **{c: python * samples.get(c, 0) / n for c in CLASSES}, "samples": sum(samples.values())}


def table(rows: dict[str, dict], ticks: float) -> list[str]:
    groups: dict[str, list[dict]] = defaultdict(list)
    for role, row in rows.items():
        groups[role.split("-")[-1] if role != "supervisor" else "supervisor"].append(row)
    lines = ["| role (processes) | CPU us/tick per process | off-CPU % | kernel % | zenoh runtime threads % | "
             + " | ".join(f"Py {c} %" for c in CLASSES) + " | py-spy samples |",
             "|---" * (6 + len(CLASSES)) + "|"]
    total = 0.0
    for name in ("rig", "agent", "supervisor"):
        group = groups.get(name, [])
        if not group:
            continue
        mean = {k: sum(r[k] for r in group) / len(group) for k in group[0]}
        total += sum(r["cpu_s"] for r in group)
        cpu = mean["cpu_s"] or 1e-12
        label = {"supervisor": "supervisor = router (runtime threads) + recorder (Python)"}.get(name, name)
        pct = lambda k: f"{100 * mean[k] / cpu:.0f}"  # noqa: E731
        lines.append(f"| {label} ({len(group)}) | {1e6 * mean['cpu_s'] / ticks:.0f} | "
                     f"{100 * max(0.0, 1 - mean['cpu_s'] / mean['wall_s']):.0f} | {pct('kernel_s')} | "
                     f"{pct('runtime_s')} | " + " | ".join(pct(c) for c in CLASSES) + f" | {mean['samples']:.0f} |")
    lines.append(f"| all helilab processes | {1e6 * total / ticks:.0f} (sum) |" + " |" * (4 + len(CLASSES)))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=14.0, help="duration of the realtime run (s)")
    ap.add_argument("--window", type=float, default=8.0, help="seconds of steady flight measured")
    ap.add_argument("--rate", type=int, default=100, help="py-spy samples per second and process")
    ap.add_argument("--out", type=Path, help="also write the table (markdown) to this file")
    ap.add_argument("--step", action="store_true",
                    help="fly the experiment's 10 deg elevation step (default: hold the trim, which a host that "
                         "misses most deadlines cannot tip over; the work per tick is the same)")
    ap.add_argument("--fifo", type=int, default=0, metavar="PRIORITY",
                    help="put every thread of every helilab process of the run on SCHED_FIFO PRIORITY from "
                         "outside for the window only (an A/B of fifo in the real run; needs root)")
    ap.add_argument("--affinity", action="store_true",
                    help="pin every process to one CPU for the window, by slot as affinity: auto would")
    ap.add_argument("--keep", type=Path, help="copy the raw py-spy stacks and the run's output here")
    ap.add_argument("--layout", choices=("hosts", "per-vehicle"), default="hosts",
                    help="process layout of the run (default: hosts, as fleet run starts it)")
    args = ap.parse_args()
    if args.window > args.seconds - 3:
        ap.error("--window must leave at least 3 s of the run for start-up and landing")
    load0 = os.getloadavg()
    print(f"profiling {EXPERIMENT.name}: N = 3 at {TICK_HZ:g} Hz, realtime, {args.layout} layout, "
          f"{'SCHED_FIFO ' + str(args.fifo) + ' on every thread, ' if args.fifo else ''}"
          f"{args.window:g} s window, py-spy {args.rate} Hz per process; load average {load0}", flush=True)
    rows, report = profile(args.seconds, args.window, args.rate, args.keep, hover=not args.step, fifo=args.fifo,
                           pin=args.affinity, layout=args.layout)
    t = report.get("timing", {})
    lines = [f"load average before {tuple(round(x, 2) for x in load0)}, after "
             f"{tuple(round(x, 2) for x in os.getloadavg())}; {os.cpu_count()} CPUs",
             f"run: {str(report.get('status'))[:80]}; deadline misses {t.get('miss_percent', float('nan')):.1f} %, "
             f"latency {t.get('latency_us')}; host tuning {t.get('host_tuning')}; {report.get('profile_note')}", "",
             *table(rows, TICK_HZ * rows["supervisor"]["wall_s"])]
    print("\n".join(lines))
    if args.out:
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text("\n".join(lines) + "\n")
        tmp.rename(args.out)


if __name__ == "__main__":
    main()

"""The marginal cost of ``fleet run``: what 29 s more of flight cost end to end (simulation, report and
output files), against python-control's ``input_output_response`` on the same closed loop, measured in
the same run, with an in-process breakdown of where the time goes.

Scenario: ``experiments/liu2006_elevation_step.yaml`` (N = 3 tandem3dof, nonlinear plant, 1 kHz), its
first strategy, figures off, ``run.duration`` 30 s and 1 s (the difference cancels start-up, design and
kernel loading), ``outputs.log_compression`` as given (default: the experiment's, ``none``).

* ``fleet run``'s flight and outputs timed inside a fresh process that ran ``fleet run`` once before
  (the 1 s experiment: imports, kernel loading), ``fleet.commands.run.fly_and_write`` of the second run:
  simulation, report, report.json, log.npz on its own thread as the command writes it; start-up, imports
  and kernel loading, which vary by tens of ms between processes, left out: the steadier figure of the
  real command; median of ``--repeats``.
* ``fleet run`` as a real subprocess, ``--repeats`` times each duration alternately; wall (median)
  and CPU (user + system of the child, ``getrusage(RUSAGE_CHILDREN)``, median);
  marginal x real time = 29 s / (median(30 s) - median(1 s)). Targets: >= 500x real time, >= 5x
  python-control. A process's start-up alone varies by about +-50 ms, as much as the marginal itself, so
  the line after the table gives the 90 % bootstrap interval of the marginal (the runs resampled) and
  the in-process figure below is the steadier one.
* in process, the steps of ``fleet run`` timed one by one for both durations (CPU from
  ``getrusage(RUSAGE_SELF)``), their difference the marginal cost of each: simulation (the compiled
  runner), report (``fleet.report``), log write (``log.npz``), report.json, experiment.yaml, the rest.
* baselines in the same run: python-control's ``input_output_response`` on the same closed loop for
  30 s (``benchmarks/bench_sim.py``'s), and the disk's floor for the log: the same bytes written raw
  and fsynced.
* the log write with each codec (``none``, ``zlib``, ``zstd``): size and write time.

Run: ``python3 benchmarks/bench_run_output.py [--repeats 11] [--codec none]``.
"""

from __future__ import annotations

import vehicles.blas  # noqa: F401  (first, as fleet run has it: one BLAS thread)

import argparse
import contextlib
import io
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from bench_sim import python_control_speed

from fleet.experiment import load_experiment
from fleet.output import LOG_CODECS, write_json, write_log, write_resolved_experiment
from fleet.pipeline import gains, prepare, strategy_report
from fleet.sanity import check
from fleet.sim.runner import simulate

ROOT = Path(__file__).resolve().parents[1]
LONG, SHORT = 30.0, 1.0  # s of flight


def experiment(tmp: Path, duration: float, codec: str | None) -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = duration
    doc["outputs"] = {**(doc.get("outputs") or {}), "figures": False, **({"log_compression": codec} if codec else {})}
    path = tmp / f"run-{duration:g}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def cpu_self() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def fleet_run(path: Path, out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one ``fleet run`` child process."""
    cpu0, t0 = cpu_children(), time.perf_counter()
    subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(out), "--quiet"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, cpu_children() - cpu0


#: ``fleet run`` twice in a fresh process (``fleet.cli.main``): a warm-up run (``argv[1]``: imports, kernel
#: loading, caches), then the measured one, whose flight and outputs are timed from inside:
#: ``fleet.commands.run.fly_and_write`` (the simulation, the report, report.json and log.npz, written on its
#: own thread and joined), so that the interpreter's start-up, imports and kernel loading, which vary by tens
#: of ms from one process to the next, are left out
TIMED = ("import sys, time\n"
         "import fleet.commands.run as command\n"
         "from fleet.cli import main\n"
         "main(['run', sys.argv[1], '--out', sys.argv[2], '--quiet'])\n"
         "inner = command.fly_and_write\n"
         "def timed(*args, **kwargs):\n"
         "    t0, c0 = time.perf_counter(), time.process_time()\n"
         "    try:\n"
         "        return inner(*args, **kwargs)\n"
         "    finally:\n"
         "        sys.stderr.write(f'\\nTIMED {time.perf_counter() - t0!r} {time.process_time() - c0!r}\\n')\n"
         "command.fly_and_write = timed\n"
         "sys.exit(main(sys.argv[3:]))\n")


def fleet_run_timed(warm: Path, path: Path, out: Path) -> tuple[float, float]:
    """(wall s, CPU s of every thread) of a fresh ``fleet run`` process's flight and outputs (:data:`TIMED`)."""
    done = subprocess.run([sys.executable, "-c", TIMED, str(warm), str(out / "warm"), "run", str(path), "--out", str(out),
                           "--quiet"], check=True,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall, used = done.stderr.strip().splitlines()[-1].split()[1:]
    return float(wall), float(used)


class Steps:
    """Wall and CPU seconds of named steps, in order."""

    def __init__(self):
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def time(self, name: str, fn):
        cpu0, t0 = cpu_self(), time.perf_counter()
        result = fn()
        self.wall[name] = self.wall.get(name, 0.0) + time.perf_counter() - t0
        self.cpu[name] = self.cpu.get(name, 0.0) + cpu_self() - cpu0
        return result


def in_process(path: Path, out: Path) -> Steps:
    """The steps of ``fleet run`` (commands/run.py), timed one by one."""
    s = Steps()
    out.mkdir(parents=True, exist_ok=True)
    exp = s.time("load and check the experiment", lambda: load_experiment(path))
    with contextlib.redirect_stderr(io.StringIO()):  # (the 1 s run's warning: its step is never flown)
        s.time("load and check the experiment", lambda: check(exp, False, "run"))
    s.time("experiment.yaml", lambda: write_resolved_experiment(out / "experiment.yaml", exp))
    prep = s.time("linearise and design", lambda: prepare(exp))
    name = exp.strategies[0].name
    K, laws = s.time("linearise and design", lambda: gains(exp, prep, name, False))
    log = s.time("simulation", lambda: simulate(exp, K, prep.aug.Ce, prep.aug.De, prep.models, progress=False,
                                                laws=laws))
    log.meta.setdefault("strategy", name)
    report = s.time("report", lambda: strategy_report(exp, prep, name, K, laws, log))
    s.time("report.json", lambda: write_json(out / "report.json", report))
    s.time("log.npz", lambda: write_log(out / "log.npz", exp, name, log))
    return s


def median_steps(samples: list[Steps]) -> Steps:
    """Per step, the median wall and CPU of ``samples``."""
    out = Steps()
    for name in samples[0].wall:
        out.wall[name] = statistics.median(s.wall[name] for s in samples)
        out.cpu[name] = statistics.median(s.cpu[name] for s in samples)
    return out


def bootstrap_marginal(long: list[float], short: list[float], draws: int = 2000) -> tuple[float, float]:
    """5th and 95th percentile of median(long) - median(short) over ``draws`` resamplings of the runs (s)."""
    rng = np.random.default_rng(0)
    a, b = np.asarray(long), np.asarray(short)
    d = (np.median(rng.choice(a, (draws, a.size)), axis=1) - np.median(rng.choice(b, (draws, b.size)), axis=1))
    return float(np.percentile(d, 5)), float(np.percentile(d, 95))


def disk_floor(path: Path, nbytes: int) -> float:
    """s to write ``nbytes`` raw and fsync them (the disk's floor for the log)."""
    data = os.urandom(nbytes)
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    wall = time.perf_counter() - t0
    path.unlink()
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=11, help="fleet run subprocesses per duration (median)")
    ap.add_argument("--codec", choices=LOG_CODECS, help="outputs.log_compression (default: the experiment's)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-run-output-"))
    paths = {d: experiment(tmp, d, args.codec) for d in (LONG, SHORT)}
    fleet_run(paths[SHORT], tmp / "warm")  # kernel caches warm, files in the page cache

    runs = {LONG: [], SHORT: []}
    timed = {LONG: [], SHORT: []}
    for k in range(args.repeats):
        for d in (SHORT, LONG):
            runs[d].append(fleet_run(paths[d], tmp / f"sub-{d:g}-{k}"))
            timed[d].append(fleet_run_timed(paths[SHORT], paths[d], tmp / f"timed-{d:g}-{k}"))
    wall = {d: statistics.median(w for w, _ in r) for d, r in runs.items()}
    cpu = {d: statistics.median(c for _, c in r) for d, r in runs.items()}
    flight = LONG - SHORT
    marginal, marginal_cpu = wall[LONG] - wall[SHORT], cpu[LONG] - cpu[SHORT]

    in_process(paths[SHORT], tmp / "in-warm")  # this process's kernels loaded
    samples = {d: [in_process(paths[d], tmp / f"in-{d:g}") for _ in range(args.repeats)] for d in (SHORT, LONG)}
    steps = {d: median_steps(ss) for d, ss in samples.items()}
    exp = load_experiment(paths[LONG])
    prep = prepare(exp)
    K, _ = gains(exp, prep, exp.strategies[0].name, False)
    cpu0 = cpu_self()
    theirs, _ = python_control_speed(exp, prep, K)
    theirs_cpu = LONG / (cpu_self() - cpu0)  # x real time per CPU second (its system built and integrated)
    with np.load(tmp / f"in-{LONG:g}" / "log.npz") as npz:
        raw = sum(npz[name].nbytes for name in npz.files)
    floor = min(disk_floor(tmp / "floor.bin", raw) for _ in range(3))
    ours = flight / marginal

    print(f"fleet run, {exp.N} x {exp.vehicles[0].vtype.name}, {exp.run.control_rate:g} Hz, "
          f"{exp.strategies[0].name}, log_compression {exp.outputs.log_compression}, figures off; "
          f"median of {args.repeats} subprocesses; load average {os.getloadavg()[0]:.1f}\n")
    print("| measure | wall s | CPU s | x real time | ratio to baseline |")
    print("|---|---|---|---|---|")
    print(f"| fleet run {SHORT:g} s | {wall[SHORT]:.3f} | {cpu[SHORT]:.3f} | | |")
    print(f"| fleet run {LONG:g} s | {wall[LONG]:.3f} | {cpu[LONG]:.3f} | | |")
    print(f"| marginal: {flight:g} s more flight | {marginal:.3f} | {marginal_cpu:.3f} | {ours:.0f} "
          f"(CPU: {flight / marginal_cpu:.0f}) | {ours / 500:.2f}x the 500x target |")
    print(f"| python-control input_output_response, {LONG:g} s (baseline) | {LONG / theirs:.3f} | "
          f"{LONG / theirs_cpu:.3f} | {theirs:.0f} (CPU: {theirs_cpu:.0f}) | marginal fleet run / python-control: "
          f"{ours / theirs:.1f}x wall, {flight / marginal_cpu / theirs_cpu:.1f}x CPU (target 5x) |")
    sim_long = steps[LONG].wall["simulation"]
    print(f"| simulation alone, {LONG:g} s (in process) | {sim_long:.3f} | {steps[LONG].cpu['simulation']:.3f} "
          f"| {LONG / sim_long:.0f} | |")
    print(f"| disk floor: {raw / 1e6:.1f} MB raw + fsync | {floor:.3f} | | | |")
    low, high = bootstrap_marginal([w for w, _ in runs[LONG]], [w for w, _ in runs[SHORT]])
    print(f"\nmarginal wall, 90 % bootstrap interval of median(30 s) - median(1 s): {low:.3f}-{high:.3f} s "
          f"({flight / high:.0f}x-{flight / low:.0f}x real time)" if low > 0 else
          f"\nmarginal wall, 90 % bootstrap interval: {low:.3f}-{high:.3f} s (the start-up noise exceeds it)")
    cmd = {d: (statistics.median(w for w, _ in r), statistics.median(c for _, c in r)) for d, r in timed.items()}
    cmd_wall, cmd_cpu = cmd[LONG][0] - cmd[SHORT][0], cmd[LONG][1] - cmd[SHORT][1]
    low, high = bootstrap_marginal([w for w, _ in timed[LONG]], [w for w, _ in timed[SHORT]])
    print(f"\nfleet run's flight and outputs timed inside each of {args.repeats} fresh processes per duration, after a "
          f"warm-up run in the same process (fleet.commands.run.fly_and_write: start-up, imports, kernel loading and "
          f"design left out; CPU of every thread): {LONG:g} s {cmd[LONG][0]:.3f} s wall, "
          f"{SHORT:g} s {cmd[SHORT][0]:.3f} s; marginal {cmd_wall:.3f} s wall = {flight / cmd_wall:.0f}x real time "
          f"({cmd_wall / (flight / 500):.2f}x the 500x target's budget), {cmd_cpu:.3f} s CPU = {flight / cmd_cpu:.0f}x; "
          f"{flight / cmd_wall / theirs:.1f}x python-control; 90 % bootstrap interval "
          f"{low:.3f}-{high:.3f} s" + (f" ({flight / high:.0f}x-{flight / low:.0f}x)" if low > 0 else ""))

    print(f"\nIn process, per step: {LONG:g} s run, {SHORT:g} s run, and the marginal ({LONG:g} s - {SHORT:g} s) "
          "against the marginal simulation\n")
    print(f"| step | wall {LONG:g} s | wall {SHORT:g} s | marginal wall s | marginal CPU s | share of marginal CPU | "
          "x marginal simulation CPU |")
    print("|---|---|---|---|---|---|---|")
    names = list(steps[LONG].wall)
    margin = {n: (steps[LONG].wall[n] - steps[SHORT].wall[n], steps[LONG].cpu[n] - steps[SHORT].cpu[n]) for n in names}
    total_wall, total_cpu = sum(w for w, _ in margin.values()), sum(c for _, c in margin.values())
    sim_cpu = margin["simulation"][1]
    for n in names:
        d, dc = margin[n]
        print(f"| {n} | {steps[LONG].wall[n]:.3f} | {steps[SHORT].wall[n]:.3f} | {d:.3f} | {dc:.3f} | "
              f"{100 * dc / total_cpu:.0f} % | {dc / sim_cpu:.2f} |")
    print(f"| total | {sum(steps[LONG].wall.values()):.3f} | {sum(steps[SHORT].wall.values()):.3f} | {total_wall:.3f} "
          f"| {total_cpu:.3f} | 100 % | {total_cpu / sim_cpu:.2f} |")
    print(f"\nin process, marginal: {flight / total_wall:.0f}x real time (wall), {flight / total_cpu:.0f}x (CPU)")

    print(f"\nlog.npz of the {LONG:g} s run ({raw / 1e6:.1f} MB of arrays) with each codec (best of 3, fsync "
          "included), against the disk floor\n")
    print("| log_compression | size MB | ratio to raw | write s | x disk floor |")
    print("|---|---|---|---|---|")
    log_exp = load_experiment(paths[LONG])
    name = log_exp.strategies[0].name
    log = simulate(log_exp, K, prep.aug.Ce, prep.aug.De, prep.models, progress=False)
    for codec in LOG_CODECS:
        log_exp.outputs.log_compression = codec
        target = tmp / f"codec-{codec}.npz"
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            write_log(target, log_exp, name, log)
            times.append(time.perf_counter() - t0)
        size = target.stat().st_size
        print(f"| {codec} | {size / 1e6:.2f} | {size / raw:.2f} | {min(times):.3f} | {min(times) / floor:.1f} |")


if __name__ == "__main__":
    main()

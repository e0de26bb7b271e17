"""Sweep throughput: batched simulation, local Dask workers, a Dask cluster of worker processes.

Workload: the shipped elevation-step experiment (N = 3 tandem3dof, 20 s at 1 kHz, nonlinear
plant), one run per scenario = design + simulation + report; scenarios differ in the truth
masses and motor constants (the design model stays the experiment's, as in a robustness sweep),
strategies cycle serial, decentralized, centralized. Every ratio is measured in this run:

1. one core: a loop of single in-process runs (``resolve_experiment`` + ``prepare`` +
   ``run_strategy``, what ``fleet run`` does per scenario) against one batched
   :func:`fleet.sweep.evaluate.evaluate` call over the same scenarios (target >= 5x);
2. the local engine (Dask LocalCluster, one process per worker) with 2 workers against 1 worker
   on the same sweep, cluster start-up excluded (target >= 1.7x);
3. a Dask cluster started here as separate processes (``dask scheduler`` + ``--cluster-workers``
   ``dask worker`` processes on loopback): scenarios/s;
4. ``fleet tune``'s trials/s on the serial engine against a LocalCluster of 2 workers.

CPU seconds come from getrusage (this process and its children). The split of a batched sweep's
cost per run beside its compiled simulation is ``benchmarks/bench_sweep_overhead.py``. Usage:
``python benchmarks/bench_sweep.py [--scenarios 24] [--cluster-workers 3] [--batch 6] [--part 1|2|4]``.
"""

from __future__ import annotations

import argparse
import copy
import os
import resource
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.backend import SimBackend
from fleet.experiment import load_experiment, resolve_experiment
from fleet.pipeline import gains, prepare, run_strategy, strategy_report
from fleet.sweep.batch import Run, simulate_many
from fleet.sweep.engines import Task, run_tasks
from fleet.report import run_metrics
from fleet.sweep.evaluate import Unit, clear_design_cache, design_modes, evaluate, prepared, row
from fleet.sweep.scenarios import apply, base_document

EXPERIMENT = ROOT / "experiments" / "liu2006_elevation_step.yaml"
STRATEGIES = ("serial", "decentralized", "centralized")


def cpu() -> float:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def units(n: int, seed: int = 0) -> list[Unit]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        m_h = 1.44 * rng.uniform(1.0, 1.1, size=3)
        K_f = 0.625 * rng.normal(1.0, 0.03, size=3)
        assignments = [(("fleet", i, "params", "m_h"), float(m_h[i])) for i in range(3)]
        assignments += [(("fleet", i, "params", "K_f"), float(K_f[i])) for i in range(3)]
        out.append(Unit(f"s{k:05d}", STRATEGIES[k % 3], assignments, {}))
    return out


def loop_of_single_runs(base: dict, us: list[Unit]) -> list[float]:
    """What `fleet run` does per scenario (resolve, prepare, design, simulate, report)."""
    out = []
    for u in us:
        exp = resolve_experiment(apply(base, u.assignments), EXPERIMENT)
        _, report = run_strategy(exp, prepare(exp), u.strategy, progress=False)
        out.append(sum(report["errors"]["elevation"][1:]))
    return out


class Phases:
    """CPU seconds (rusage) per named phase."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._last = cpu()

    def mark(self, name: str) -> None:
        now = cpu()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - self._last
        self._last = now


def single_phases(base: dict, us: list[Unit]) -> dict[str, float]:
    """The single-run loop split into its phases (the body of run_strategy, piece by piece)."""
    clock = Phases()
    for u in us:
        exp = resolve_experiment(apply(base, u.assignments), EXPERIMENT)
        clock.mark("resolve")
        prep = prepare(exp)
        clock.mark("prepare")
        K, laws = gains(exp, prep, u.strategy)
        clock.mark("design")
        log = SimBackend().fly(exp, u.strategy, K, laws, prep, False)
        clock.mark("simulation")
        strategy_report(exp, prep, u.strategy, K, laws, log)
        clock.mark("report")
    return clock.seconds


def batched_phases(base: dict, us: list[Unit]) -> dict[str, float]:
    """:func:`fleet.sweep.evaluate.evaluate` split into its phases (designs shared as it shares them)."""
    clear_design_cache()
    clock = Phases()
    docs = [apply(base, u.assignments) for u in us]
    exps = [resolve_experiment(doc, EXPERIMENT) for doc in docs]
    clock.mark("resolve")
    preps = [prepared(exp, doc) for exp, doc in zip(exps, docs)]
    clock.mark("prepare")
    runs = []
    for u, exp, prep in zip(us, exps, preps):
        K, laws = gains(exp, prep, u.strategy)
        runs.append(Run(exp, K, prep.aug.Ce, prep.aug.De, prep.models, laws))
    clock.mark("design")
    logs = simulate_many(runs)
    clock.mark("simulation")
    metrics = [run_metrics(exp, log) for exp, log in zip(exps, logs)]  # a sweep writes no report.json
    clock.mark("report")
    for u, exp, prep, m, log in zip(us, exps, preps, metrics, logs):
        row(u, exp, m, log, design_modes(exp, prep, u.strategy))
    clock.mark("result row")
    return clock.seconds


def timed(fn, *args):
    t0, c0 = time.perf_counter(), cpu()
    value = fn(*args)
    return value, time.perf_counter() - t0, cpu() - c0


def stream(base: dict, us: list[Unit], batch: int, client) -> int:
    tasks = [Task(us[k:k + batch]) for k in range(0, len(us), batch)]
    rows = [r for part in run_tasks(base, str(EXPERIMENT), tasks, client=client) for r in part]
    failed = [r["message"] for r in rows if r["status"] != "completed"]
    if failed:
        raise RuntimeError(f"{len(failed)} runs failed, e.g. {failed[0]}")
    return len(rows)


def local_cluster(workers: int):
    import logging

    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.ERROR)
    return cluster, Client(cluster)


def warm(client, base: dict) -> None:
    """Import helilab and load the compiled kernels in every worker before timing."""
    stream(base, units(len(client.scheduler_info()["workers"]), seed=99), 1, client)


def process_cluster(n: int, logdir: Path):
    port = socket.socket()
    port.bind(("127.0.0.1", 0))
    address = f"tcp://127.0.0.1:{port.getsockname()[1]}"
    port.close()
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    dask = shutil.which("dask")
    args = [[dask, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"]]
    args += [[dask, "worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"] for _ in range(n)]
    procs = [subprocess.Popen(a, stdout=open(logdir / f"dask{k}.log", "wb"), stderr=subprocess.STDOUT, env=env,
                              start_new_session=True) for k, a in enumerate(args)]
    return address, procs


def stop(procs) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)


def tuning(exp, base: dict, trials: int) -> None:
    """4. fleet tune's trials/s: serial engine against a LocalCluster of 2 workers (batches of 2 trials)."""
    import tempfile

    from fleet.sweep.tune import Constraints, Group, Space, Tuner, run_study

    tuner = Tuner(exp, Space.of(exp, (1e-3, 1e4), (1e-2, 1e2), scalar_r=True), Constraints())
    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_study(tuner, Group(["centralized"]), trials, f"sqlite:///{tmp}/serial.db", "tpe", 0, progress=False)
        rates["serial"] = trials / (time.perf_counter() - t0)
        cluster, client = local_cluster(2)
        try:
            warm(client, base)
            t0 = time.perf_counter()
            run_study(tuner, Group(["centralized"]), trials, f"sqlite:///{tmp}/local.db", "tpe", 0, progress=False,
                      engine="local", batch=2, client=client)
            rates["local"] = trials / (time.perf_counter() - t0)
        finally:
            client.close()
            cluster.close()
    print(f"4. fleet tune, {trials} trials: serial {rates['serial']:.2f} trials/s, local engine with 2 workers "
          f"(batches of 2) {rates['local']:.2f} trials/s: {rates['local'] / rates['serial']:.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", type=int, default=24, help="scenarios per measurement (default 24)")
    ap.add_argument("--batch", type=int, default=6, help="scenarios per Dask task (default 6)")
    ap.add_argument("--cluster-workers", type=int, default=3, help="dask worker processes of part 3 (default 3)")
    ap.add_argument("--part", type=int, choices=(1, 2, 4), help="run only part 1 (one core), only parts 1-2, "
                    "or only part 4 (tuning); default all four")
    ap.add_argument("--trials", type=int, default=24, help="tuning trials of part 4 (default 24)")
    args = ap.parse_args()
    exp = load_experiment(EXPERIMENT)
    base = base_document(exp)
    us = units(args.scenarios)
    evaluate(base, str(EXPERIMENT), units(3, seed=98))  # compile / load the kernels once: the batch's
    loop_of_single_runs(base, units(1, seed=97))  # and the single run's (a first call loads them from disk)
    print(f"workload: {EXPERIMENT.name}, {args.scenarios} scenarios (design + 20 s at 1 kHz + report each), "
          f"host {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")

    if args.part == 4:
        tuning(exp, base, args.trials)
        return
    n = args.scenarios
    load0 = os.getloadavg()[0]
    single, t_single, c_single = timed(loop_of_single_runs, base, us)
    clear_design_cache()  # the batched call designs its own gains too (the warm-up designed the same ones)
    rows, t_batch, c_batch = timed(evaluate, base, str(EXPERIMENT), us)
    same = np.array_equal(single, [r["followers.elevation"] for r in rows])
    print(f"1. one core: loop of single runs {n / t_single:6.2f} scenarios/s (cpu {c_single:.2f} s); "
          f"batched {n / t_batch:6.2f} scenarios/s (cpu {c_batch:.2f} s)\n"
          f"   batched / loop of single runs: cpu {c_single / c_batch:.2f}x, wall {t_single / t_batch:.2f}x "
          f"(target >= 5x; load average {load0:.1f} -> {os.getloadavg()[0]:.1f}); "
          f"same errors bit for bit: {same}")
    split = {"single run": single_phases(base, us), "batched": batched_phases(base, us)}
    names = list(dict.fromkeys(k for d in split.values() for k in d))
    print("   cpu ms per scenario  " + "".join(f"{k:>12}" for k in names) + f"{'total':>10}")
    for label, d in split.items():
        print(f"   {label:<20} " + "".join(f"{1e3 * d.get(k, 0.0) / n:12.1f}" for k in names)
              + f"{1e3 * sum(d.values()) / n:10.1f}")
    if args.part == 1:
        return

    rates = {}
    for workers in (1, 2):
        cluster, client = local_cluster(workers)
        try:
            warm(client, base)
            n, t, _ = timed(stream, base, us, args.batch, client)
            rates[workers] = n / t
            print(f"2. local engine, {workers} worker(s): {n / t:6.2f} scenarios/s ({t:.1f} s wall)")
        finally:
            client.close()
            cluster.close()
    print(f"   2 workers / 1 worker: {rates[2] / rates[1]:.2f}x (target >= 1.7x)")
    if args.part == 2:
        return

    from dask.distributed import Client

    logdir = Path(os.environ.get("TMPDIR", "/tmp"))
    address, procs = process_cluster(args.cluster_workers, logdir)
    try:
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(args.cluster_workers, timeout=120)
            warm(client, base)
            n, t, _ = timed(stream, base, copy.deepcopy(us), args.batch, client)
            print(f"3. dask scheduler + {args.cluster_workers} worker processes on loopback: {n / t:6.2f} scenarios/s "
                  f"({t:.1f} s wall; {n / t / rates[1]:.2f}x one local worker)")
    finally:
        stop(procs)
    tuning(exp, base, args.trials)


if __name__ == "__main__":
    main()

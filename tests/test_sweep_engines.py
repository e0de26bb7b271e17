"""Sweeps on a real Dask LocalCluster, on a scheduler and workers started as processes, and resumed."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys

import pyarrow.parquet as pq
import pytest
from sweep_helpers import PYTHON, free_port, short_experiment, start, stop, write_yaml
from waits import wait_until

from fleet.sweep.run import run_sweep

GRID = {"strategies": ["serial", "centralized"], "parameters": {
    "step": {"target": "reference.elevation[0].step.magnitude", "values": [5.0, 10.0]},
    "m_h": {"target": "params.m_h", "vehicles": ["heli3"], "low": 1.0, "high": 1.1, "steps": 2, "relative": True}}}
RANDOM = {"mode": "random", "samples": 3, "seed": 2, "strategies": ["decentralized"], "parameters": {
    "K_f": {"target": "params.K_f", "distribution": "normal", "mean": 1.0, "std": 0.05, "relative": True},
    "delay": {"target": "plant.delay", "values": [0.0, 0.01]},
    "seed": {"target": "plant.seed", "values": [1, 2]}}}

NUMERIC = ("l2.", "total.", "followers.", "peak.", "overshoot.", "settling.", "rise.")


def same_rows(a: list[dict], b: list[dict]) -> None:
    assert [(r["scenario"], r["strategy"]) for r in a] == [(r["scenario"], r["strategy"]) for r in b]
    for x, y in zip(a, b):
        assert x["status"] == y["status"]
        for k, v in x.items():
            if k.startswith(NUMERIC):
                assert (math.isnan(v) and math.isnan(y[k])) or v == y[k], k  # bit for bit, any engine


@pytest.mark.slow
@pytest.mark.dask
def test_grid_sweep_on_a_local_cluster_equals_the_serial_engine(tmp_path):
    exp = short_experiment(tmp_path)
    sweep = write_yaml(tmp_path / "grid.yaml", GRID)
    local = run_sweep(exp, sweep, tmp_path / "local", engine="local", workers=2, batch=1, progress=False)
    assert local.ran == 4 and len(local.rows) == 8
    assert all(r["status"] == "completed" for r in local.rows)
    serial = run_sweep(exp, sweep, tmp_path / "serial", engine="serial", progress=False, figures=False)
    same_rows(local.rows, serial.rows)
    table = pq.read_table(tmp_path / "local" / "results.parquet")
    assert table.num_rows == 8 and "followers.elevation" in table.column_names
    assert (tmp_path / "local" / "results.csv").read_text().startswith("\"scenario\",\"strategy\"")
    assert (tmp_path / "local" / "errors-followers.elevation.png").stat().st_size > 10_000
    assert (tmp_path / "local" / "vs-step.png").exists()
    s = local.summary["strategies"]
    assert s["centralized"]["followers.elevation"]["mean"] < s["serial"]["followers.elevation"]["mean"]


@pytest.mark.slow
@pytest.mark.dask
def test_random_sweep_on_a_local_cluster(tmp_path):
    exp = short_experiment(tmp_path)
    result = run_sweep(exp, write_yaml(tmp_path / "random.yaml", RANDOM), tmp_path / "out", engine="local",
                       workers=2, progress=False, figures=False)
    assert [r["scenario"] for r in result.rows] == ["s00000", "s00001", "s00002"]
    assert {r["delay"] for r in result.rows} <= {0.0, 0.01}
    assert all(r["status"] == "completed" and r["followers.elevation"] > 0 for r in result.rows)
    assert result.summary["strategies"]["decentralized"]["share_failed"] == 0.0


@pytest.mark.slow
@pytest.mark.dask
def test_sweep_on_a_scheduler_and_workers_started_as_processes(tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = shutil.which("dask") or pytest.fail("the dask command is not installed")
    procs = [start([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                   tmp_path / "scheduler.log")]
    try:
        for k in range(2):
            procs.append(start([dask, "worker", address, "--nthreads", "1", "--nworkers", "1", "--host", "127.0.0.1",
                                "--no-dashboard", "--name", f"w{k}"], tmp_path / f"worker{k}.log"))
        from dask.distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=120)
        exp = short_experiment(tmp_path)
        result = run_sweep(exp, write_yaml(tmp_path / "grid.yaml", GRID), tmp_path / "out", engine="dask",
                           scheduler=address, batch=1, progress=False, figures=False)
        assert len(result.rows) == 8 and all(r["status"] == "completed" for r in result.rows)
        assert all(p.poll() is None for p in procs)  # the cluster served the sweep and is still up
    finally:
        for p in reversed(procs):
            stop(p)


@pytest.mark.slow
def test_a_killed_sweep_keeps_its_rows_and_resumes(tmp_path):
    exp = short_experiment(tmp_path)
    grid = dict(GRID, strategies=["serial"])
    grid["parameters"] = dict(GRID["parameters"], seed={"target": "plant.seed", "values": [1, 2]})
    sweep = write_yaml(tmp_path / "grid.yaml", grid)  # 8 scenarios
    out = tmp_path / "out"
    proc = start([PYTHON, "-m", "fleet.cli", "sweep", str(exp), "--over", str(sweep), "--out", str(out),
                  "--engine", "serial", "--batch", "1", "--quiet"], tmp_path / "sweep.log")
    try:
        wait_until(lambda: len(list((out / "parts").glob("part-*.parquet"))) >= 2 or proc.poll() is not None, 240,
                   "two finished parts", 0.2, lambda: (tmp_path / "sweep.log").read_text()[-2000:])
    finally:
        stop(proc)
    kept = len(list((out / "parts").glob("part-*.parquet")))
    assert kept >= 2, (tmp_path / "sweep.log").read_text()
    assert not list((out / "parts").glob(".*.tmp"))  # no half-written part
    resumed = run_sweep(exp, sweep, out, engine="serial", progress=False, figures=False)
    assert resumed.skipped >= 2 and resumed.skipped + resumed.ran == 8
    assert sorted(r["scenario"] for r in resumed.rows) == [f"s{k:05d}" for k in range(8)]
    again = run_sweep(exp, sweep, out, engine="serial", progress=False, figures=False)
    assert again.ran == 0 and again.skipped == 8


def test_a_different_sweep_is_not_mixed_into_an_old_directory(tmp_path):
    from fleet.sweep.spec import SweepError

    exp = short_experiment(tmp_path, duration=1.5)
    one = {"strategies": ["serial"], "parameters": {"seed": {"target": "plant.seed", "values": [1]}}}
    run_sweep(exp, write_yaml(tmp_path / "a.yaml", one), tmp_path / "out", engine="serial", progress=False,
              figures=False)
    other = dict(one, parameters={"seed": {"target": "plant.seed", "values": [2]}})
    with pytest.raises(SweepError, match="holds a different sweep"):
        run_sweep(exp, write_yaml(tmp_path / "b.yaml", other), tmp_path / "out", engine="serial", progress=False)


def test_fleet_help_imports_neither_dask_nor_optuna():
    code = ("import sys; from fleet.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('dask', 'distributed', 'optuna', 'pyarrow') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
@pytest.mark.dask
def test_one_client_serves_several_sweeps(tmp_path):
    """An existing client (e.g. a notebook's) runs one sweep after another: the scattered base
    document of one sweep must not clash with the next one's."""
    import logging

    from dask.distributed import Client, LocalCluster

    from fleet.experiment import load_experiment
    from fleet.sweep.engines import Task, run_tasks
    from fleet.sweep.evaluate import Unit
    from fleet.sweep.scenarios import base_document

    exp = load_experiment(short_experiment(tmp_path, duration=1.5))
    base = base_document(exp)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        for k in range(2):
            tasks = [Task([Unit(f"s{k}{j}", "serial", [(("plant", "seed"), j)])]) for j in range(2)]
            rows = [r for part in run_tasks(base, str(exp.path), tasks, client=client) for r in part]
            assert [r["status"] for r in rows] == ["completed", "completed"], rows

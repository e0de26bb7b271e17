"""Where sweep tasks run: in this process, on a Dask LocalCluster, or on an existing Dask cluster.

A task is a batch of runs (:class:`fleet.sweep.evaluate.Unit`) of one experiment; it executes
:func:`fleet.sweep.evaluate.evaluate` and returns its rows. Results are yielded as tasks finish
(``dask.distributed.as_completed``), so the caller can write them as they come. Dask is imported
only when a Dask engine is used. Workers of an existing cluster need helilab importable
(the same version; see README, "Sweeps on a cluster").
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass

from . import ENGINES
from .evaluate import Unit, evaluate


@dataclass
class Task:
    units: list[Unit]


def _failed(task: Task, exc: BaseException) -> list[dict]:
    """Rows for a task that raised (a bug or a lost worker): the sweep goes on and says so."""
    return [{"scenario": u.scenario, "strategy": u.strategy, **u.inputs, "status": "invalid",
             "message": f"task failed: {type(exc).__name__}: {exc}"} for u in task.units]


def run_tasks(base: dict, path: str, tasks: list[Task], engine: str = "local", scheduler: str | None = None,
              workers: int | None = None, dominant_floor: float = 0.0, client=None) -> Iterator[list[dict]]:
    """Yield the rows of every task as it finishes (any order). ``client``: an already connected
    ``dask.distributed.Client`` to use instead of the engine's own (it is left open)."""
    if engine == "serial":
        for task in tasks:
            yield evaluate(base, path, task.units, dominant_floor)
        return
    from dask.distributed import Client, LocalCluster, as_completed

    own, cluster = client is None, None
    if own and engine == "local":
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    elif own and engine == "dask":
        if not scheduler:
            raise ValueError("--engine dask needs --scheduler tcp://HOST:PORT (the address `dask scheduler` prints)")
        client = Client(scheduler, timeout="20s")
    elif own:
        raise ValueError(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
    try:
        [shared] = client.scatter([base], broadcast=True, hash=False)  # a list: a dict would scatter per key
        futures = {client.submit(evaluate, shared, path, t.units, dominant_floor, pure=False): t for t in tasks}
        for future in as_completed(futures):
            task = futures.pop(future)
            try:
                rows = future.result()
            except Exception as exc:  # noqa: BLE001 - a failed task is reported in its rows, the sweep goes on
                rows = _failed(task, exc)
            future.release()
            yield rows
    finally:
        if own:
            client.close()
        if cluster is not None:
            cluster.close()

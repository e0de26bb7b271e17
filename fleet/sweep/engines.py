"""Where sweep tasks run: in this process, on a Dask LocalCluster, or on an existing Dask cluster.

A task is a batch of runs (:class:`fleet.sweep.evaluate.Unit`) of one experiment; it executes
:func:`fleet.sweep.evaluate.evaluate` and returns its rows. Results are yielded as tasks finish
(``dask.distributed.as_completed``), so the caller can write them as they come (a sweep) or submit
more work meanwhile (the tuner's batches of trials, :mod:`fleet.sweep.tune`). Dask is imported
only when a Dask engine is used. Workers of an existing cluster need helilab importable
(the same version; see docs/sweeps-tuning.md, "Joining a cluster").

Security: whoever reaches a Dask scheduler runs code in its workers. The local engine's cluster
speaks TLS with temporary credentials (``distributed.security.Security.temporary()``: a key and
self-signed certificate made in memory for this cluster alone), so no other process can join it
or submit to it. A shared scheduler is reached with the lab's credentials (:func:`tls_security`:
``--tls-ca``, ``--tls-cert``, ``--tls-key``, mutual TLS on a ``tls://`` address); see
``docs/input-limits.md``.
"""

from __future__ import annotations

import logging
import os
import ssl
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError
from ..config.errors import UsageError
from . import ENGINES
from .evaluate import Unit, evaluate


@dataclass
class Task:
    units: list[Unit]


def _failed(task: Task, exc: BaseException) -> list[dict]:
    """Rows for a task that raised (a bug or a lost worker): the sweep goes on and says so."""
    return [{"scenario": u.scenario, "strategy": u.strategy, **u.inputs, "status": "invalid",
             "message": f"task failed: {type(exc).__name__}: {exc}"} for u in task.units]


def tls_security(ca: Path, cert: Path, key: Path):
    """``distributed.security.Security`` for a shared scheduler with mutual TLS: the lab's CA
    certificate, this client's certificate and its private key (PEM files), checked here so that a
    wrong file is one clear error instead of a TLS failure inside Dask."""
    for flag, path in (("--tls-ca", ca), ("--tls-cert", cert), ("--tls-key", key)):
        if not Path(path).is_file():
            raise ConfigError(f"{flag} {path}: no such file")
    try:
        ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=str(ca))
    except (ssl.SSLError, OSError, ValueError) as exc:
        raise ConfigError(f"--tls-ca {ca}: not a CA certificate in PEM ({getattr(exc, 'reason', None) or exc})") from None
    try:
        ssl.create_default_context(ssl.Purpose.SERVER_AUTH).load_cert_chain(str(cert), str(key))
    except (ssl.SSLError, OSError, ValueError) as exc:
        raise ConfigError(f"--tls-cert {cert} / --tls-key {key}: not a certificate and its private key in PEM "
                          f"({getattr(exc, 'reason', None) or exc})") from None
    from distributed.security import Security

    return Security(tls_ca_file=str(ca), tls_client_cert=str(cert), tls_client_key=str(key), require_encryption=True)


def check_scheduler(scheduler: str, security) -> None:
    """A ``tls://`` scheduler needs credentials and credentials need a ``tls://`` scheduler."""
    if security is not None and not scheduler.startswith("tls://"):
        raise ConfigError(f"--scheduler {scheduler}: --tls-ca/--tls-cert/--tls-key need a tls:// scheduler address")
    if security is None and scheduler.startswith("tls://"):
        raise ConfigError(f"--scheduler {scheduler}: a TLS scheduler needs --tls-ca, --tls-cert and --tls-key")


class Pool:
    """Tasks of :func:`fleet.sweep.evaluate.evaluate` on an engine, submitted at any time and collected
    as they finish (the sweep submits all at once, the tuner keeps a few batches of trials in flight).

    ``with Pool(base, path, engine, ...) as pool: pool.submit(task); for task, rows in pool.finished(): ...``.
    ``client``: an already connected ``dask.distributed.Client`` to use instead of the engine's own
    (it is left open). ``security``: the credentials of a shared scheduler (:func:`tls_security`). ``slots`` is how many tasks keep every worker busy (2 per worker thread; 1 serially).
    """

    def __init__(self, base: dict, path: str, engine: str = "local", scheduler: str | None = None,
                 workers: int | None = None, dominant_floor: float = 0.0, client=None, security=None):
        if engine not in ENGINES:
            raise UsageError(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
        if engine == "dask" and client is None and not scheduler:
            raise UsageError("--engine dask needs --scheduler tls://HOST:PORT (the address `dask scheduler` prints)")
        self.base, self.path, self.engine, self.dominant_floor = base, path, engine, dominant_floor
        self.scheduler, self.workers, self.security = scheduler, workers, security
        if engine == "dask" and client is None:
            check_scheduler(scheduler, security)
        self.client, self._own, self._cluster = client, client is None, None
        self._queue: list[Task] = []  # serial engine
        self._futures: dict = {}

    def __enter__(self) -> Pool:
        if self.engine == "serial" and self.client is None:
            return self
        from dask.distributed import Client, LocalCluster, as_completed
        from distributed.security import Security

        if self.client is None and self.engine == "local":  # TLS with credentials made for this cluster only
            self._cluster = LocalCluster(n_workers=self.workers or os.cpu_count() or 1, threads_per_worker=1,
                                         processes=True, host="127.0.0.1", dashboard_address=None,
                                         silence_logs=logging.ERROR, security=Security.temporary())
            self.client = Client(self._cluster)
        elif self.client is None:
            self.client = Client(self.scheduler, timeout="20s", security=self.security)
        [self._shared] = self.client.scatter([self.base], broadcast=True, hash=False)  # a list: a dict would scatter per key
        self._done = as_completed()
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None and self._own:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    @property
    def slots(self) -> int:
        if self.client is None:
            return 1
        return 2 * max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))

    def submit(self, task: Task) -> None:
        if self.client is None:
            self._queue.append(task)
            return
        future = self.client.submit(evaluate, self._shared, self.path, task.units, self.dominant_floor, pure=False)
        self._futures[future] = task
        self._done.add(future)

    def finished(self) -> Iterator[tuple[Task, list[dict]]]:
        """(task, rows) of every submitted task as it finishes, also of tasks submitted meanwhile."""
        if self.client is None:
            while self._queue:
                task = self._queue.pop(0)
                yield task, evaluate(self.base, self.path, task.units, self.dominant_floor)
            return
        for future in self._done:
            task = self._futures.pop(future)
            try:
                rows = future.result()
            except Exception as exc:  # noqa: BLE001 - a failed task is reported in its rows, the work goes on
                rows = _failed(task, exc)
            future.release()
            yield task, rows


def run_tasks(base: dict, path: str, tasks: list[Task], engine: str = "local", scheduler: str | None = None,
              workers: int | None = None, dominant_floor: float = 0.0, client=None,
              security=None) -> Iterator[list[dict]]:
    """Yield the rows of every task as it finishes (any order); ``client``, ``security`` as for :class:`Pool`."""
    with Pool(base, path, engine, scheduler, workers, dominant_floor, client, security) as pool:
        for task in tasks:
            pool.submit(task)
        for _, rows in pool.finished():
            yield rows

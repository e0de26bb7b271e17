"""The Zenoh bus as a :class:`fleet.backend.Backend`: the supervisor flies the strategy with rig and
agent processes and its recorder returns the same :class:`fleet.runlog.RunLog` as the simulator.
Registered as the backend ``bus`` (:data:`fleet.backend.BUILTIN`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..backend import BackendKind, register
from .supervisor import BusPlan, BusRunError, RunInterrupted, Supervisor


class BusBackend:
    """Fly over the bus as ``plan`` says (lockstep or realtime, hosted or external router)."""

    name = "bus"

    def __init__(self, plan: BusPlan | None = None, workdir: Path | str = "bus"):
        self.plan = plan or BusPlan()
        self.workdir = Path(workdir)

    def fly(self, exp, strategy, K, laws, prep, progress):
        return Supervisor(exp, strategy, K, prep.models, self.plan, self.workdir).run(progress)


def bus_plan(exp, options: Any = None) -> BusPlan:
    """The bus plan of the experiment's ``backend`` section (its defaults live there), with the
    command line's overrides (``fleet run``'s ``mode``, ``connect``, ``security``, ``lowlatency``,
    ``recorder_sync``; absent or None: the section's value)."""
    from .hosttuning import HostSettings

    def option(name: str):
        return getattr(options, name, None)

    b = exp.backend
    return BusPlan(mode=option("mode") or b.mode, connect=option("connect") or b.connect, remote_rigs=b.remote_rigs,
                   remote_agents=b.remote_agents, rig_timeout=b.rig_timeout,
                   safety=b.safety.model_dump(exclude_none=True) if b.safety else None,
                   host_tuning=HostSettings.parse(b.host_tuning).to_config(),
                   lowlatency=b.lowlatency if option("lowlatency") is None else option("lowlatency"),
                   recorder_sync=b.recorder_sync if option("recorder_sync") is None else option("recorder_sync"),
                   layout=b.layout, direct=b.direct,
                   security_file=option("security") or (exp.path.parent / b.security if b.security else None))


def open_bus(exp, options: Any, out: Path) -> BusBackend:
    """The bus backend of a run writing into ``out`` (its processes' files in ``out/bus``); the lab
    security file is loaded here, before the design, so that a bad one is refused first."""
    plan = bus_plan(exp, options)
    if plan.security_file:
        from .security import load_security

        load_security(plan.security_file)
    return BusBackend(plan, Path(out) / "bus")


register(BackendKind("bus", open_bus, failures=(BusRunError, ConnectionError), interruptions=(RunInterrupted,)))

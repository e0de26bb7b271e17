"""The Zenoh bus as a :class:`fleet.backend.Backend`: the supervisor flies the strategy with rig and
agent processes and its recorder returns the same :class:`fleet.runlog.RunLog` as the simulator."""

from __future__ import annotations

from pathlib import Path

from .supervisor import BusPlan, Supervisor


class BusBackend:
    """Fly over the bus as ``plan`` says (lockstep or realtime, hosted or external router)."""

    name = "bus"

    def __init__(self, plan: BusPlan | None = None, workdir: Path | str = "bus"):
        self.plan = plan or BusPlan()
        self.workdir = Path(workdir)

    def fly(self, exp, strategy, K, laws, prep, progress):
        return Supervisor(exp, strategy, K, prep.models, self.plan, self.workdir).run(progress)

"""``fleet rig`` says what it does: connecting, that no router answers yet (and
that it keeps trying), connected, waiting to be armed, armed for run N, finished, refused (why);
zenoh's internal log lines stay out of a successful run's console."""

from __future__ import annotations

import pytest
import yaml

from procs import fleet_process, stop
from test_bus_run import short_experiment
from waits import wait_log, wait_until

from fleet.bus.backend import BusBackend
from fleet.bus.session import free_tcp_port, tcp_endpoint
from fleet.bus.supervisor import BusPlan, BusRunError
from fleet.pipeline import prepare, run_strategy

pytestmark = pytest.mark.bus


def test_rig_console_from_no_router_to_a_finished_and_a_refused_run(tmp_path, capfd, monkeypatch):
    monkeypatch.delenv("RUST_LOG", raising=False)
    endpoint = tcp_endpoint(free_tcp_port())
    exp = short_experiment(tmp_path, duration=0.2, remote_rigs=["heli1"], connect=[endpoint])
    params = tmp_path / "heli1.yaml"
    params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[0].params}))
    log = tmp_path / "rig.log"
    rig = fleet_process("rig", "--vehicle", "tandem3dof", "--id", "heli1", "--params", str(params),
                        "--fleet", exp.name, "--connect", endpoint, log=log)
    router = other = None
    try:
        lines = wait_log(log, "no router answers", 60).splitlines()
        assert f"fleet rig: heli1: connecting to {endpoint}" in lines
        assert any(ln.startswith(f"fleet rig: heli1: no router answers at {endpoint} within ") and
                   ln.endswith("s; still trying (Ctrl-C to stop)") for ln in lines)
        assert rig.poll() is None  # it keeps trying
        router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
        lines = wait_log(log, "waiting to be armed", 60).splitlines()
        assert lines.index("fleet rig: heli1: connected") < lines.index("fleet rig: heli1: waiting to be armed")
        plan = BusPlan(mode="lockstep", connect=[endpoint], remote_rigs=["heli1"], rig_timeout=30.0)
        _, report = run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, tmp_path / "bus"))
        assert report["status"] == "completed", report["message"]
        console = capfd.readouterr()  # the supervisor's zenoh session leaks no internal (coloured) log lines
        assert "ERROR" not in console.out + console.err and "\x1b[" not in console.out + console.err, console
        lines = wait_log(log, "finished run", 30).splitlines()
        said = [ln for ln in lines if ln.startswith("fleet rig: heli1: ")]
        end = max(i for i, ln in enumerate(said) if "finished run" in ln)
        run = said[end].split()[-1]
        assert said[end - 2:end + 1] == [f"fleet rig: heli1: armed for run {run}", f"fleet rig: heli1: running run {run}",
                                         f"fleet rig: heli1: finished run {run}"]
        wait_until(lambda: log.read_text().splitlines().count("fleet rig: heli1: waiting to be armed") >= 2, 10,
                   "the rig waiting to be armed for the next run", 0.2, lambda: log.read_text()[-3000:])
        stop(rig)
        rig = None
        params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": {**exp.vehicles[0].params, "m_h": 1.6}}))
        other_log = tmp_path / "other.log"
        other = fleet_process("rig", "--vehicle", "tandem3dof", "--id", "heli1", "--params", str(params),
                              "--fleet", exp.name, "--connect", endpoint, log=other_log)
        wait_log(other_log, "waiting to be armed", 60)
        with pytest.raises(BusRunError, match="this rig has 1.6"):
            run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, tmp_path / "bus2"))
        lines = wait_log(other_log, "refused run", 30).splitlines()
        refused = [ln for ln in lines if "refused run" in ln][0]
        assert refused.startswith("fleet rig: heli1: refused run ")
        assert refused.endswith(f"experiment {exp.name!r}: parameter m_h of heli1 is 1.44, this rig has 1.6")
    finally:
        for proc in (rig, other, router):
            if proc is not None:
                stop(proc)

"""The dashboard end to end in a real headless Chromium (Debian's /usr/bin/chromium via Playwright).

A lockstep bus run of three simulated rigs (`fleet run --backend bus` joined to a `fleet router`,
every process real and ended by its PID) is watched by `fleet dashboard`; the tests read the
page's own state (``window.helilab``), not pixels. First the stop without the password is refused
(403) and the run goes on; then the STOP button lands every rig and the run ends ``aborted``.
A screenshot of the page during the run is written to $HELILAB_ARTIFACTS (or the test's tmp dir).
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

import pytest
import yaml

from procs import fleet_process, kill_pid, stop
from test_bus_faults import finish, start_run, wait_running, wait_safe, write_experiment

from fleet.bus.session import free_tcp_port, tcp_endpoint

CHROMIUM = "/usr/bin/chromium"
VEHICLES = ["heli1", "heli2", "heli3"]
pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.bus,
              pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"no {CHROMIUM} (apt-get install chromium)")]


def artefacts(tmp: Path) -> Path:
    path = Path(os.environ.get("HELILAB_ARTIFACTS", tmp))
    path.mkdir(parents=True, exist_ok=True)
    return path


def wait_for(predicate, timeout: float, what: str, period: float = 0.2, detail=lambda: ""):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"{what} within {timeout:g} s {detail()}")


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A long lockstep run of three rigs on a router, and a dashboard watching it."""
    tmp = tmp_path_factory.mktemp("dashboard")
    endpoint = tcp_endpoint(free_tcp_port())
    path = write_experiment(tmp, mode="lockstep", duration=600.0, rate=500.0, connect=[endpoint])
    fleet = yaml.safe_load(path.read_text())["name"]
    router = fleet_process("router", "--listen", endpoint, log=tmp / "router.log")
    out = tmp / "out"
    proc = start_run(path, out)
    pids = {"router": router.pid}
    port = free_tcp_port()
    dashboard = None
    try:
        pids.update(wait_running(out, ticks=20, timeout=240))
        dashboard = fleet_process("dashboard", "--connect", endpoint, "--fleet", fleet, "--listen", f"127.0.0.1:{port}",
                                  log=tmp / "dashboard.log")
        token = wait_for(lambda: re.findall(r"stop token (\S+)", (tmp / "dashboard.log").read_text()), 60,
                         "the dashboard printing its token")[0]
        yield {"url": f"http://127.0.0.1:{port}/", "token": token, "out": out, "proc": proc, "tmp": tmp,
               "fleet": fleet}
    finally:
        if dashboard is not None:
            stop(dashboard)
        if (out / "bus" / "pids.json").is_file():  # also when the run never got going
            pids.update(json.loads((out / "bus" / "pids.json").read_text()))
        finish(proc, pids, timeout=1)
        kill_pid(router.pid)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-dev-shm-usage"])
        try:
            yield chromium
        finally:
            chromium.close()


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1300, "height": 1150})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url)
    return page, errors


def vehicles_receiving(page, fleet: str, points: int = 10) -> bool:
    """Whether the charts of all three vehicles have data and their rigs and agents run."""
    state = page.evaluate("() => window.helilab.vehicles")
    keys = [f"{fleet}/{v}" for v in VEHICLES]
    return all(k in state and state[k]["points"] >= points and state[k]["samples"] > 0
               and (state[k].get("status") or {}).get("rig", {}).get("code") == "RUNNING" for k in keys)


def test_stop_without_the_password_is_refused_and_the_run_goes_on(live_run, browser):
    page, errors = open_page(browser, live_run["url"])  # no #token: the password field stays empty
    try:
        page.wait_for_function("() => window.helilab.ws === 'open'", timeout=30_000)
        wait_for(lambda: vehicles_receiving(page, live_run["fleet"]), 60, "data for all three vehicles",
                 detail=lambda: page.evaluate("() => JSON.stringify(window.helilab.vehicles)"))
        page.keyboard.press("Space")  # the shortcut, with no password
        page.wait_for_function("() => window.helilab.stop && window.helilab.stop.status !== 'pending'",
                               timeout=10_000)
        assert page.evaluate("() => window.helilab.stop.status") == 403
        assert "refused" in page.inner_text("#stopresult")
        page.fill("#password", "not-the-token")
        page.click("#stop")
        page.wait_for_function("() => window.helilab.stop.status === 403", timeout=10_000)
        ticks = page.evaluate("() => window.helilab.vehicles")
        page.wait_for_function("(before) => Object.entries(window.helilab.vehicles).every(([k, v]) => v.tick > before[k].tick)",
                               arg=ticks, timeout=30_000)  # every vehicle moved on after the refusals
        later = page.evaluate("() => window.helilab.vehicles")
        assert live_run["proc"].poll() is None, "the run must go on"
        for key, v in later.items():  # still flying: every vehicle moved on
            assert v["tick"] > ticks[key]["tick"] and v["status"]["rig"]["code"] == "RUNNING", (key, v)
        assert not errors
    finally:
        page.close()


def test_stop_button_lands_every_rig_and_the_run_ends_aborted(live_run, browser):
    out, tmp = live_run["out"], live_run["tmp"]
    page, errors = open_page(browser, live_run["url"] + "#token=" + live_run["token"])
    try:
        page.wait_for_function("() => window.helilab.ws === 'open'", timeout=30_000)
        wait_for(lambda: vehicles_receiving(page, live_run["fleet"], points=30), 60, "data for all three vehicles",
                 detail=lambda: page.evaluate("() => JSON.stringify(window.helilab.vehicles)"))
        shot = artefacts(tmp) / "dashboard-live.png"
        page.screenshot(path=str(shot), full_page=True)
        print(f"ARTEFACT screenshot {shot}")
        t_stop = time.time()
        page.click("#stop")
        page.wait_for_function("() => window.helilab.stop && window.helilab.stop.status !== 'pending'",
                               timeout=10_000)
        stop_result = page.evaluate("() => window.helilab.stop")
        assert stop_result["status"] == 200, stop_result
        assert stop_result["body"]["sent"][0]["fleet"] == live_run["fleet"]
        events = wait_safe(out, set(VEHICLES), timeout=30)
        assert set(events) == set(VEHICLES), events
        for vid, event in events.items():
            print(f"MEASURED dashboard stop: {vid} safe {event['t_safe'] - t_stop:.2f} s after the click")
            assert event["reason"].startswith("emergency stop") and event["landed"], event
            assert event["t_trigger"] - t_stop < 5.0
        assert live_run["proc"].wait(timeout=60) != 0
        report = json.loads((out / "report.json").read_text())
        assert report["status"].startswith("aborted") and "emergency stop" in report["status"]
        # the page shows it too: every rig aborted, with its safe-state event
        page.wait_for_function("""fleet => ['heli1', 'heli2', 'heli3'].every(v => {
            const s = window.helilab.vehicles[fleet + '/' + v];
            return s && s.safe && s.status.rig.code === 'ABORTED'; })""", arg=live_run["fleet"], timeout=20_000)
        page.screenshot(path=str(artefacts(tmp) / "dashboard-stopped.png"), full_page=True)
        assert not errors
    finally:
        page.close()


def test_log_browsing_shows_the_finished_run(live_run, browser, tmp_path):
    """`fleet dashboard DIR` on the aborted run: the same views, the stop disabled."""
    out = live_run["out"]
    wait_for(lambda: (out / "log.npz").is_file(), 60, "the aborted run's log")
    port = free_tcp_port()
    proc = fleet_process("dashboard", str(out), "--listen", f"127.0.0.1:{port}", log=tmp_path / "browse.log")
    try:
        wait_for(lambda: "stop token" in (tmp_path / "browse.log").read_text(), 60, "the log dashboard starting")
        page, errors = open_page(browser, f"http://127.0.0.1:{port}/")
        try:
            page.wait_for_function("() => window.helilab.loaded === true", timeout=30_000)
            state = page.evaluate("() => window.helilab.vehicles")
            assert sorted(k.split("/")[1] for k in state) == VEHICLES
            assert all(v["points"] > 100 and v["status"]["run"]["code"] == "aborted"
                       for v in state.values()), state
            assert page.is_disabled("#stop") and not errors
        finally:
            page.close()
    finally:
        stop(proc)

"""The dashboard end to end in a real headless Chromium (Debian's /usr/bin/chromium via Playwright).

A lockstep bus run of three simulated rigs (`fleet run --backend bus` joined to a `fleet router`,
every process real and ended by its PID) is watched by `fleet dashboard`; the tests read the
page's own state (``window.helilab``), not pixels. First the stop without the password is refused
(403) and the run goes on; then the STOP button lands every rig and the run ends ``aborted``.
A screenshot of the page during the run is written to $HELILAB_ARTIFACTS (or the test's tmp dir).
Then pages of other origins (another port of 127.0.0.1; a name a rebinding DNS points at
127.0.0.1) read nothing and stop nothing, even knowing the token.
"""

from __future__ import annotations

import http.server
import json
import os
import re
import threading
import time
from pathlib import Path

import pytest
import yaml

from procs import fleet_process, kill_pid, stop
from test_bus_faults import finish, start_run, wait_running, wait_safe, write_experiment
from test_dashboard_guard import post_stop
from waits import wait_until

from fleet import wire
from fleet.bus.protocol import Control, Outbox
from fleet.bus.session import free_tcp_port, open_client, tcp_endpoint

CHROMIUM = "/usr/bin/chromium"
VEHICLES = ["heli1", "heli2", "heli3"]
pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.bus,
              pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"no {CHROMIUM} (apt-get install chromium)")]


def artefacts(tmp: Path) -> Path:
    path = Path(os.environ.get("HELILAB_ARTIFACTS", tmp))
    path.mkdir(parents=True, exist_ok=True)
    return path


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
        log = tmp / "dashboard.log"
        dashboard = fleet_process("dashboard", "--connect", endpoint, "--fleet", fleet, "--listen", f"127.0.0.1:{port}",
                                  "--stop-port", str(free_tcp_port()), log=log)
        token = wait_until(lambda: re.findall(r"stop token (\S+)", log.read_text()), 60,
                           "the dashboard printing its token", 0.2, lambda: log.read_text()[-2000:])[0]
        yield {"url": f"http://127.0.0.1:{port}/", "token": token, "out": out, "proc": proc, "tmp": tmp,
               "fleet": fleet}
    finally:
        if dashboard is not None:
            stop(dashboard)
        if (out / "bus" / "pids.json").is_file():  # also when the run never got going
            pids.update(json.loads((out / "bus" / "pids.json").read_text()))
        finish(proc, pids, timeout=1)
        kill_pid(router.pid)


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage"]


@pytest.fixture(scope="module")
def playwright():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def browser(playwright):
    chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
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
    page, errors = open_page(browser, live_run["url"])  # no #token: no data either
    try:
        page.wait_for_function("() => document.getElementById('link').textContent === 'enter the token'",
                               timeout=30_000)
        assert page.evaluate("() => window.helilab.messages") == 0
        page.close()
        page, errors = open_page(browser, live_run["url"] + "#token=" + live_run["token"])
        page.wait_for_function("() => window.helilab.ws === 'open'", timeout=30_000)
        wait_until(lambda: vehicles_receiving(page, live_run["fleet"]), 60, "data for all three vehicles", 0.2,
                   detail=lambda: page.evaluate("() => JSON.stringify(window.helilab.vehicles)"))
        page.fill("#password", "")
        page.evaluate("() => document.activeElement.blur()")  # Space in the field types a space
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
        wait_until(lambda: vehicles_receiving(page, live_run["fleet"], points=30), 60, "data for all three vehicles",
                   0.2, detail=lambda: page.evaluate("() => JSON.stringify(window.helilab.vehicles)"))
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
    wait_until(lambda: (out / "log.npz").is_file(), 60, "the aborted run's log", 0.2)
    port = free_tcp_port()
    proc = fleet_process("dashboard", str(out), "--listen", f"127.0.0.1:{port}", log=tmp_path / "browse.log")
    try:
        wait_until(lambda: "stop token" in (tmp_path / "browse.log").read_text(), 60, "the log dashboard starting", 0.2,
                   lambda: (tmp_path / "browse.log").read_text()[-2000:])
        token = re.findall(r"stop token (\S+)", (tmp_path / "browse.log").read_text())[0]
        page, errors = open_page(browser, f"http://127.0.0.1:{port}/#token={token}")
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


EVIL_PAGE = """<!doctype html><meta charset="utf-8"><title>not the dashboard</title><script>
const D = "127.0.0.1:%(page)d", S = "127.0.0.1:%(stop)d", T = "%(token)s";
const results = window.results = {ws: {opened: false, messages: 0}, plain: {opened: false, messages: 0}};
function proto(t) { return "helilab.token." + btoa(t).replace(/\\+/g, "-").replace(/\\//g, "_").replace(/=+$/, ""); }
async function attempt(what, f) { try { results[what] = await f(); } catch (e) { results[what] = "error: " + e; } }
function socket(what, protocols) {   // the live state, the rigs, the log
  return new Promise(done => {
    const ws = new WebSocket(`ws://${D}/ws`, protocols);
    ws.onopen = () => { results[what].opened = true; };
    ws.onmessage = () => { results[what].messages++; };
    ws.onclose = () => done();
    setTimeout(done, 5000);
  });
}
(async () => {
  await socket("ws", ["helilab", proto(T)]);   // with the (leaked) token
  await socket("plain", []);                   // as any page would

  await attempt("info", async () => (await fetch(`http://${D}/api/info`, {headers: {"X-Helilab-Token": T}})).text());
  await attempt("nocors", async () => { const r = await fetch(`http://${D}/api/info`, {mode: "no-cors"});
                                        return r.type + ":" + await r.text(); });
  await attempt("stop", async () => (await fetch(`http://${S}/stop`, {method: "POST", body: T})).text());
  results.done = true;
})();
</script>"""


@pytest.fixture(scope="module")
def idle_dashboard(tmp_path_factory):
    """A router, ``fleet dashboard`` on it, and a supervisor session that started fleet ``origin-lab``
    and counts the ABORTs on its control key."""
    tmp = tmp_path_factory.mktemp("origin")
    endpoint = tcp_endpoint(free_tcp_port())
    router = fleet_process("router", "--listen", endpoint, log=tmp / "router.log")
    port = free_tcp_port()
    log = tmp / "dashboard.log"
    dash = fleet_process("dashboard", "--connect", endpoint, "--listen", f"127.0.0.1:{port}",
                         "--stop-port", str(free_tcp_port()), log=log)
    session = None
    try:
        token = wait_until(lambda: re.findall(r"stop token (\S+)", log.read_text()), 60, "the dashboard's token", 0.2,
                           lambda: log.read_text()[-2000:])[0]
        stop_port = int(re.findall(r"stop endpoint http://[^:]+:(\d+)/", log.read_text())[0])
        session = open_client([endpoint], timeout=30.0)
        aborts = []
        sub = session.declare_subscriber("helilab/origin-lab/abort", lambda s: aborts.append(
            int(wire.decode(s.payload.to_bytes()).payload[0])))
        control = Outbox(session, "helilab/origin-lab/control", wire.Kind.CONTROL)
        control.send([Control.START, 5, 0.0])
        yield {"port": port, "stop_port": stop_port, "token": token, "aborts": aborts, "control": control}
        control.close()
        sub.undeclare()
    finally:
        stop(dash)
        if session is not None:
            session.close()
        kill_pid(router.pid)


class EvilSite:
    """Another origin: an HTTP server on another port of 127.0.0.1 serving one page."""

    def __init__(self, html: str):
        body = html.encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - http.server's name
                self.send_response(200)
                self.send_header("Content-Type", "text/html; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args):
                pass

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=5)


def test_a_page_of_another_origin_reads_nothing_and_stops_nothing(idle_dashboard, browser):
    """Even with the token (leaked), a page on another port of 127.0.0.1 gets no WebSocket message,
    no /api answer and no stop; the dashboard's own page, with the same token, reads the state."""
    d = idle_dashboard
    own, errors = open_page(browser, f"http://127.0.0.1:{d['port']}/#token={d['token']}")
    try:  # the control: the same token from the dashboard's own origin reads the fleet
        page_state = lambda: own.evaluate("() => JSON.stringify(window.helilab.lastState || {})")  # noqa: E731
        wait_until(lambda: d["control"].send([Control.START, 5, 0.0]) and "origin-lab" in page_state(), 30,
                   "the dashboard's own page reading the fleet", 0.2)
        assert not errors
    finally:
        own.close()
    site = EvilSite(EVIL_PAGE % {"page": d["port"], "stop": d["stop_port"], "token": d["token"]})
    page, _ = open_page(browser, site.url)
    try:
        page.wait_for_function("() => window.results && window.results.done === true", timeout=60_000)
        results = page.evaluate("() => window.results")
    finally:
        page.close()
        site.close()
    assert results["ws"] == results["plain"] == {"opened": False, "messages": 0}, results
    assert results["info"].startswith("error"), results  # CORS: no answer readable
    assert results["nocors"] == "opaque:", results
    assert results["stop"].startswith("error"), results
    # the marker: a stop with the token from here, answered once its ABORT is sent; the dashboard's
    # ABORTs travel its one session in order, so one from the page would be in before this one
    assert post_stop(d["stop_port"], d["token"])[0] == 200
    wait_until(lambda: Control.ABORT in d["aborts"], 30, "the ABORT of the stop sent from the test", 0.2)
    assert d["aborts"].count(Control.ABORT) == 1, "a page of another origin stopped the fleet"


def test_a_rebinding_dns_name_reads_nothing(idle_dashboard, playwright):
    """``evil.test`` resolved to 127.0.0.1 (Chromium's resolver rule): the browser deems the page
    same-origin with the dashboard, the dashboard sees ``Host: evil.test:PORT`` and refuses."""
    d = idle_dashboard
    chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=[
        *CHROMIUM_FLAGS, "--host-resolver-rules=MAP evil.test 127.0.0.1"])
    try:
        page = chromium.new_page()
        answer = page.goto(f"http://evil.test:{d['port']}/#token={d['token']}")
        assert answer.status == 403
        status = page.evaluate("""async ([t]) => (await fetch('/api/info', {headers: {'X-Helilab-Token': t}})).status""",
                               [d["token"]])
        assert status == 403
        opened = page.evaluate("""([port, t]) => new Promise(done => {
            const p = "helilab.token." + btoa(t).replace(/\\+/g, "-").replace(/\\//g, "_").replace(/=+$/, "");
            const ws = new WebSocket(`ws://evil.test:${port}/ws`, ["helilab", p]);
            ws.onmessage = () => done("message"); ws.onclose = () => done("closed");
            setTimeout(() => done("timeout"), 5000); })""", [d["port"], d["token"]])
        assert opened == "closed"
    finally:
        chromium.close()

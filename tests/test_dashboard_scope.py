"""The dashboard as a scope, in a real headless Chromium (Playwright, /usr/bin/chromium) on a real bus:
a router, a dashboard and two real ``fleet replay`` processes (one looping: a live fleet; one played
once: a finished fleet). Pause, time window, drag-zoom, signal choice, finished fleets collapsed below
live ones, labelled axes, human values; and a run folder's page: limits drawn, a completed run a calm
"landed" state. The checks read the page's own state and DOM (``window.helilab``), not pixels."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pytest
from procs import fleet_process, stop
from test_export import run_folder
from waits import wait_until

from fleet.bus.session import free_tcp_port, tcp_endpoint

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]
pytestmark = [pytest.mark.bus, pytest.mark.browser, pytest.mark.slow,
              pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"no {CHROMIUM} (apt-get install chromium)")]
LIVE, DONE = "@replay/looping", "@replay/played"


def token_of(log: Path) -> str:
    return wait_until(lambda: re.findall(r"stop token (\S+)", log.read_text()), 60, "the dashboard's token")[0]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return run_folder(tmp_path_factory.mktemp("scope-run"), duration=3.0)


@pytest.fixture(scope="module")
def bus_page(tmp_path_factory, folder):
    """A dashboard on a router with a finished replay and a looping one; yields its URL."""
    tmp = tmp_path_factory.mktemp("scope")
    endpoint, port = tcp_endpoint(free_tcp_port()), free_tcp_port()
    procs = [fleet_process("router", "--listen", endpoint, log=tmp / "router.log")]
    try:
        procs.append(fleet_process("dashboard", "--connect", endpoint, "--listen", f"127.0.0.1:{port}",
                                   "--stop-port", str(free_tcp_port()), log=tmp / "dashboard.log"))
        wait_until(lambda: "connected to the bus" in (tmp / "dashboard.log").read_text(), 60, "the dashboard on the bus")
        once = fleet_process("replay", str(folder), "--connect", endpoint, "--fleet", "played", "--quiet",
                             log=tmp / "once.log")
        procs.append(once)
        assert once.wait(timeout=60) == 0, (tmp / "once.log").read_text()
        procs.append(fleet_process("replay", str(folder), "--connect", endpoint, "--fleet", "looping", "--loop",
                                   "--quiet", log=tmp / "loop.log"))
        yield f"http://127.0.0.1:{port}/#token={token_of(tmp / 'dashboard.log')}"
    finally:
        for proc in reversed(procs):
            stop(proc)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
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


def card_id(key: str) -> str:
    """The CSS selector of a vehicle's card (app.js: safeId)."""
    return "#v-" + re.sub(r"[^A-Za-z0-9_-]", "_", key)


def inspect(page, key: str, group: str = "outputs"):
    return page.evaluate("([k, g]) => window.helilab.inspect(k, g)", [key, group])


def test_finished_fleets_are_collapsed_below_the_live_ones(bus_page, browser):
    page, errors = open_page(browser, bus_page)
    try:
        page.wait_for_function(f"""() => document.querySelector('#live [data-fleet="{LIVE}"] .u-over') &&
                                          document.querySelector('#finished-fleets [data-fleet="{DONE}"]')""",
                               timeout=60_000)
        assert page.is_visible(f'#live [data-fleet="{LIVE}"] .vehicle')
        assert not page.is_visible(f'#finished-fleets [data-fleet="{DONE}"] .vehicle')  # collapsed
        assert page.evaluate("() => document.getElementById('finished').open") is False
        assert "1 finished fleet" in page.inner_text("#finished summary")
        live_row = page.inner_text(f'#live [data-fleet="{LIVE}"] .fleet')
        assert "replay" in live_row and "flying" in live_row
        page.click("#finished summary")  # opened on demand, below the live fleet
        page.wait_for_selector(f'#finished-fleets [data-fleet="{DONE}"] .vehicle', state="visible")
        live_box = page.locator(f'#live [data-fleet="{LIVE}"]').bounding_box()
        done_box = page.locator(f'#finished-fleets [data-fleet="{DONE}"]').bounding_box()
        assert done_box["y"] > live_box["y"] + live_box["height"] - 1
        assert not errors
    finally:
        page.close()


def test_pause_window_zoom_and_signal_choice(bus_page, browser):
    page, errors = open_page(browser, bus_page)
    key = f"{LIVE}/heli1"
    try:
        wait_until(lambda: (i := inspect(page, key)) and i["n"] > 20, 60, "the live chart filling")
        shown = inspect(page, key)
        assert "time t [s] (run clock)" in shown["axes"] and "deg" in shown["axes"]  # labelled axes
        assert "V" in inspect(page, key, "inputs")["axes"]

        page.select_option("#window", "5")  # the time window
        wait_until(lambda: (x := inspect(page, key)["x"]) and x[1] - x[0] <= 5.0 + 1e-6, 10, "a 5 s window")

        page.keyboard.press("p")  # pause: the charts freeze while the data keeps coming
        assert page.evaluate("() => window.helilab.paused") is True
        frozen = inspect(page, key)
        points = page.evaluate(f"() => window.helilab.vehicles['{key}'].points")
        wait_until(lambda: page.evaluate(f"() => window.helilab.vehicles['{key}'].points") > points + 10, 10,
                   "frames arriving while paused")
        assert inspect(page, key)["last"] == frozen["last"] and inspect(page, key)["x"] == frozen["x"]
        page.click("#pause")  # resume
        wait_until(lambda: inspect(page, key)["last"] != frozen["last"], 10, "the charts moving again")

        box = page.locator(f"{card_id(key)} .chart.outputs .u-over").bounding_box()
        y = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + box["width"] * 0.3, y)
        page.mouse.down()
        page.mouse.move(box["x"] + box["width"] * 0.6, y, steps=5)
        page.mouse.up()  # a dragged time window: every chart of every vehicle shows it, paused
        zoom = wait_until(lambda: page.evaluate("() => window.helilab.zoom"), 5, "the zoom window")
        assert page.evaluate("() => window.helilab.paused") is True
        for other in (f"{LIVE}/heli2", f"{LIVE}/heli3"):
            assert inspect(page, other)["x"] == pytest.approx(zoom)
        assert inspect(page, key, "inputs")["x"] == pytest.approx(zoom)
        page.click("#unzoom")
        assert page.evaluate("() => window.helilab.zoom") is None and page.evaluate("() => window.helilab.paused") is False

        page.check("#show-states")  # choice of signals
        states = wait_until(lambda: inspect(page, key, "states"), 10, "the states chart")
        assert states["visible"] and "pitch [deg]" in states["labels"] and "elevation_rate [deg/s]" in states["labels"]
        page.uncheck("#show-outputs")
        assert not page.is_visible(f"{card_id(key)} .chart-box.outputs")
        page.check("#show-outputs")
        page.click(f"{card_id(key)} .chart-box.inputs .key >> text=V_b [V]")
        # series: t; V_f max, min, its two limits; V_b max, min, ...
        wait_until(lambda: inspect(page, key, "inputs")["shown"][5:7] == [False, False], 5, "V_b hidden")
        assert not errors
    finally:
        page.close()


def test_values_read_as_text_and_metrics_show(bus_page, browser):
    page, errors = open_page(browser, bus_page)
    key = f"{LIVE}/heli1"
    card = f"{card_id(key)}"
    try:
        page.wait_for_function(f"() => document.querySelector('{card} .metrics') && "
                               f"document.querySelector('{card} .metrics').textContent.includes('L2 error')",
                               timeout=60_000)
        text = page.inner_text(card) + page.inner_text(f'[data-fleet="{LIVE}"] .fleet') + page.inner_text("#rigs")
        for raw in ("null", "undefined", "NaN", "p99 lost", "run ?", " ?", "rate Hz 0"):
            assert raw not in text, (raw, text)
        assert re.search(r"elevation: L2 error \d+\.\d{3} deg·s\^0\.5", text)
        assert "1000 Hz" in text and "replay (no rig)" in page.inner_text("#rigs")
        assert not errors
    finally:
        page.close()


def test_a_run_folder_draws_limits_and_a_completed_run_is_a_calm_landing(folder, browser, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(folder, run)
    report = json.loads((run / "report.json").read_text())  # a completed bus run's typed events
    report["safety_events"] = {v: {"safe_state": {"kind": "safe_state", "vehicle": v, "reason": "run completed",
                                                  "status": "DONE", "landed": True, "descent_s": 0.4,
                                                  "t_trigger": 100.0, "t_safe": 100.4}}
                               for v in ("heli1", "heli2", "heli3")}
    report["bus_messages"] = ["rig heli1: rig heli1: landed (run completed), descent 0.40 s at 1766052000.5"]
    (run / "report.json").write_text(json.dumps(report))
    port = free_tcp_port()
    proc = fleet_process("dashboard", str(run), "--listen", f"127.0.0.1:{port}", log=tmp_path / "browse.log")
    try:
        page, errors = open_page(browser, f"http://127.0.0.1:{port}/#token={token_of(tmp_path / 'browse.log')}")
        try:
            page.wait_for_function("() => window.helilab.loaded === true", timeout=30_000)
            key = next(k for k in page.evaluate("() => Object.keys(window.helilab.vehicles)") if k.endswith("/heli1"))
            inputs = inspect(page, key, "inputs")
            limits = [i for i, label in enumerate(inputs["labels"]) if "limit" in label]
            assert len(limits) == 4 and all(inputs["nonNull"][i] == inputs["n"] > 100 for i in limits)
            card = card_id(key)
            safe = page.locator(f"{card} .safe")
            assert safe.get_attribute("class") == "safe calm" and safe.inner_text().startswith("landed: run completed")
            assert "SAFE STATE" not in page.inner_text(card)
            log = page.inner_text("#log")
            assert "rig heli1: rig heli1:" not in log and "1766052000" not in log and "rig heli1: landed" in log
            assert "3.0 s run" in page.inner_text(".fleet") and "null" not in page.inner_text(".fleet")
            assert page.evaluate("() => document.getElementById('finished').open") is True  # nothing live
            assert not errors
        finally:
            page.close()
    finally:
        stop(proc)

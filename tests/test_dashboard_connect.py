"""``fleet dashboard --connect EP`` and ``fleet rigs`` with no router at EP (a dead port on 127.0.0.1):
the dashboard prints its URL at once, says it is trying EP and why it cannot connect, keeps trying
and connects once a router is there; ``fleet rigs`` says so in one line."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import urllib.request

import pytest
from procs import fleet_process, stop
from waits import wait_until

from fleet.bus.session import free_tcp_port, tcp_endpoint

pytestmark = pytest.mark.bus


def test_rigs_without_a_router_is_one_line_naming_the_endpoint():
    dead = tcp_endpoint(free_tcp_port())
    done = subprocess.run([sys.executable, "-m", "fleet.cli", "rigs", "--connect", dead], capture_output=True, check=False,
                          text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr and "Unable to connect" not in done.stderr, done.stderr
    assert lines[0].startswith("fleet rigs: error: ") and f"{dead}: nothing accepts connections there" in lines[0]


def test_dashboard_without_a_router_prints_its_url_says_why_and_connects_when_the_router_comes(tmp_path):
    port, dead = free_tcp_port(), free_tcp_port()
    endpoint = tcp_endpoint(dead)
    log = tmp_path / "dashboard.log"
    dash = fleet_process("dashboard", "--connect", endpoint, "--listen", f"127.0.0.1:{port}",
                         "--stop-port", str(free_tcp_port()), log=log)
    router = None
    try:
        text = lambda: log.read_text()
        wait_until(lambda: f"http://127.0.0.1:{port}/" in text() and f"trying to reach the bus at {endpoint}" in text(),
                   10, "the URL and the endpoint it tries")
        wait_until(lambda: f"cannot reach the bus: {endpoint}: nothing accepts connections there" in text(), 15,
                   "why it cannot connect, naming the endpoint")
        page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5)  # the page is served meanwhile
        assert page.status == 200
        router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
        wait_until(lambda: f"connected to the bus at {endpoint}" in text(), 30, "connected once the router is up")
        assert dash.poll() is None
    finally:
        stop(dash)
        if router is not None:
            stop(router)


@pytest.mark.browser
@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="no /usr/bin/chromium (apt-get install chromium)")
def test_the_page_says_which_bus_it_cannot_reach_and_the_stop_says_nothing_was_sent(tmp_path):
    from playwright.sync_api import sync_playwright

    port, endpoint = free_tcp_port(), tcp_endpoint(free_tcp_port())
    log = tmp_path / "dashboard.log"
    dash = fleet_process("dashboard", "--connect", endpoint, "--listen", f"127.0.0.1:{port}",
                         "--stop-port", str(free_tcp_port()), log=log)
    try:
        token = wait_until(lambda: re.findall(r"stop token (\S+)", log.read_text()), 30, "the token")[0]
        with sync_playwright() as playwright:
            chromium = playwright.chromium.launch(executable_path="/usr/bin/chromium", args=[
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync"])
            try:
                page = chromium.new_page()
                errors: list[str] = []
                page.on("pageerror", lambda exc: errors.append(str(exc)))
                page.goto(f"http://127.0.0.1:{port}/#token={token}")
                page.wait_for_function("() => document.getElementById('link').textContent.includes('nothing accepts')",
                                       timeout=30_000)
                assert f"no bus at {endpoint}" in page.inner_text("#link")
                page.click("#stop")
                page.wait_for_function("() => window.helilab.stop && window.helilab.stop.status !== 'pending'",
                                       timeout=10_000)
                assert page.evaluate("() => window.helilab.stop.status") == 500
                assert "not connected to the bus at " + endpoint in page.inner_text("#stopresult")
                assert not errors
            finally:
                chromium.close()
    finally:
        stop(dash)

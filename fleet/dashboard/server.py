"""The dashboard's web server (Starlette on uvicorn): the page, its data, the emergency stop.

Routes:

* ``GET /`` the page; ``/static/...`` its files (uPlot is vendored in ``static/``, never a CDN);
* ``GET /api/info`` ``{"mode": "live" | "log", "title"}``;
* ``WS /ws`` (live) about ``rate`` messages per second ``{"frames": [...], "state": {...} | null}``:
  frames as :class:`fleet.dashboard.bus_tap.BusTap` makes them (min / max / last of every signal
  per interval, per vehicle), state (status, safety, link health, progress, rigs) every 0.25 s;
* ``GET /api/log`` (log) every frame and the state of the run folder (:mod:`.log_view`);
* ``POST /api/stop`` with header ``X-Helilab-Token: <token>``: publishes ABORT to every fleet the
  tap knows; 403 without the right token, 409 when there is nothing to stop (log mode, no fleet).

The token is random and printed at start-up unless ``--password-file`` gives the lab password.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import secrets
import stat
import sys
import time
from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..config.errors import UsageError

STATIC = Path(__file__).resolve().parent / "static"
TOKEN_HEADER = "x-helilab-token"


def build_app(*, token: str, tap=None, view: dict | None = None, rate: float = 30.0) -> Starlette:
    """The ASGI app: live from ``tap`` (a started :class:`~.bus_tap.BusTap`) or a log ``view``."""
    live = tap is not None
    if live:
        title = "live bus" if tap.fleet == "*" else f"live bus (fleet {tap.fleet})"
    else:
        title = view["title"]

    async def index(request: Request) -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def info(request: Request) -> JSONResponse:
        return JSONResponse({"mode": "live" if live else "log", "title": title, "rate": rate})

    async def log_data(request: Request) -> JSONResponse:
        if live:
            return JSONResponse({"error": "live dashboard: no log"}, status_code=404)
        return JSONResponse(view)

    def stop(request: Request) -> JSONResponse:  # sync: Starlette runs it on a worker thread
        given = request.headers.get(TOKEN_HEADER, "")
        if not hmac.compare_digest(given.encode(), token.encode()):
            print(f"fleet dashboard: stop refused (wrong or missing password) from {request.client.host}",
                  file=sys.stderr, flush=True)
            return JSONResponse({"ok": False, "error": "wrong or missing password"}, status_code=403)
        if not live:
            return JSONResponse({"ok": False, "error": "browsing a log: nothing to stop"}, status_code=409)
        sent = tap.stop()
        if not sent:
            return JSONResponse({"ok": False, "error": "no fleet on the bus yet"}, status_code=409)
        print(f"fleet dashboard: EMERGENCY STOP sent to {', '.join(s['fleet'] for s in sent)}", file=sys.stderr,
              flush=True)
        return JSONResponse({"ok": True, "sent": sent, "wall": time.time()})

    async def stream(ws: WebSocket) -> None:
        await ws.accept()
        seq, state_seq = 0, -1  # a new page first gets the frames the tap still holds (10 s)
        try:
            while True:
                frames, seq = tap.since(seq)
                state = tap.state
                if frames or state["seq"] != state_seq:
                    fresh = state if state["seq"] != state_seq else None
                    state_seq = state["seq"]
                    await ws.send_text(json.dumps({"frames": frames, "state": fresh}, allow_nan=False))
                await asyncio.sleep(1.0 / rate)
        except (WebSocketDisconnect, RuntimeError, ConnectionError):
            return

    async def no_icon(request: Request) -> Response:
        return Response(status_code=204)

    routes = [Route("/", index), Route("/favicon.ico", no_icon), Route("/api/info", info), Route("/api/log", log_data),
              Route("/api/stop", stop, methods=["POST"]), Mount("/static", StaticFiles(directory=STATIC))]
    if live:
        routes.append(WebSocketRoute("/ws", stream))
    return Starlette(routes=routes)


def read_password(path: Path) -> str:
    """The lab password from ``path`` (first line); a clear error if it is missing or empty."""
    try:
        text = path.read_text().strip()
        mode = path.stat().st_mode
    except OSError as exc:
        raise UsageError(f"--password-file {path}: {exc.strerror or exc}") from None
    if not text:
        raise UsageError(f"--password-file {path}: the file is empty")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):  # as fleet.bus.security does for its password files
        print(f"fleet dashboard: warning: {path} can be read by other users (mode {stat.S_IMODE(mode):o}); "
              "chmod 600 it", file=sys.stderr)
    return text.splitlines()[0]


def serve(host: str, port: int, *, directory: Path | None = None, connect: list[str], fleet: str = "*",
          security=None, lowlatency: bool = True, password_file: Path | None = None, rate: float = 30.0) -> None:
    """Run the dashboard until SIGINT/SIGTERM: live from the bus at ``connect``, or a run ``directory``."""
    import uvicorn

    token = read_password(password_file) if password_file else secrets.token_urlsafe(12)
    tap, session, view = None, None, None
    if directory is not None:
        from .log_view import log_view

        view = log_view(directory)
    else:
        from ..bus.keys import check_name
        from ..bus.session import open_client
        from .bus_tap import BusTap

        check_name(fleet, "--fleet", wildcard=True)
        session = open_client(connect, timeout=30.0, security=security, lowlatency=lowlatency)
        tap = BusTap(session, fleet, rate)
        tap.start()
    app = build_app(token=token, tap=tap, view=view, rate=rate)
    shown = f"[{host}]" if ":" in host else host
    where = "on " + ", ".join(connect) if directory is None else f"of {directory}"
    print(f"fleet dashboard: http://{shown}:{port}/ ({'live bus ' + where if directory is None else 'log ' + where})",
          flush=True)
    if password_file:
        print(f"fleet dashboard: stop needs the password in {password_file}", flush=True)
    else:
        print(f"fleet dashboard: stop token {token}  (open http://{shown}:{port}/#token={token})", flush=True)
    try:
        config = uvicorn.Config(app, host=host, port=port, log_level="warning", ws="auto",
                                lifespan="off", timeout_graceful_shutdown=2)
        uvicorn.Server(config).run()
    finally:
        if tap is not None:
            tap.close()
        if session is not None:
            with contextlib.suppress(Exception):
                session.close()

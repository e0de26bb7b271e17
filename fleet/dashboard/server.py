"""The dashboard's web servers (Starlette on uvicorn): the page and its data, and the emergency stop.

Two servers, each on its own port, thread and event loop, so that no chart traffic can delay a stop:

* the **page server** (``--listen``, default 127.0.0.1:8050):

  - ``GET /`` the page; ``/static/...`` its files (uPlot is vendored in ``static/``, never a CDN);
  - ``GET /api/info`` ``{"mode": "live" | "log", "title", "rate", "stop_port"}``;
  - ``WS /ws`` (live) about ``rate`` messages per second ``{"frames": [...], "state": {...} | null}``:
    frames as :class:`fleet.dashboard.bus_tap.BusTap` makes them (min / max / last of every signal
    per interval, per vehicle), state (status, safety, link health, progress, rigs) every 0.25 s.
    Each message is encoded once and queued for every client; a client's queue keeps the newest
    :data:`QUEUE` messages (a slow page loses old frames, never delays the others), at most
    ``max_clients`` pages at once;
  - ``GET /api/log`` (log) every frame and the state of the run folder (:mod:`.log_view`);

* the **stop server** (``stop_port``, default the page's port + 1; live only), one route:
  ``POST /stop`` with the token as the body (``text/plain``, what the page sends: a CORS "simple"
  request) or header ``X-Helilab-Token``: publishes ABORT to every fleet the tap knows
  (:meth:`.bus_tap.BusTap.stop`), answers ``{"ok", "sent", "failed", "skipped"}``: 200 if every
  live fleet was sent its ABORT, 500 if one failed (the others are still sent), 403 without the
  right token, 409 when no live fleet is known (``skipped``: the replays, never sent anything).

Every route but the page's own files checks Host, Origin and the token (:mod:`.guard`).
The token is random and printed at start-up unless ``--password-file`` gives the lab password.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import resource
import secrets
import socket
import stat
import sys
import threading
import time
from collections import deque
from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..config.errors import UsageError
from .bus_tap import finite
from .guard import SUBPROTOCOL, TOKEN_HEADER, Guard, local_names

STATIC = Path(__file__).resolve().parent / "static"
QUEUE = 8  # messages queued per page (about 0.25 s at 30 per second); older ones are dropped
QUEUE_BYTES = 4 * 2**20  # characters queued per page at most (the newest message is always kept)
MAX_CLIENTS = 8  # pages at once
SEND_TIMEOUT = 10.0  # s one message may take to leave; a page that reads nothing longer is closed
STOP_BODY = 4096  # bytes of a stop request's body read at most
WS_MAX_MESSAGE = 4096  # bytes a page may send in one WebSocket message (it sends none)
STOP_SWITCH = 0.001  # s: the interpreter's thread switch interval in a live dashboard (Python's default: 0.005)


def _refused(status: int, error: str) -> JSONResponse:
    return JSONResponse({"ok": False, "error": error}, status_code=status, headers={"Cache-Control": "no-store"})


class Outgoing(deque):
    """A page's queue of encoded messages: at most :data:`QUEUE` of them and :data:`QUEUE_BYTES`
    characters; a new message pushes the oldest out."""

    def __init__(self, first: str):
        super().__init__([first], maxlen=QUEUE)

    def push(self, text: str) -> None:
        self.append(text)
        while len(self) > 1 and sum(map(len, self)) > QUEUE_BYTES:
            self.popleft()


class Broadcast:
    """One encoding of each message for every page, a bounded queue per page (event-loop side)."""

    def __init__(self, tap, rate: float, max_clients: int):
        self.tap, self.period, self.max_clients = tap, 1.0 / rate, max_clients
        self.clients: dict[int, tuple[Outgoing, asyncio.Event]] = {}
        self._task: asyncio.Task | None = None
        self._seq, self._state_seq = 0, -1

    def join(self) -> tuple[int, Outgoing, asyncio.Event] | None:
        """A new page's queue, primed with the frames the tap still holds and the state; None if full."""
        if len(self.clients) >= self.max_clients:
            return None
        if self._task is None or self._task.done():
            self._seq = self.tap.seq
            self._task = asyncio.get_running_loop().create_task(self._run())
        frames, _ = self.tap.since(0, until=self._seq)  # the rest comes with the next broadcast
        queue, event = Outgoing(encode(frames, self.tap.state)), asyncio.Event()
        event.set()
        ident = id(queue)
        self.clients[ident] = (queue, event)
        return ident, queue, event

    def leave(self, ident: int) -> None:
        self.clients.pop(ident, None)

    async def _run(self) -> None:
        while self.clients:
            frames, self._seq = self.tap.since(self._seq)
            state = self.tap.state
            fresh = state if state["seq"] != self._state_seq else None
            if frames or fresh is not None:
                self._state_seq = state["seq"]
                text = encode(frames, fresh)
                for queue, event in list(self.clients.values()):
                    queue.push(text)
                    event.set()
            await asyncio.sleep(self.period)


def encode(frames: list[dict], state: dict | None) -> str:
    """The JSON text of one message (non-finite numbers become null)."""
    return json.dumps(finite({"frames": frames, "state": state}), allow_nan=False, separators=(",", ":"))


def build_app(*, guard: Guard, tap=None, view: dict | None = None, rate: float = 30.0, stop_port: int | None = None,
              max_clients: int = MAX_CLIENTS) -> Starlette:
    """The page server: live from ``tap`` (a started :class:`~.bus_tap.BusTap`) or a log ``view``."""
    live = tap is not None
    title = ("live bus" if tap.fleet == "*" else f"live bus (fleet {tap.fleet})") if live else view["title"]
    broadcast = Broadcast(tap, rate, max_clients) if live else None

    def checked(request: Request) -> JSONResponse | None:
        why = guard.refusal(request.headers)
        if why is None and not guard.token_ok(request.headers.get(TOKEN_HEADER, "")):
            why = "wrong or missing token"
        return None if why is None else _refused(403, why)

    async def index(request: Request) -> Response:
        why = guard.refusal(request.headers)
        if why is not None:
            return _refused(403, why)
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def info(request: Request) -> JSONResponse:
        return checked(request) or JSONResponse({"mode": "live" if live else "log", "title": title, "rate": rate,
                                                 "stop_port": stop_port})

    async def log_data(request: Request) -> JSONResponse:
        refused = checked(request)
        if refused is not None:
            return refused
        if live:
            return _refused(404, "live dashboard: no log")
        return JSONResponse(view)

    async def stream(ws: WebSocket) -> None:
        why = guard.refusal(ws.headers)
        if why is None and not guard.ws_token(ws.headers, ws.scope.get("subprotocols", [])):
            why = "wrong or missing token"
        joined = broadcast.join() if why is None else None
        if joined is None:  # refused before the handshake completes: HTTP 403, nothing read
            await ws.close(code=1008, reason=why or f"more than {max_clients} pages")
            return
        ident, queue, event = joined
        try:
            protocols = ws.scope.get("subprotocols", [])
            await ws.accept(subprotocol=SUBPROTOCOL if SUBPROTOCOL in protocols else None)
            reader = asyncio.get_running_loop().create_task(_drain_client(ws, event))
            while not reader.done():
                await event.wait()
                event.clear()
                while queue:
                    await asyncio.wait_for(ws.send_text(queue.popleft()), SEND_TIMEOUT)
        except (WebSocketDisconnect, RuntimeError, ConnectionError, asyncio.TimeoutError):
            pass
        finally:
            broadcast.leave(ident)
            with contextlib.suppress(Exception):
                await ws.close()

    async def no_icon(request: Request) -> Response:
        return Response(status_code=204)

    routes = [Route("/", index), Route("/favicon.ico", no_icon), Route("/api/info", info), Route("/api/log", log_data),
              Mount("/static", StaticFiles(directory=STATIC))]
    if live:
        routes.append(WebSocketRoute("/ws", stream))
    return Starlette(routes=routes)


async def _drain_client(ws: WebSocket, gone: asyncio.Event) -> None:
    """Read (and ignore) what a page sends until it goes away; then wake its sender (``gone``)."""
    try:
        with contextlib.suppress(WebSocketDisconnect, RuntimeError, ConnectionError):
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    return
    finally:
        gone.set()


def build_stop_app(*, guard: Guard, tap) -> Starlette:
    """The stop server: ``POST /stop`` (see the module docstring)."""

    async def stop(request: Request) -> JSONResponse:
        origin = guard.allowed_origin(request.headers)
        cors = {"Access-Control-Allow-Origin": origin, "Vary": "Origin"} if origin else {"Vary": "Origin"}
        cors["Cache-Control"] = "no-store"
        why = guard.refusal(request.headers)
        if why is None:
            given = request.headers.get(TOKEN_HEADER)
            if given is None:
                body = b""
                async for chunk in request.stream():
                    body += chunk
                    if len(body) > STOP_BODY:
                        break
                given = body[:STOP_BODY].decode("utf-8", "replace").strip()
            if not guard.token_ok(given):
                why = "wrong or missing password"
        if why is not None:
            print(f"fleet dashboard: stop refused ({why}) from {request.client.host if request.client else '?'}",
                  file=sys.stderr, flush=True)
            return JSONResponse({"ok": False, "error": why}, status_code=403, headers=cors)
        result = tap.stop()
        if not result["sent"] and not result["failed"]:
            error = ("no live fleet on the bus: only replays, which fly nothing" if result.get("skipped")
                     else "no fleet on the bus yet")
            return JSONResponse({"ok": False, "error": error, **result}, status_code=409, headers=cors)
        if result["sent"]:
            print(f"fleet dashboard: EMERGENCY STOP sent to {', '.join(s['fleet'] for s in result['sent'])}",
                  file=sys.stderr, flush=True)
        for item in result["failed"]:
            print(f"fleet dashboard: EMERGENCY STOP FAILED for fleet {item['fleet']!r}: {item['error']}",
                  file=sys.stderr, flush=True)
        ok = not result["failed"]
        return JSONResponse({"ok": ok, **result, "wall": time.time()}, status_code=200 if ok else 500, headers=cors)

    return Starlette(routes=[Route("/stop", stop, methods=["POST"])])


def read_password(path: Path) -> str:
    """The lab password from ``path`` (first line); a clear error if it is missing or empty."""
    try:
        text = path.read_text().strip()
        mode = path.stat().st_mode
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"--password-file {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if not text:
        raise UsageError(f"--password-file {path}: the file is empty")
    if not text.splitlines()[0].isascii() or not text.splitlines()[0].isprintable():
        raise UsageError(f"--password-file {path}: the password must be printable ASCII (browsers send it in a header)")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):  # as fleet.bus.security does for its password files
        print(f"fleet dashboard: warning: {path} can be read by other users (mode {stat.S_IMODE(mode):o}); "
              "chmod 600 it", file=sys.stderr)
    return text.splitlines()[0]


def bind(host: str, port: int, what: str) -> socket.socket:
    """A listening TCP socket on ``host``:``port``, or a :class:`UsageError` naming ``what``."""
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
        sock = socket.socket(info[0], socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(info[4])
        sock.listen(128)
    except OSError as exc:
        raise UsageError(f"{what} {host}:{port}: {exc.strerror or exc}") from None
    return sock


def _uvicorn(app, **extra):
    """A uvicorn server of ``app`` that bounds what a WebSocket client may send."""
    import uvicorn

    return uvicorn.Server(uvicorn.Config(app, log_level="warning", ws="auto", lifespan="off",
                                         timeout_graceful_shutdown=2, ws_max_size=WS_MAX_MESSAGE, ws_max_queue=4,
                                         **extra))


def serve(host: str, port: int, *, directory: Path | None = None, connect: list[str], fleet: str = "*",
          security=None, lowlatency: bool = True, password_file: Path | None = None, rate: float = 30.0,
          stop_port: int | None = None, allow_origins: list[str] = (), max_clients: int = MAX_CLIENTS) -> None:
    """Run the dashboard until SIGINT/SIGTERM: live from the bus at ``connect``, or a run ``directory``."""
    token = read_password(password_file) if password_file else secrets.token_urlsafe(12)
    names = local_names(host)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)  # room for the stop beside a page flood
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard if hard != resource.RLIM_INFINITY else max(soft, 65536), hard))
    page_sock = bind(host, port, "--listen")
    port = page_sock.getsockname()[1]
    stop_sock = None
    if directory is None:
        stop_port = port + 1 if stop_port is None else stop_port
        stop_sock = bind(host, stop_port, "--stop-port")
        stop_port = stop_sock.getsockname()[1]
    tap, view, stopper = None, None, None
    if directory is not None:
        from .log_view import log_view

        view = log_view(directory)
    else:
        from ..bus.keys import check_name
        from .bus_link import BusLink

        check_name(fleet, "--fleet", wildcard=True)
        tap = BusLink(connect, fleet, rate, security=security, lowlatency=lowlatency)  # reached once the page is up
    page_guard = Guard(token, names, port, port, allow_origins)
    app = build_app(guard=page_guard, tap=tap, view=view, rate=rate, stop_port=stop_port, max_clients=max_clients)
    shown = f"[{host}]" if ":" in host else host
    where = "on " + ", ".join(connect) if directory is None else f"of {directory}"
    print(f"fleet dashboard: http://{shown}:{port}/ ({'live bus ' + where if directory is None else 'log ' + where})",
          flush=True)
    if tap is not None:
        sys.setswitchinterval(STOP_SWITCH)  # a busy page thread hands the GIL to the stop's thread sooner
        stopper = _uvicorn(build_stop_app(guard=Guard(token, names, stop_port, port, allow_origins), tap=tap))
        threading.Thread(target=stopper.run, kwargs={"sockets": [stop_sock]}, name="dashboard-stop",
                         daemon=True).start()
        print(f"fleet dashboard: stop endpoint http://{shown}:{stop_port}/stop (POST the token)", flush=True)
    if password_file:
        print(f"fleet dashboard: the page and the stop need the password in {password_file}", flush=True)
    else:
        print(f"fleet dashboard: stop token {token}  (open http://{shown}:{port}/#token={token})", flush=True)
    if tap is not None:
        tap.start()
    try:
        _uvicorn(app).run(sockets=[page_sock])
    finally:
        if stopper is not None:
            stopper.should_exit = True
        if tap is not None:
            tap.close()

"""Opening zenoh sessions with an explicit configuration, and running a zenoh router.

Every setting is written into the :class:`zenoh.Config` with ``insert_json5`` and values
serialised by :func:`json.dumps`, so no caller string is ever spliced into JSON5 text.
Connect and listen endpoints are always written, even when empty: zenoh's own default
for a peer is to listen on ``tcp/[::]:0``, i.e. on every interface.

With ``scouting=False`` (the default) multicast and gossip discovery are both off and a
session only talks to the endpoints it was given. Note that a router does not forward
data between *peers* connected to it: connect agents and rigs to a router in ``client``
mode, or connect peers to each other directly.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import zenoh

from vehicles.errors import UserError

from .security import Secret, Security, init_zenoh_log, secure_endpoints

MODES = ("peer", "client", "router")
#: zenoh's own log (Rust, coloured, on stderr) is off unless RUST_LOG asks for it: its ERROR lines
#: about internal bookkeeping (e.g. "Unknown token id=0" when a peer leaves) are not faults of a
#: run, and every fault that matters reaches the user in helilab's words (ConnectionError, BusRunError).
ZENOH_LOG = "off"
#: a zenoh endpoint as zenoh parses it: <protocol>/<address>[?<metadata>][#<config>]
ENDPOINT = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*/[^?#\s][^\s]*$")
#: zenoh's lowlatency unicast transport: a sample is written to the link by the thread that
#: publishes it (no batching queue, no transmit-thread wake-up) and QoS is off. A link uses it
#: only when both of its ends ask for it (otherwise the default transport), so buses may mix.
#: It does not fragment: no message may exceed a 64 KiB batch (wire messages stay below
#: 33 KiB, run configurations travel in parts: :func:`fleet.bus.protocol.config_parts`).
LOWLATENCY = {"transport/unicast/lowlatency": True, "transport/unicast/qos/enabled": False}


class RouterUnreachableError(UserError, ConnectionError):
    """No router let a client in at its endpoints; the message says why for each (:mod:`.refusal`)."""


class BusConfigError(UserError, ValueError):
    """A zenoh configuration that zenoh (or this module) refuses; names the setting."""


def make_config(
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    mode: str = "peer",
    scouting: bool = False,
    extra: Mapping[str, Any] | None = None,
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """Build a :class:`zenoh.Config`: ``config_file`` (if any), then the arguments on top.

    ``extra`` maps zenoh config paths to JSON values, e.g.
    ``{"transport/link/tx/queue/batching/enabled": False}``.
    """
    if mode not in MODES:
        raise BusConfigError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
    settings: dict[str, Any] = {
        "mode": mode,
        "connect/endpoints": _endpoints("connect", connect),
        "listen/endpoints": _endpoints("listen", listen),
        "scouting/multicast/enabled": bool(scouting),
        "scouting/gossip/enabled": bool(scouting),
    }
    settings.update(extra or {})
    try:
        config = zenoh.Config.from_file(str(config_file)) if config_file is not None else zenoh.Config()
    except zenoh.ZError as exc:
        raise BusConfigError(f"zenoh config file {config_file}: {zenoh_message(exc)}") from None
    for key, value in settings.items():
        try:
            text = json.dumps(value, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise BusConfigError(f"zenoh config {key}: value {value!r} is not plain JSON ({exc})") from None
        try:
            config.insert_json5(key, text)
        except zenoh.ZError as exc:
            shown = "***" if isinstance(value, Secret) else text  # never a password in a message
            raise BusConfigError(f"zenoh config {key}={shown}: {zenoh_message(exc)}") from None
    return config


def open_session(
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    mode: str = "peer",
    scouting: bool = False,
    extra: Mapping[str, Any] | None = None,
    security: Security | None = None,
    lowlatency: bool = False,
) -> zenoh.Session:
    """Open a zenoh session configured by :func:`make_config`, secured by ``security``
    (credentials, TLS endpoints, and for routers the ACL; see :mod:`fleet.bus.security`),
    on the :data:`LOWLATENCY` transport if asked.

    Raises :class:`BusConfigError` for a bad configuration and :class:`ConnectionError`
    if zenoh cannot open the session (e.g. a client finds no router at ``connect``).
    """
    init_zenoh_log(ZENOH_LOG)
    if security is not None:
        connect, listen = secure_endpoints(connect, security), secure_endpoints(listen, security)
        extra = {**security.zenoh_settings(mode), **(extra or {})}
    if lowlatency:
        extra = {**LOWLATENCY, **(extra or {})}
    config = make_config(connect, listen, mode, scouting, extra)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise ConnectionError(f"cannot open zenoh {mode} session (connect={list(connect)}, "
                              f"listen={list(listen)}): {zenoh_message(exc)}") from None


def open_client(connect: Sequence[str], timeout: float = 30.0, extra: Mapping[str, Any] | None = None,
                security: Security | None = None, lowlatency: bool = False,
                on_wait: Callable[[float], None] | None = None, wait_notice: float = 3.0) -> zenoh.Session:
    """A client session of the router at ``connect``, retrying while the router is not up yet
    (``timeout`` s, may be ``math.inf``); ``on_wait(seconds)`` is called once when no router let
    this client in within ``wait_notice`` s."""
    import time

    t0 = time.monotonic()
    deadline, noticed = t0 + timeout, on_wait is None
    while True:
        try:
            return open_session(connect=connect, mode="client", extra=extra, security=security, lowlatency=lowlatency)
        except ConnectionError:
            if not noticed and time.monotonic() - t0 >= wait_notice:
                noticed = True
                on_wait(time.monotonic() - t0)
            if time.monotonic() >= deadline:
                from .refusal import diagnose

                within = f" within {timeout:g} s" if timeout > 0 else ""
                raise RouterUnreachableError(f"no zenoh router let this client in{within}: "
                                      f"{diagnose(secure_endpoints(connect, security), security)}") from None
            time.sleep(0.2)


#: a router that tells the peers connected to it about each other (zenoh's gossip; no multicast)
GOSSIP = {"scouting/gossip/enabled": True, "scouting/multicast/enabled": False}
#: a direct peer: told by the router's gossip about another peer, only the peer with the greater
#: zenoh id dials it. With zenoh's default ("always") both dial at once; on the lowlatency transport,
#: which holds one link per peer, the second link is refused and its teardown kills the first one
#: ("Batch len is invalid" in zenoh's debug log), in about one start in three on loopback. Nobody
#: dials again, and a router does not forward between two peers it has told about each other: the
#: samples between them went nowhere (benchmarks/bench_bus_direct.py reproduces it).
DIRECT_PEER = {**GOSSIP, "scouting/gossip/autoconnect": ["router", "peer"],
               "scouting/gossip/autoconnect_strategy": {"to_router": "always", "to_peer": "greater-zid"}}


def open_peer(connect: Sequence[str], lowlatency: bool = False, extra: Mapping[str, Any] | None = None) -> zenoh.Session:
    """A peer session on loopback that joins the router at ``connect`` and, told by the router's
    gossip (:data:`GOSSIP`) about the other peers, links to each of them directly (:data:`DIRECT_PEER`):
    samples between two peers skip the router hop. Only for a bus without access control: the links
    between peers bypass the router's ACL. A router without gossip (``fleet router``) never introduces
    the peers, and then nothing flows between them: a node checks its links before it arms
    (:meth:`fleet.bus.node.BusNode.direct_link_problem`). ``extra`` overrides zenoh settings."""
    return open_session(connect=connect, listen=["tcp/127.0.0.1:0"], mode="peer", extra={**DIRECT_PEER, **(extra or {})},
                        lowlatency=lowlatency)


def tcp_endpoint(port: int, host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>``, bracketing IPv6 hosts."""
    return f"tcp/[{host}]:{port}" if ":" in host else f"tcp/{host}:{port}"


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that was free a moment ago (for tests and benchmarks)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def run_router(
    listen: Sequence[str],
    config_file: str | Path | None = None,
    *,
    connect: Sequence[str] = (),
    scouting: bool = False,
    on_ready: Callable[[zenoh.Session], None] | None = None,
    security: Security | None = None,
    lowlatency: bool = False,
) -> None:
    """Run a zenoh router in this process until SIGINT or SIGTERM; call from the main thread.

    ``listen``, ``connect`` and ``scouting`` override ``config_file``. ``on_ready`` is
    called with the open router session (e.g. to print where it listens).
    """
    if not listen:
        raise BusConfigError("a router needs at least one listen endpoint")
    extra = dict(LOWLATENCY) if lowlatency else {}
    if security is not None:
        listen, connect = secure_endpoints(listen, security), secure_endpoints(connect, security)
        extra.update(security.zenoh_settings("router"))
    config = make_config(connect, listen, "router", scouting, extra=extra, config_file=config_file)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        init_zenoh_log(ZENOH_LOG)
        try:
            session = zenoh.open(config)
        except zenoh.ZError as exc:
            raise ConnectionError(f"cannot start zenoh router on {list(listen)}: {zenoh_message(exc)}") from None
        with session:
            if on_ready is not None:
                on_ready(session)
            while not stop.wait(0.5):
                pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def zenoh_message(exc: BaseException) -> str:
    """The text of a zenoh error without the Rust source locations and debug structures it carries
    (``Json5Err(Message { msg: "...", location: ... })`` becomes its ``msg``)."""
    text = re.sub(r" at \S+\.rs:\d+\.?", "", str(exc)).strip()
    inner = re.search(r'Message \{ msg: "((?:[^"\\]|\\.)*)"', text)
    return inner.group(1).replace('\\"', '"') if inner else text


def _endpoints(what: str, endpoints: Sequence[str]) -> list[str]:
    if isinstance(endpoints, str) or not all(isinstance(e, str) for e in endpoints):
        raise BusConfigError(f"{what} endpoints must be a list of strings like 'tcp/127.0.0.1:7447', "
                             f"got {endpoints!r}")
    for e in endpoints:
        if not ENDPOINT.match(e):
            raise BusConfigError(f"{what}/endpoints: {e!r} is not an endpoint of the form <protocol>/<address>, "
                                 "e.g. tcp/127.0.0.1:7447 or tls/lab-router:7447")
    return list(endpoints)

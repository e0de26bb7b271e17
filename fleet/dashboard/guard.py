"""Who may talk to the dashboard's web servers: the Host header, the Origin header, the token.

* **Host** must name this server (``<name>:<port>``, the names of :func:`local_names`, or the
  host of an ``--allow-origin``): a page of another site whose name a rebinding DNS points at
  127.0.0.1 sends its own name and is refused.
* **Origin**, when a browser sends one (always on WebSockets and cross-origin requests), must be
  the dashboard's own origin (``http://<name>:<port>``) or one given with ``--allow-origin``.
* **Token**: the stop token (or the ``--password-file`` password) in header ``X-Helilab-Token``,
  or, for WebSockets (browsers cannot set their headers), in the subprotocol
  ``helilab.token.<base64url of the token, no padding>`` next to ``helilab``.
"""

from __future__ import annotations

import base64
import binascii
import hmac
import ipaddress
import socket
from collections.abc import Iterable, Mapping
from urllib.parse import urlsplit

from ..config.errors import ConfigError

TOKEN_HEADER = "x-helilab-token"
SUBPROTOCOL = "helilab"
TOKEN_PROTOCOL = "helilab.token."
LOOPBACK = ("127.0.0.1", "localhost", "[::1]")


def local_names(listen: str) -> set[str]:
    """The host names a browser may use for a server listening on ``listen`` (an address or name)."""
    host = listen.strip("[]")
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return {host.lower()}
    names = {f"[{address}]" if address.version == 6 else str(address)}
    if address.is_loopback:
        names |= set(LOOPBACK)
    if address.is_unspecified:  # every interface: the loopback names, this host's names and addresses
        names |= set(LOOPBACK) | {socket.gethostname().lower(), socket.getfqdn().lower()}
        try:
            for *_, sockaddr in socket.getaddrinfo(socket.gethostname(), None):
                ip = ipaddress.ip_address(sockaddr[0])
                names.add(f"[{ip}]" if ip.version == 6 else str(ip))
        except OSError:
            pass
    return names


def check_origin(origin: str) -> str:
    """``origin`` (``scheme://host[:port]``) normalised, or a :class:`ConfigError`."""
    parts = urlsplit(origin.strip())
    if parts.scheme not in ("http", "https") or not parts.netloc or parts.path not in ("", "/") or parts.query:
        raise ConfigError(f"--allow-origin {origin!r}: expected an origin such as https://lab.example:8443")
    return f"{parts.scheme}://{parts.netloc.lower()}"


class Guard:
    """The checks of one server (port ``port``) of the dashboard whose page is served on ``page_port``."""

    def __init__(self, token: str, names: Iterable[str], port: int, page_port: int,
                 allow_origins: Iterable[str] = ()):
        self._token = token.encode()
        extra = [check_origin(o) for o in allow_origins]
        names = {n.lower() for n in names}
        self.hosts = {f"{n}:{port}" for n in names} | {urlsplit(o).netloc for o in extra}
        if port == 80:
            self.hosts |= names
        self.origins = {f"http://{n}:{page_port}" for n in names} | set(extra)
        if page_port == 80:
            self.origins |= {f"http://{n}" for n in names}

    def token_ok(self, given: str) -> bool:
        return hmac.compare_digest(given.encode(), self._token)

    def refusal(self, headers: Mapping[str, str]) -> str | None:
        """Why a request with ``headers`` is refused before its token is looked at, or None."""
        host = headers.get("host", "").lower()
        if host not in self.hosts:
            return f"Host {host[:100]!r} is not this dashboard"
        origin = headers.get("origin")
        if origin is not None and origin.lower() not in self.origins:
            return f"Origin {origin[:100]!r} is not the dashboard's"
        return None

    def ws_token(self, headers: Mapping[str, str], subprotocols: list[str]) -> bool:
        """Whether a WebSocket handshake carries the token (header or subprotocol)."""
        if TOKEN_HEADER in headers:
            return self.token_ok(headers[TOKEN_HEADER])
        for proto in subprotocols:
            if proto.startswith(TOKEN_PROTOCOL):
                return self.token_ok(decode_token(proto[len(TOKEN_PROTOCOL):]))
        return False

    def allowed_origin(self, headers: Mapping[str, str]) -> str | None:
        """The request's Origin if it is one of ours (to answer cross-origin reads with), else None."""
        origin = headers.get("origin")
        return origin if origin is not None and origin.lower() in self.origins else None


def decode_token(text: str) -> str:
    """The token a subprotocol carries (base64url, no padding); "" if it does not decode."""
    try:
        return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4)).decode()
    except (binascii.Error, ValueError):
        return ""


def encode_token(token: str) -> str:
    """The subprotocol that carries ``token`` (what the page sends; see :func:`decode_token`)."""
    return TOKEN_PROTOCOL + base64.urlsafe_b64encode(token.encode()).decode().rstrip("=")

"""Endpoints of a secured bus: ``tcp/...`` becomes ``tls/...`` when the security file turns TLS on."""

from __future__ import annotations

import re
from collections.abc import Iterable

from .file import Security, SecurityConfigError

_ENDPOINT = re.compile(r"(?P<scheme>[A-Za-z0-9_-]+)/(?P<rest>.+)")


def endpoint_scheme(security: Security | None) -> str:
    """``"tls"`` if ``security`` turns TLS on, else ``"tcp"``."""
    return "tls" if security is not None and security.uses_tls else "tcp"


def secure_endpoint(endpoint: str, security: Security | None) -> str:
    """``tcp/<host>:<port>`` -> ``tls/<host>:<port>`` when TLS is on; otherwise unchanged.

    With TLS the host must be a name or address in the router certificate's SAN (e.g.
    ``tls/localhost:7447`` or ``tls/127.0.0.1:7447`` for the test certificates).
    Raises :class:`SecurityConfigError` for another protocol (udp, quic, ...) under TLS.
    """
    match = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None:
        raise SecurityConfigError(f"endpoint {endpoint!r}: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447")
    scheme = endpoint_scheme(security)
    if scheme == "tcp" or match["scheme"] == "tls":
        return endpoint
    if match["scheme"] != "tcp":
        raise SecurityConfigError(f"endpoint {endpoint!r}: with tls in {security.source} only tcp/ or tls/ "
                                  "endpoints can be used")
    return f"tls/{match['rest']}"


def secure_endpoints(endpoints: Iterable[str], security: Security | None) -> list[str]:
    """:func:`secure_endpoint` of each endpoint."""
    return [secure_endpoint(e, security) for e in endpoints]

"""Why a router refused a client: zenoh only says "Unable to connect to any of [...]".

zenoh 1.10 logs the reason of a refused session (a closed InitSyn/OpenSyn, a TLS alert) but
does not put it into the exception. :func:`diagnose` finds out what it can with its own probe
of each endpoint: no TCP listener there; for ``tls/`` endpoints a TLS handshake with this
process's CA, certificate and key (Python's ``ssl``), which names a router certificate that is
not trusted, a missing client certificate or one the router does not trust; and when the link
itself is fine, that the router closed the zenoh session, i.e. refused (or missed) credentials.
"""

from __future__ import annotations

import re
import socket
import ssl
from collections.abc import Sequence

from .security import Security

PROBE_TIMEOUT = 2.0  # s per endpoint
_ADDRESS = re.compile(r"(?P<scheme>[A-Za-z0-9_-]+)/(?:\[(?P<v6>[^\]]+)\]|(?P<host>[^:/#?]+)):(?P<port>\d+)")


def diagnose(endpoints: Sequence[str], security: Security | None) -> str:
    """One sentence per endpoint on why a client session could not be opened there."""
    return "; ".join(f"{e}: {_diagnose(e, security)}" for e in endpoints)


def _diagnose(endpoint: str, security: Security | None) -> str:
    match = _ADDRESS.match(endpoint)
    if match is None:
        return "not a tcp/ or tls/ host:port endpoint this check understands"
    host, port = match["v6"] or match["host"], int(match["port"])
    try:
        raw = socket.create_connection((host, port), timeout=PROBE_TIMEOUT)
    except OSError as exc:
        return f"nothing accepts connections there ({exc.strerror or exc}): is 'fleet router' running there?"
    with raw:
        if match["scheme"] == "tls" and security is not None and security.tls is not None:
            why = _tls_refusal(raw, host, security)
            if why:
                return why
    if security is None or security.identity is None:
        return "the router accepts connections but closed the session: it probably asks for credentials " \
               "(give a security file with an identity: --security FILE)"
    return f"the router accepts connections but closed the session: it refused user " \
           f"{security.identity.user!r} (a wrong password, or a user not in its users_file)"


def _tls_refusal(raw: socket.socket, host: str, security: Security) -> str | None:
    """The reason a TLS handshake with the router fails, or None if it succeeds."""
    tls = security.tls
    context = ssl.create_default_context(cafile=str(tls.ca))
    if tls.mutual and tls.cert is not None:
        context.load_cert_chain(str(tls.cert), str(tls.key))
    try:
        with context.wrap_socket(raw, server_hostname=host) as link:
            link.settimeout(0.5)
            try:
                link.recv(1)  # TLS 1.3: a refused client certificate arrives after the handshake, as an alert
            except (TimeoutError, socket.timeout):
                return None
    except ssl.SSLCertVerificationError as exc:
        return f"the router's certificate is not trusted by {tls.ca} or does not name {host!r} " \
               f"({exc.verify_message})"
    except ssl.SSLError as exc:
        alert = exc.reason or str(exc)
        if "CERTIFICATE_REQUIRED" in alert:
            return "the router demands a client certificate (mutual TLS): give tls.cert, tls.key and mutual: true"
        if "UNKNOWN_CA" in alert or "BAD_CERTIFICATE" in alert or "CERTIFICATE_UNKNOWN" in alert:
            return "the router does not trust this process's certificate (not signed by the lab's CA)"
        return f"the TLS handshake failed ({alert})"
    except OSError as exc:
        return f"the TLS handshake failed ({exc.strerror or exc})"
    return None

"""Authentication and access control of the helilab bus: a lab security file -> zenoh settings.

A security file (YAML) describes one process's side of zenoh's security; paths are relative
to the file::

    identity: {user: controller, password_file: secrets/controller.pass}  # this process's credentials
    users_file: secrets/users.txt        # router side: "user:password" lines (zenoh usrpwd dictionary)
    tls: {ca: certs/ca.pem, cert: certs/router.pem, key: certs/router.key, mutual: true}
    acl:                                 # router side: who may command the rigs
      controllers: [controller]          # usrpwd user names and/or TLS certificate common names
      fleets: ["*"]                      # fleets the controllers may command ("*": every fleet)
      open: []                           # extra key expressions everybody may publish on
      rigs: {heli1: [rig1]}              # optional: who alone may speak for each vehicle's rig
      monitors: [dashboard]              # optional: may publish control (the dashboard's STOP), no commands

:func:`load_security` validates it; :meth:`Security.zenoh_settings` gives the zenoh config
entries (``path -> JSON value``) for ``fleet.bus.session.make_config(extra=...)``.

What zenoh 1.10 does with them (checked on loopback by ``tests/test_bus_security.py``):

* **usrpwd** -- a router with ``transport/auth/usrpwd/dictionary_file`` closes the transport
  of a client that brings no credentials (on InitSyn) or a wrong user or password (on OpenSyn):
  ``zenoh.open`` of a client raises "Unable to connect to any of [...]". A *peer* session
  opens anyway, but without any link to the router. The password is never sent in clear
  (HMAC over a nonce), but plain TCP is neither encrypted nor does it authenticate the router.
* **TLS** -- the router presents ``listen_certificate``; a client checks it against
  ``root_ca_certificate`` and the name in ``tls/<host>:<port>`` against the certificate's
  SAN (DNS name or IP address; the CN is not used). With ``enable_mtls`` the router
  demands a client certificate signed by its CA, and the *client* must set ``enable_mtls``
  too or it sends no certificate (rejected with "CertificateRequired").
* **access control** is enforced by the router on every message it receives (ingress),
  default deny. Only the controllers may put/delete on ``helilab/<fleet>/*/cmd``,
  ``helilab/<fleet>/control`` and ``helilab/<fleet>/ref``, and only they may declare
  queryables on and reply on ``helilab/<fleet>/*/config`` (the run configuration, which
  carries the gains), for the fleets of ``acl.fleets``. Everybody authenticated may declare
  subscribers and liveliness tokens, query, subscribe to everything (commands included),
  and put/delete/reply/declare queryables on the other helilab topics (:data:`OPEN_KEYS`,
  plus ``acl.open``); publishing outside ``helilab/`` needs ``acl.open``. With ``acl.rigs``,
  a vehicle's ``state``, ``z``, ``truth`` and ``meta`` belong to its rig identities alone,
  its ``status`` and ``log`` to them and the controllers (agents report there), and a vehicle
  that is not listed has no rig that may publish. It is an *allow
  list* because zenoh delivers a put on a wildcard key such as ``helilab/**`` to every
  subscriber whose key it intersects, while an ACL rule matches a message only if the rule's
  key expression *includes* the message's key: a deny rule on ``helilab/*/*/cmd`` does not
  stop a put on ``helilab/**`` (checked), an allow list does.
  Subjects: the user names of the usrpwd dictionary (``users_file``) and/or the common
  names of client certificates (``tls.mutual``); with both, a controller must match in both
  (its user name *and* its certificate CN are the controller name).
* with TLS, ``transport/link/protocols: ["tls"]`` makes zenoh refuse any tcp endpoint
  ("Unsupported protocol: tcp"), so no plain listener can be added by mistake.
* zenoh logs its whole configuration, password included, at DEBUG level
  (target ``zenoh::api::session``): start zenoh's log with :func:`init_zenoh_log`, which caps
  that target at INFO whatever ``RUST_LOG`` says. ``str(zenoh.Config)`` shows the password too.

Secrets (passwords) are read from files, held as :class:`Secret` (whose ``repr`` is ``'***'``)
and never put into log records, exception messages or reprs.
"""

from __future__ import annotations

import logging
import os
import re
import stat
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
import zenoh

from fleet.bus.keys import KeyNameError, check_name, check_vehicle

log = logging.getLogger(__name__)

ROLES = ("router", "client", "peer")

#: zenoh ACL message types (zenoh 1.10); any other message type is denied (default deny).
ACL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
#: messages a router accepts (ingress) only on allow-listed keys: those that carry data to
#: subscribers or queriers, and queryable declarations (a *complete* queryable on
#: ``helilab/**`` would otherwise capture every query the supervisor should answer).
ALLOW_LISTED = ("put", "delete", "reply", "declare_queryable")

#: controller-only put/delete keys, ``{fleet}`` replaced by each fleet of ``acl.fleets``.
PROTECTED_PUT = ("helilab/{fleet}/*/cmd", "helilab/{fleet}/control", "helilab/{fleet}/ref")
#: controller-only reply and queryable keys (queryables served by the supervisor).
PROTECTED_REPLY = ("helilab/{fleet}/*/config",)
#: keys on which every authenticated session may put, delete, reply and declare queryables.
#: They do not intersect the protected keys; the last one covers keys deeper than the scheme.
OPEN_KEYS = ("helilab/*/*/state", "helilab/*/*/z", "helilab/*/*/truth", "helilab/*/*/status",
             "helilab/*/*/log", "helilab/*/*/meta", "helilab/*/*/*/*/**")
#: with ``acl.rigs``: what only the rig identities of ``{vehicle}`` may put/delete ...
RIG_PUT = ("helilab/{fleet}/{vehicle}/state", "helilab/{fleet}/{vehicle}/z", "helilab/{fleet}/{vehicle}/truth")
#: ... and reply on / declare queryables on (its metadata);
RIG_REPLY = ("helilab/{fleet}/{vehicle}/meta",)
#: ... and, with the controllers (agents report there too), put/delete on.
REPORT_PUT = ("helilab/{fleet}/{vehicle}/status", "helilab/{fleet}/{vehicle}/log")

_TLS = "transport/link/tls/"
_USRPWD = "transport/auth/usrpwd/"
_ENDPOINT = re.compile(r"(?P<scheme>[A-Za-z0-9_-]+)/(?P<rest>.+)")


class SecurityConfigError(ValueError):
    """A security file zenoh could not use; names the file and the YAML path, never a secret."""


class Secret(str):
    """A secret string: its value for zenoh (``json.dumps``, ``str``), ``'***'`` as its ``repr``."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "'***'"


@dataclass(frozen=True)
class Identity:
    """This process's usrpwd credentials; the password is read from ``password_file``."""

    user: str
    password_file: Path
    password: Secret = field(repr=False)


@dataclass(frozen=True)
class Tls:
    """CA, this process's certificate and key (router: the server certificate), mutual TLS."""

    ca: Path
    cert: Path | None
    key: Path | None
    mutual: bool


@dataclass(frozen=True)
class Acl:
    """Who may command the rigs: ``controllers`` on ``fleets``; ``open``: extra open keys;
    ``rigs``: vehicle id -> the identities that alone may speak for that vehicle's rig (when
    given, a vehicle that is not listed has no rig that may publish)."""

    controllers: tuple[str, ...]
    fleets: tuple[str, ...] = ("*",)
    open: tuple[str, ...] = ()
    rigs: tuple[tuple[str, tuple[str, ...]], ...] = ()
    monitors: tuple[str, ...] = ()  # may put/delete on helilab/<fleet>/control only (fleet dashboard's stop)


@dataclass(frozen=True)
class Security:
    """A validated security file; :meth:`zenoh_settings` turns it into zenoh config entries."""

    source: Path
    identity: Identity | None = None
    users_file: Path | None = None
    users: tuple[str, ...] = ()  # user names of users_file (no passwords)
    tls: Tls | None = None
    acl: Acl | None = None

    @property
    def uses_tls(self) -> bool:
        return self.tls is not None

    def zenoh_settings(self, role: str) -> dict[str, Any]:
        """zenoh config entries for a session in ``role`` (``router``, ``client`` or ``peer``).

        Routers and peers (which accept connections) get the usrpwd dictionary, the
        listening certificate and the ACL; clients and peers (which connect) get the
        identity and the connecting certificate. Raises :class:`SecurityConfigError` if
        the file lacks what the role needs (e.g. a router with TLS but no certificate).
        """
        if role not in ROLES:
            raise SecurityConfigError(f"security role {role!r}: expected one of {', '.join(ROLES)}")
        accepts, connects = role in ("router", "peer"), role in ("client", "peer")
        out: dict[str, Any] = {}
        if self.identity is not None:
            out[_USRPWD + "user"] = self.identity.user
            out[_USRPWD + "password"] = self.identity.password
        if accepts and self.users_file is not None:
            out[_USRPWD + "dictionary_file"] = str(self.users_file)
        if self.tls is not None:
            tls = self.tls
            out["transport/link/protocols"] = ["tls"]
            out[_TLS + "root_ca_certificate"] = str(tls.ca)
            out[_TLS + "enable_mtls"] = tls.mutual
            out[_TLS + "verify_name_on_connect"] = True
            if accepts:
                if tls.cert is None:
                    raise SecurityConfigError(f"security file {self.source}: tls: a {role} listening on TLS "
                                              "needs its certificate and private key")
                out[_TLS + "listen_certificate"] = str(tls.cert)
                out[_TLS + "listen_private_key"] = str(tls.key)
            if connects and tls.mutual and tls.cert is not None:
                out[_TLS + "connect_certificate"] = str(tls.cert)
                out[_TLS + "connect_private_key"] = str(tls.key)
            if connects and tls.mutual and tls.cert is None:
                raise SecurityConfigError(f"security file {self.source}: tls: mutual TLS needs this {role}'s "
                                          "certificate and private key (cert, key)")
        if accepts and self.acl is not None:
            for key, value in self.access_control().items():
                out[f"access_control/{key}"] = value
        return out

    def access_control(self) -> dict[str, Any]:
        """The zenoh ``access_control`` section (router side): see the module docstring."""
        if self.acl is None:
            raise SecurityConfigError(f"security file {self.source}: no 'acl' section")
        acl = self.acl
        others = [m for m in ACL_MESSAGES if m not in ALLOW_LISTED]
        protected_put = [k.format(fleet=f) for f in acl.fleets for k in PROTECTED_PUT]
        protected_reply = [k.format(fleet=f) for f in acl.fleets for k in PROTECTED_REPLY]
        keyed = lambda keys, vehicle="*": [k.format(fleet=f, vehicle=vehicle) for f in acl.fleets  # noqa: E731
                                           for k in keys]
        open_keys = ["helilab/*/*/*/*/**"] if acl.rigs else list(OPEN_KEYS)  # rigs listed: their keys are theirs
        put, reply = ["put", "delete"], ["reply", "declare_queryable"]
        rules = [
            {"id": "declare_and_query", "messages": others, "flows": ["ingress", "egress"],
             "permission": "allow", "key_exprs": ["**"]},
            {"id": "deliver", "messages": list(ALLOW_LISTED), "flows": ["egress"],
             "permission": "allow", "key_exprs": ["**"]},
            {"id": "publish_open", "messages": list(ALLOW_LISTED), "flows": ["ingress"],
             "permission": "allow", "key_exprs": open_keys + list(acl.open)},
            {"id": "command", "messages": put, "flows": ["ingress"], "permission": "allow",
             "key_exprs": protected_put + (keyed(REPORT_PUT) if acl.rigs else [])},
            {"id": "configure", "messages": reply, "flows": ["ingress"],
             "permission": "allow", "key_exprs": protected_reply},
        ]
        by_user, by_cert = self.users_file is not None, self.tls is not None and self.tls.mutual
        subject_of: dict[str, str] = {}  # identity name -> subject id

        def subject(name: str) -> str:
            if name not in subject_of:
                subject_of[name] = f"identity{len(subject_of)}"
            return subject_of[name]

        policies = [{"id": "everybody", "rules": ["declare_and_query", "deliver", "publish_open"],
                     "subjects": ["authenticated"]},
                    {"id": "controllers", "rules": ["command", "configure"],
                     "subjects": [subject(name) for name in acl.controllers]}]
        if acl.monitors:  # the dashboard's emergency stop: control, not cmd, ref or config
            rules.append({"id": "stop", "messages": put, "flows": ["ingress"], "permission": "allow",
                          "key_exprs": [f"helilab/{f}/control" for f in acl.fleets]})
            policies.append({"id": "monitors", "rules": ["stop"],
                             "subjects": [subject(name) for name in acl.monitors]})
        for i, (vehicle, names) in enumerate(acl.rigs):
            rules += [{"id": f"rig{i}_publish", "messages": put, "flows": ["ingress"], "permission": "allow",
                       "key_exprs": keyed(RIG_PUT + REPORT_PUT, vehicle)},
                      {"id": f"rig{i}_meta", "messages": reply, "flows": ["ingress"], "permission": "allow",
                       "key_exprs": keyed(RIG_REPLY, vehicle)}]
            policies.append({"id": f"rig{i}", "rules": [f"rig{i}_publish", f"rig{i}_meta"],
                             "subjects": [subject(name) for name in names]})
        subjects: list[dict[str, Any]] = [{"id": "authenticated"}]
        for name, sid in subject_of.items():
            entry: dict[str, Any] = {"id": sid}
            if by_user:
                entry["usernames"] = [name]
            if by_cert:
                entry["cert_common_names"] = [name]
            subjects.append(entry)
        return {"enabled": True, "default_permission": "deny", "rules": rules,
                "subjects": subjects, "policies": policies}


def load_security(path: str | Path) -> Security:
    """Read and validate a security file; raises :class:`SecurityConfigError` naming file and key."""
    source = Path(path).expanduser().absolute()
    try:
        text = source.read_text(encoding="utf-8")
    except OSError as exc:
        raise SecurityConfigError(f"security file {source}: cannot read it ({exc.strerror})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise SecurityConfigError(f"security file {source}: not valid YAML{at}") from None
    return security_from_mapping(doc, source)


def security_from_mapping(doc: Any, source: str | Path) -> Security:
    """Validate a parsed security document; relative paths are relative to ``source``'s folder."""
    source = Path(source).absolute()
    check = _Checker(source)
    if not isinstance(doc, Mapping):
        raise check.error("", "expected a mapping with identity, users_file, tls and/or acl")
    check.keys(doc, "", {"identity", "users_file", "tls", "acl"})
    if not doc:
        raise check.error("", "empty: give at least one of identity, users_file, tls, acl")

    identity = None
    if doc.get("identity") is not None:
        ident = check.mapping(doc["identity"], "identity")
        if "password" in ident:
            raise check.error("identity.password", "never write a password into the security file; "
                              "put it in a file of its own and give identity.password_file")
        check.keys(ident, "identity", {"user", "password_file"})
        user = check.user_name(ident.get("user"), "identity.user")
        password_file = check.file(ident.get("password_file"), "identity.password_file")
        identity = Identity(user, password_file, check.password(password_file, "identity.password_file"))

    users_file, users = None, ()
    if doc.get("users_file") is not None:
        users_file = check.file(doc["users_file"], "users_file")
        users = check.dictionary(users_file, "users_file")

    tls = None
    if doc.get("tls") is not None:
        t = check.mapping(doc["tls"], "tls")
        check.keys(t, "tls", {"ca", "cert", "key", "mutual"})
        ca = check.file(t.get("ca"), "tls.ca")
        cert = check.file(t["cert"], "tls.cert") if t.get("cert") is not None else None
        key = check.file(t["key"], "tls.key") if t.get("key") is not None else None
        if (cert is None) != (key is None):
            raise check.error("tls", "give both cert and key, or neither")
        mutual = t.get("mutual", False)
        if not isinstance(mutual, bool):
            raise check.error("tls.mutual", f"expected true or false, got {mutual!r}")
        check.pem(ca, "tls.ca", "CERTIFICATE")
        if cert is not None:
            check.pem(cert, "tls.cert", "CERTIFICATE")
            check.pem(key, "tls.key", "PRIVATE KEY", secret=True)
            check.private(key, "tls.key")
        tls = Tls(ca, cert, key, mutual)

    acl = None
    if doc.get("acl") is not None:
        a = check.mapping(doc["acl"], "acl")
        check.keys(a, "acl", {"controllers", "fleets", "open", "rigs", "monitors"})
        controllers = check.names(a.get("controllers"), "acl.controllers")
        if not controllers:
            raise check.error("acl.controllers", "name at least one controller identity")
        fleets = check.fleets(a.get("fleets", ["*"]), "acl.fleets")
        open_keys = check.open_keys(a.get("open", []), "acl.open")
        if users_file is None and not (tls is not None and tls.mutual):
            raise check.error("acl", "access control needs authenticated identities: give users_file "
                              "(user names) and/or tls with mutual: true (certificate common names)")
        rigs = check.rigs(a.get("rigs", {}), "acl.rigs")
        monitors = check.names(a.get("monitors", []), "acl.monitors")
        if rigs:  # an open key must not hand a rig's own keys to everybody again
            owned = [zenoh.KeyExpr(k.format(fleet="*", vehicle="*")) for k in RIG_PUT + RIG_REPLY + REPORT_PUT]
            for i, key in enumerate(open_keys):
                clash = [str(k) for k in owned if zenoh.KeyExpr(key).intersects(k)]
                if clash:
                    raise check.error(f"acl.open[{i}]", f"{key!r} intersects the rig-only key {clash[0]} (acl.rigs)")
        if users_file is not None:
            for where, names in (("acl.controllers", controllers), ("acl.monitors", monitors),
                                 *((f"acl.rigs.{v}", names) for v, names in rigs)):
                unknown = [c for c in names if c not in users]
                if unknown:
                    raise check.error(where, f"{', '.join(map(repr, unknown))} not in users_file {users_file}")
        acl = Acl(controllers, fleets, open_keys, rigs, monitors)

    return Security(source, identity, users_file, users, tls, acl)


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


def safe_rust_log(spec: str | None, default: str = "error") -> str:
    """A zenoh log filter (``RUST_LOG`` syntax) that never logs the configuration.

    zenoh logs its configuration, passwords included, at DEBUG on ``zenoh::api::session``;
    this caps that target at WARN (ERROR or OFF when the global level is that strict; its INFO
    lines would also land on stdout, where commands print JSON) and leaves the rest of ``spec``
    (or ``default``) as it is.
    """
    spec = (spec or "").strip() or default
    kept = [d for d in spec.split(",") if d.strip() and not d.strip().startswith("zenoh::api::session")]
    levels = [d.strip().lower() for d in kept if "=" not in d]
    cap = levels[-1] if levels and levels[-1] in ("error", "off") else "warn"
    return ",".join(kept + [f"zenoh::api::session={cap}"])


def init_zenoh_log(default: str = "error") -> None:
    """Start zenoh's log like ``zenoh.init_log_from_env_or(default)``, with :func:`safe_rust_log`."""
    os.environ["RUST_LOG"] = safe_rust_log(os.environ.get("RUST_LOG"), default)
    zenoh.init_log_from_env_or(default)


class _Checker:
    """Validation helpers; every message names the security file and the YAML path."""

    def __init__(self, source: Path) -> None:
        self.source = source

    def error(self, where: str, message: str) -> SecurityConfigError:
        return SecurityConfigError(f"security file {self.source}{': ' + where if where else ''}: {message}")

    def keys(self, doc: Mapping[str, Any], where: str, allowed: set[str]) -> None:
        unknown = sorted(str(k) for k in doc if k not in allowed)
        if unknown:
            prefix = f"{where}." if where else ""
            raise self.error(prefix + unknown[0], f"unknown setting (expected {', '.join(sorted(allowed))})")

    def mapping(self, value: Any, where: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.error(where, f"expected a mapping, got {type(value).__name__}")
        return value

    def user_name(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.error(where, "expected a non-empty user name")
        if value != value.strip() or ":" in value or "\n" in value:
            raise self.error(where, f"user name {value!r} must not contain ':', line breaks or surrounding blanks")
        return value

    def names(self, value: Any, where: str) -> tuple[str, ...]:
        if not isinstance(value, list):
            raise self.error(where, "expected a list of user names or certificate common names")
        names = tuple(self.user_name(v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(set(names)) != len(names):
            raise self.error(where, "a name is listed twice")
        return names

    def rigs(self, value: Any, where: str) -> tuple[tuple[str, tuple[str, ...]], ...]:
        if not isinstance(value, dict):
            raise self.error(where, "expected a mapping: vehicle id -> list of rig identities")
        out = []
        for vehicle, names in value.items():
            try:
                check_vehicle(vehicle)
            except KeyNameError as exc:
                raise self.error(f"{where}.{vehicle}", str(exc)) from None
            names = self.names(names, f"{where}.{vehicle}")
            if not names:
                raise self.error(f"{where}.{vehicle}", "name at least one rig identity")
            out.append((vehicle, names))
        return tuple(out)

    def fleets(self, value: Any, where: str) -> tuple[str, ...]:
        if not isinstance(value, list) or not value:
            raise self.error(where, 'expected a non-empty list of fleet names, or ["*"] for every fleet')
        fleets = []
        for i, fleet in enumerate(value):
            try:
                fleets.append(check_name(fleet, "fleet name", wildcard=True))
            except KeyNameError as exc:
                raise self.error(f"{where}[{i}]", str(exc)) from None
        return ("*",) if "*" in fleets else tuple(dict.fromkeys(fleets))

    def open_keys(self, value: Any, where: str) -> tuple[str, ...]:
        if not isinstance(value, list):
            raise self.error(where, "expected a list of key expressions")
        protected = [zenoh.KeyExpr(k.format(fleet="*")) for k in PROTECTED_PUT + PROTECTED_REPLY]
        keys = []
        for i, key in enumerate(value):
            try:
                expr = zenoh.KeyExpr(key) if isinstance(key, str) else None
            except zenoh.ZError:
                expr = None
            if expr is None:
                raise self.error(f"{where}[{i}]", f"{key!r} is not a zenoh key expression")
            clash = [str(p) for p in protected if expr.intersects(p)]
            if clash:
                raise self.error(f"{where}[{i}]", f"{key!r} intersects the controller-only key {clash[0]}")
            keys.append(str(expr))
        return tuple(keys)

    def file(self, value: Any, where: str) -> Path:
        if not isinstance(value, str) or not value:
            raise self.error(where, "expected a file path (relative to the security file)")
        path = Path(value).expanduser()
        if not path.is_absolute():
            path = self.source.parent / path
        if not path.is_file():
            raise self.error(where, f"file {value} ({path}) does not exist or is not a file")
        if not os.access(path, os.R_OK):
            raise self.error(where, f"file {path} is not readable")
        return path

    def private(self, path: Path, where: str) -> None:
        mode = path.stat().st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            log.warning("security file %s: %s: %s can be read by other users (mode %o); chmod 600 it",
                        self.source, where, path, stat.S_IMODE(mode))

    def password(self, path: Path, where: str) -> Secret:
        self.private(path, where)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            raise self.error(where, f"file {path} cannot be read as UTF-8 text") from None
        lines = [line for line in text.splitlines() if line.strip()]
        if len(lines) != 1:
            raise self.error(where, f"file {path} must hold the password on exactly one line "
                             f"(it has {len(lines)} non-blank lines)")
        # zenoh trims the passwords of its dictionary: trim ours the same way
        return Secret(lines[0].strip())

    def dictionary(self, path: Path, where: str) -> tuple[str, ...]:
        """Check ``user:password`` lines as zenoh parses them; return the user names.

        Messages give line numbers only: a malformed line may well be a password.
        """
        self.private(path, where)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            raise self.error(where, f"file {path} cannot be read as UTF-8 text") from None
        users: list[str] = []
        for number, line in enumerate(text.splitlines(), 1):
            line = line.strip()
            if not line:
                continue
            user, colon, password = line.partition(":")
            if not colon:
                raise self.error(where, f"file {path} line {number}: expected user:password")
            user = user.strip()
            if not user:
                raise self.error(where, f"file {path} line {number}: empty user name")
            if not password.strip():
                raise self.error(where, f"file {path} line {number}: empty password")
            if user in users:
                raise self.error(where, f"file {path} line {number}: the user of an earlier line again")
            users.append(user)
        if not users:
            raise self.error(where, f"file {path} lists no user")
        return tuple(users)

    def pem(self, path: Path, where: str, label: str, secret: bool = False) -> None:
        try:
            head = path.read_bytes()[:1 << 16]
        except OSError:
            raise self.error(where, f"file {path} is not readable") from None
        if b"ENCRYPTED" in head:
            raise self.error(where, f"file {path} is an encrypted key: zenoh needs an unencrypted PEM key")
        if b"-----BEGIN " not in head or label.encode() not in head:
            what = "private key" if secret else "certificate"
            raise self.error(where, f"file {path} is not a PEM {what} (no '-----BEGIN ...{label}-----' line)")


def redact(settings: Mapping[str, Any]) -> dict[str, Any]:
    """``settings`` with every :class:`Secret` replaced by ``'***'`` (for messages and logs)."""
    return {k: ("***" if isinstance(v, Secret) else v) for k, v in settings.items()}


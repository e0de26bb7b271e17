"""The lab security file: its model (:class:`Security`), validation (:func:`load_security`) and
the zenoh settings it gives one process (:meth:`Security.zenoh_settings`). See the package
docstring of :mod:`fleet.bus.security` for what zenoh does with them.
"""

from __future__ import annotations

import logging
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from pydantic import ValidationError

from ...config.errors import ConfigError, UserError, describe
from ...config.yamlfile import parse_yaml
from .acl import PROTECTED_PUT, PROTECTED_REPLY, REPORT_PUT, RIG_PUT, RIG_REPLY, Acl, access_control
from .redact import Secret
from .spec import SecurityFile

log = logging.getLogger(__name__)

ROLES = ("router", "client", "peer")

_TLS = "transport/link/tls/"
_USRPWD = "transport/auth/usrpwd/"


class SecurityConfigError(UserError, ValueError):
    """A security file zenoh could not use; names the file and the YAML path, never a secret."""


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


AUTHENTICATED = "access control needs authenticated identities: give users_file (user names) and/or tls with " \
    "mutual: true (certificate common names)"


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
            if self.users_file is None and not (self.tls is not None and self.tls.mutual):
                raise SecurityConfigError(f"security file {self.source}: acl: a {role}'s {AUTHENTICATED}")
            for key, value in self.access_control().items():
                out[f"access_control/{key}"] = value
        return out

    def access_control(self) -> dict[str, Any]:
        """The zenoh ``access_control`` section (router side): see :mod:`fleet.bus.security.acl`."""
        if self.acl is None:
            raise SecurityConfigError(f"security file {self.source}: no 'acl' section")
        return access_control(self.acl, by_user=self.users_file is not None,
                              by_cert=self.tls is not None and self.tls.mutual)


def load_security(path: str | Path) -> Security:
    """Read and validate a security file; raises :class:`SecurityConfigError` naming file and key."""
    source = Path(path).expanduser().absolute()
    try:
        text = source.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or "not UTF-8 text"
        raise SecurityConfigError(f"security file {source}: cannot read it ({why})") from None
    try:  # bounded like every configuration file; the message never quotes the document
        doc = parse_yaml(text, f"security file {source}")
    except ConfigError as exc:
        raise SecurityConfigError(str(exc).split(": not valid YAML")[0] + ": not valid YAML"
                                  + _line_of(str(exc)) if "not valid YAML" in str(exc) else str(exc)) from None
    return security_from_mapping(doc, source)


def security_from_mapping(doc: Any, source: str | Path) -> Security:
    """Validate a parsed security document; relative paths are relative to ``source``'s folder.

    The document's shape is validated by the typed model :class:`.spec.SecurityFile` (the mechanism
    of every helilab configuration file); what needs the file system or zenoh is checked here.
    """
    source = Path(source).absolute()
    check = _Checker(source)
    if isinstance(doc, Mapping) and not doc:
        raise check.error("", "empty: give at least one of identity, users_file, tls, acl")
    if isinstance(doc, Mapping) and isinstance(doc.get("identity"), Mapping) and "password" in doc["identity"]:
        raise check.error("identity.password", "never write a password into the security file; "
                          "put it in a file of its own and give identity.password_file")
    try:
        spec = SecurityFile.model_validate(doc)
    except ValidationError as exc:
        raise SecurityConfigError(str(describe(exc, doc, f"security file {source}", SecurityFile))) from None

    identity = None
    if spec.identity is not None:
        password_file = check.file(spec.identity.password_file, "identity.password_file")
        identity = Identity(spec.identity.user, password_file, check.password(password_file, "identity.password_file"))

    users_file, users = None, ()
    if spec.users_file is not None:
        users_file = check.file(spec.users_file, "users_file")
        users = check.dictionary(users_file, "users_file")

    tls = None
    if spec.tls is not None:
        ca = check.file(spec.tls.ca, "tls.ca")
        check.pem(ca, "tls.ca", "CERTIFICATE")
        cert = key = None
        if spec.tls.cert is not None:
            cert, key = check.file(spec.tls.cert, "tls.cert"), check.file(spec.tls.key, "tls.key")
            check.pem(cert, "tls.cert", "CERTIFICATE")
            check.pem(key, "tls.key", "PRIVATE KEY", secret=True)
            check.private(key, "tls.key")
        tls = Tls(ca, cert, key, spec.tls.mutual)

    acl = None
    if spec.acl is not None:
        a = spec.acl
        # a router's acl needs authenticated identities (checked again when a router uses it); a
        # process with an identity may carry the lab's acl without them: the supervisor reads acl.rigs
        # to bundle (fleet.bus.bundles), which needs the identity names alone, never their passwords
        if users_file is None and not (tls is not None and tls.mutual) and identity is None:
            raise check.error("acl", AUTHENTICATED)
        fleets = ("*",) if "*" in a.fleets else tuple(dict.fromkeys(a.fleets))
        open_keys = check.open_keys(a.open, "acl.open")
        rigs = tuple((vehicle, tuple(names)) for vehicle, names in a.rigs.items())
        if rigs:  # an open key must not hand a rig's own keys to everybody again
            owned = [zenoh.KeyExpr(k.format(fleet="*", vehicle="*")) for k in RIG_PUT + RIG_REPLY + REPORT_PUT]
            for i, key in enumerate(open_keys):
                clash = [str(k) for k in owned if zenoh.KeyExpr(key).intersects(k)]
                if clash:
                    raise check.error(f"acl.open[{i}]", f"{key!r} intersects the rig-only key {clash[0]} (acl.rigs)")
        if a.readers.model_fields_set and not rigs:
            raise check.error("acl.readers", "read rules need acl.rigs: without it every identity may act as a rig, "
                              "and so may read what a rig reads")
        for vehicle in a.readers.needs:
            if vehicle not in a.rigs:
                raise check.error(f"acl.readers.needs.{vehicle}", "not a vehicle of acl.rigs")
        monitors = tuple(a.readers.monitors)
        if users_file is not None:
            for where, names in (("acl.controllers", a.controllers), ("acl.readers.monitors", monitors),
                                 *((f"acl.rigs.{v}", names) for v, names in rigs)):
                unknown = [c for c in names if c not in users]
                if unknown:
                    raise check.error(where, f"{', '.join(map(repr, unknown))} not in users_file {users_file}")
        needs = tuple((vehicle, tuple(others)) for vehicle, others in a.readers.needs.items())
        acl = Acl(tuple(a.controllers), fleets, open_keys, rigs, monitors, needs)

    return Security(source, identity, users_file, users, tls, acl)


def _line_of(message: str) -> str:
    """' (line L, column C)' of a YAML syntax error, without the parser's text (it may quote a secret)."""
    head = message.split(": not valid YAML", 1)[1]
    return head.split(":", 1)[0] if head.startswith(" (line") else ""


class _Checker:
    """Validation helpers; every message names the security file and the YAML path."""

    def __init__(self, source: Path) -> None:
        self.source = source

    def error(self, where: str, message: str) -> SecurityConfigError:
        return SecurityConfigError(f"security file {self.source}{': ' + where if where else ''}: {message}")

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

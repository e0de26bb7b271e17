"""The typed model of a lab security file (pydantic, like every helilab configuration file).

This module checks the document's *shape*: known keys only, names that zenoh can use as user
names or key chunks, non-empty lists without repeats, ``cert`` and ``key`` together. What needs the
file system or zenoh (files that exist and are PEM, password files of one line, open keys that do not
intersect protected ones, names listed in ``users_file``) is checked by :mod:`.file` on the typed
result. Paths are as written, relative to the security file's folder.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, Field, StrictBool, model_validator

from ...config.base import Spec
from ..keys import KeyNameError, check_name, check_vehicle


def _user_name(value: str) -> str:
    if not value.strip():
        raise ValueError("expected a non-empty user name")
    if value != value.strip() or ":" in value or "\n" in value:
        raise ValueError(f"user name {value!r} must not contain ':', line breaks or surrounding blanks")
    return value


def _distinct(names: list[str]) -> list[str]:
    if len(set(names)) != len(names):
        raise ValueError("a name is listed twice")
    return names


def _non_empty(message: str):
    def check(names: list[str]) -> list[str]:
        if not names:
            raise ValueError(message)
        return names
    return check


def _key_name(check):
    def validate(value: str) -> str:
        try:
            return check(value)
        except KeyNameError as exc:
            raise ValueError(str(exc)) from None
    return validate


#: a usrpwd user name or a certificate's common name
UserName = Annotated[str, AfterValidator(_user_name)]
Names = Annotated[list[UserName], AfterValidator(_distinct)]
VehicleId = Annotated[str, AfterValidator(_key_name(check_vehicle))]
FleetName = Annotated[str, AfterValidator(_key_name(lambda v: check_name(v, "fleet name", wildcard=True)))]
#: a file path, relative to the security file's folder
FilePath = Annotated[str, Field(min_length=1)]


class IdentitySpec(Spec):
    """This process's usrpwd credentials; the password lives in a file of its own."""

    user: UserName
    password_file: FilePath


class TlsSpec(Spec):
    """The lab CA, this process's certificate and key (a router's: the server certificate)."""

    ca: FilePath
    cert: FilePath | None = None
    key: FilePath | None = None
    mutual: StrictBool = False

    @model_validator(mode="after")
    def _pair(self) -> "TlsSpec":
        if (self.cert is None) != (self.key is None):
            raise ValueError("give both cert and key, or neither")
        return self


class ReadersSpec(Spec):
    """Read rules: ``monitors`` read everything but run configurations; ``needs``: vehicle id ->
    the vehicles whose state its rig identities may read (those its controller needs there)."""

    monitors: Names = []
    needs: dict[VehicleId, list[VehicleId]] = {}


class AclSpec(Spec):
    """The router's access control (see :mod:`.acl` for the rules it generates)."""

    controllers: Annotated[Names, AfterValidator(_non_empty("name at least one controller identity"))]
    fleets: Annotated[list[FleetName], Field(min_length=1)] = ["*"]
    open: list[str] = []
    rigs: dict[VehicleId, Annotated[Names, AfterValidator(_non_empty("name at least one rig identity"))]] = {}
    readers: ReadersSpec = ReadersSpec()


class SecurityFile(Spec):
    """A lab security file: ``identity`` (this process), ``users_file`` (the router's usrpwd
    dictionary), ``tls`` and ``acl``; at least one of them."""

    identity: IdentitySpec | None = None
    users_file: FilePath | None = None
    tls: TlsSpec | None = None
    acl: AclSpec | None = None

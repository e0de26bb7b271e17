"""Which rig hosts of a run send bundles (one sample per tick for all their vehicles).

A rig host says in each vehicle's metadata which host it flies in (``host``,
:func:`fleet.bus.keys.host_name`). The supervisor groups the run's vehicles by it and gives the
groups of two or more to every process in the run configuration (``bundles``): the rig host
then publishes one ``state`` bundle per tick on ``helilab/<fleet>/@<host>/state`` and takes
its commands as one bundle on ``.../@<host>/cmd``; controllers subscribe to those keys instead
of the vehicles' own. Receivers accept in a bundle only the vehicles listed for its host
(:class:`fleet.bus.origin.BundleOrigins`).

The host's name is its first vehicle's id on an open bus, and its identity (the usrpwd user
name) on a secured one, where the router's ACL (:mod:`fleet.bus.security.acl`) lets that
identity alone publish ``@<identity>/state`` and receive ``@<identity>/cmd``. There the
supervisor bundles a host only when its own security file holds the lab's ``acl.rigs`` and every
vehicle of the host lists that identity (the identity may speak for each of them), and no rig
identity reads any of them for a controller of its own (``acl.readers.needs``: those read the
vehicles' own keys). Otherwise, and for identities known only by a certificate, every vehicle
keeps its own keys.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .keys import KeyNameError, check_name, host_name, is_name
from .presence import RigInfo
from .security import Security
from .security.acl import rig_vehicles


def bundle_host(vehicles: Sequence[str], security: Security | None) -> str | None:
    """The name a rig host serving ``vehicles`` bundles under (see the module docstring); None: no bundles."""
    if security is None:
        return host_name(list(vehicles))
    if security.identity is None or not is_name(security.identity.user):
        return None
    return security.identity.user


def host_bundles(rigs: Mapping[str, RigInfo], ids: Sequence[str], security: Security | None) -> dict[str, list[str]]:
    """``{host: [vehicle ids in fleet order]}`` for every host flying two or more of ``ids`` that may
    bundle them (see the module docstring); ``security``: the supervisor's security file."""
    groups: dict[str, list[str]] = {}
    for vid in ids:
        info = rigs.get(vid)
        host = info.meta.get("host") if info is not None and info.meta is not None else None
        if not isinstance(host, str):
            continue
        try:
            groups.setdefault(check_name(host, "host name"), []).append(vid)
        except KeyNameError:  # metadata comes from the network: a bad name only means no bundle
            continue
    groups = {host: vids for host, vids in groups.items() if len(vids) > 1}
    if security is None:
        return groups
    if security.acl is None or not security.acl.rigs:
        return {}
    allowed = rig_vehicles(security.acl)
    read_by_rigs = {w for _, needed in security.acl.needs for w in needed}
    return {host: vids for host, vids in groups.items()
            if set(vids) <= allowed.get(host, set()) and not read_by_rigs & set(vids)}

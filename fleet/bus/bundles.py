"""Which rig hosts of a run send bundles (one sample per tick for all their vehicles).

A rig host says in each vehicle's metadata which host it flies in (``host``,
:func:`fleet.bus.keys.host_name`). The supervisor groups the run's vehicles by it and gives the
groups of two or more to every process in the run configuration (``bundles``): the rig host
then publishes one ``state`` bundle per tick on ``helilab/<fleet>/@<host>/state`` and takes
its commands as one bundle on ``.../@<host>/cmd``; controllers subscribe to those keys instead
of the vehicles' own. Receivers accept in a bundle only the vehicles listed for its host
(:class:`fleet.bus.origin.BundleOrigins`).

Only on a bus without a security file. A host key is a verbatim chunk that no ACL wildcard
covers, so a router with access control refuses every bundle unless a rule names its key; the
rules that would let exactly the identities allowed for all of a host's vehicles publish its
bundle are not generated yet, and the supervisor cannot see the router's ACL anyway (its own
security file need not hold it). On a secured bus every vehicle keeps its own keys.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .keys import KeyNameError, check_name
from .presence import RigInfo


def host_bundles(rigs: Mapping[str, RigInfo], ids: Sequence[str], secured: bool) -> dict[str, list[str]]:
    """``{host: [vehicle ids in fleet order]}`` for every host flying two or more of ``ids``;
    empty on a ``secured`` bus (see the module docstring)."""
    if secured:
        return {}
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
    return {host: vids for host, vids in groups.items() if len(vids) > 1}

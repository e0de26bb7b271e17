"""Who a sample speaks for: the key it came on, its header's vehicle index and its vehicle-id CRC.

The router's access control (``acl.rigs``) decides who may publish on a vehicle's key; the
header is written by the publisher and proves nothing. A receiver that files a sample under
the header's vehicle index would let heli1's rig, publishing on its own ``heli1/state``
key, speak for heli2. :class:`Origins` accepts a sample only when all three name the same
vehicle of the fleet, and says why not otherwise (the reason a :class:`~fleet.wire.DropCounter`
counts it under).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .keys import host_key, vehicle_key
from ..wire import Message, vehicle_hash

#: drop reasons: the key is no vehicle of this fleet's topic; the header's index, or its CRC,
#: names another vehicle than the key
FOREIGN_KEY, HEADER_INDEX, HEADER_CRC = "foreign-key", "header-index", "header-crc"


class Origins:
    """The vehicles (fleet order) that may send samples of one topic, by key."""

    def __init__(self, fleet: str, ids: Sequence[str], topic: str):
        self.by_key = {vehicle_key(fleet, vid, topic): (i, vid, vehicle_hash(vid)) for i, vid in enumerate(ids)}

    def check(self, key: str, msg: Message) -> tuple[str, str] | None:
        """None if ``msg`` on ``key`` speaks for the key's vehicle; else (reason, detail)."""
        origin = self.by_key.get(key)
        if origin is None:
            return FOREIGN_KEY, f"{key} is not a vehicle of this fleet"
        index, vid, crc = origin
        if msg.vehicle != index:
            return HEADER_INDEX, f"on {vid}'s key, a header naming vehicle index {msg.vehicle} (not {index})"
        if msg.vehicle_hash != crc:
            return HEADER_CRC, f"on {vid}'s key, a header whose vehicle-id CRC {msg.vehicle_hash:#010x} is not {vid}'s"
        return None


class BundleOrigins:
    """The vehicles (fleet indices) each host key of one topic may carry: ``bundles`` of the run
    configuration, ``{host: [vehicle id, ...]}`` (decided by the supervisor, not by the sender)."""

    def __init__(self, fleet: str, ids: Sequence[str], bundles: Mapping[str, Sequence[str]], topic: str):
        self.by_key = {host_key(fleet, host, topic): (host, {ids.index(v): (v, vehicle_hash(v)) for v in vehicles})
                       for host, vehicles in bundles.items()}

    def check(self, key: str, msg: Message) -> tuple[str, str] | None:
        """None if ``msg`` in a bundle on ``key`` speaks for a vehicle that host flies; else (reason, detail)."""
        entry = self.by_key.get(key)
        if entry is None:
            return FOREIGN_KEY, f"{key} is not a host key of this run"
        host, allowed = entry
        origin = allowed.get(msg.vehicle)
        if origin is None:
            return HEADER_INDEX, f"in host {host}'s bundle, a header naming vehicle index {msg.vehicle}, not one it flies"
        vid, crc = origin
        if msg.vehicle_hash != crc:
            return HEADER_CRC, f"in host {host}'s bundle, a header whose vehicle-id CRC {msg.vehicle_hash:#010x} is not {vid}'s"
        return None

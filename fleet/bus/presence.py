"""Rig presence: a rig announces itself, agents discover and wait for rigs.

A live rig holds a liveliness token ``helilab/<fleet>/rigs/<vehicle>`` and answers queries
on ``helilab/<fleet>/<vehicle>/meta`` with JSON metadata::

    {"fleet": "lab", "id": "heli1", "type": "tandem3dof", "parameters": {"m_h": 1.4},
     "rate_hz": 100.0, "driver": <the rig's driver name>,
     "software": {"helilab": "0.1.0", "zenoh": "1.10.2", "wire": 1}, "host": "heli1"}

``host``: the bundle name of the rig host the vehicle flies in (:func:`fleet.bus.keys.host_name`),
null for a rig alone in its process. ``replay``: true for the vehicles of a ``fleet replay``, which
announce themselves in the replay key space (:data:`fleet.bus.keys.REPLAY`), never among rigs.

The token goes away when the rig closes or its process dies (the TCP link drops; a hung
host is detected within the zenoh lease, 10 s by default).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import zenoh

from fleet import wire
from fleet.bus.keys import REPLAY, ROOT, KeyNameError, check_name, check_vehicle, parse_rig_key, parse_vehicle_key, \
    rig_key, vehicle_key

log = logging.getLogger(__name__)

_POLL = 0.05


@dataclass(frozen=True)
class RigInfo:
    """A live rig; ``meta`` is None if it did not answer the metadata query in time."""

    fleet: str
    vehicle: str
    meta: Mapping[str, Any] | None


class RigsMissingError(TimeoutError):
    """Some awaited rigs are not on the bus (or are announced twice); names them."""

    def __init__(self, message: str, missing: Iterable[str], duplicated: Iterable[str] = ()) -> None:
        super().__init__(message)
        self.missing = tuple(missing)
        self.duplicated = tuple(duplicated)


def rig_metadata(
    fleet: str,
    vehicle: str,
    *,
    vehicle_type: str,
    parameters: Mapping[str, float],
    rate_hz: float,
    driver: str,
    host: str | None = None,
    replay: bool = False,
) -> dict[str, Any]:
    """The metadata document a rig publishes (see the module docstring)."""
    return {
        "fleet": check_name(fleet, "fleet name"),
        "id": check_vehicle(vehicle),
        "type": vehicle_type,
        "parameters": {str(k): float(v) for k, v in parameters.items()},
        "rate_hz": float(rate_hz),
        "driver": driver,
        "software": {"helilab": _version("helilab"), "zenoh": _version("eclipse-zenoh"), "wire": wire.VERSION},
        "host": None if host is None else check_name(host, "host name"),
        "replay": bool(replay),
    }


def _version(distribution: str) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "unknown"


class Rig:
    """A rig's presence on the bus; :meth:`close` (or leaving ``with``) withdraws it."""

    def __init__(self, session: zenoh.Session, meta: Mapping[str, Any]) -> None:
        self.fleet = check_name(meta["fleet"], "fleet name")
        self.vehicle = check_vehicle(meta["id"])
        self.meta = meta
        space = REPLAY if meta.get("replay") else ROOT  # a replay is never announced among rigs
        self._reply = json.dumps(meta, allow_nan=False).encode()
        self._key = vehicle_key(self.fleet, self.vehicle, "meta", space)
        # queryable first: whoever sees the token can already query the metadata
        self._queryable = session.declare_queryable(self._key, self._on_query, complete=True)
        self._token = session.liveliness().declare_token(rig_key(self.fleet, self.vehicle, space))

    def _on_query(self, query: zenoh.Query) -> None:
        # reply on our own key: query.key_expr may be a pattern such as helilab/*/*/meta
        query.reply(self._key, self._reply, encoding=zenoh.Encoding.APPLICATION_JSON)

    def close(self) -> None:
        self._token.undeclare()
        self._queryable.undeclare()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def announce_rig(
    session: zenoh.Session,
    fleet: str,
    vehicle: str,
    *,
    vehicle_type: str,
    parameters: Mapping[str, float],
    rate_hz: float,
    driver: str,
    host: str | None = None,
    replay: bool = False,
) -> Rig:
    """Announce a rig (``replay``: a replay's vehicle, in the replay key space): metadata queryable
    plus liveliness token. Raises ValueError on bad names or NaN."""
    meta = rig_metadata(fleet, vehicle, vehicle_type=vehicle_type, parameters=parameters,
                        rate_hz=rate_hz, driver=driver, host=host, replay=replay)
    return Rig(session, meta)


def list_rigs(session: zenoh.Session, fleet: str = "*", timeout: float = 1.0, space: str = ROOT) -> list[RigInfo]:
    """Live rigs of ``fleet`` (``"*"``: all fleets) with their metadata, sorted by (fleet, vehicle);
    ``space``: :data:`~fleet.bus.keys.REPLAY` lists the vehicles of replays instead.

    A vehicle id announced by two processes appears twice. Returns within about ``timeout``.
    """
    deadline = time.monotonic() + timeout
    live: set[tuple[str, str]] = set()
    for reply in session.liveliness().get(rig_key(fleet, "*", space), timeout=timeout):
        if reply.ok is not None:
            try:
                live.add(parse_rig_key(str(reply.ok.key_expr), space))
            except KeyNameError as exc:
                log.debug("ignoring liveliness token: %s", exc)
    if not live:
        return []
    metas: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    replies = session.get(vehicle_key(fleet, "*", "meta", space), target=zenoh.QueryTarget.ALL,
                          consolidation=zenoh.ConsolidationMode.NONE,
                          timeout=max(deadline - time.monotonic(), 0.05))
    for reply in replies:
        if reply.ok is None:
            log.warning("rig metadata query: error reply %r", reply.err.payload.to_string())
            continue
        try:
            fleet_name, vehicle, _ = parse_vehicle_key(str(reply.ok.key_expr), space)
            meta = json.loads(reply.ok.payload.to_bytes())
        except (KeyNameError, ValueError) as exc:
            log.warning("rig metadata from %s dropped: %s", reply.ok.key_expr, exc)
            continue
        if isinstance(meta, dict):
            metas.setdefault((fleet_name, vehicle), []).append(meta)
    return [RigInfo(f, v, meta) for f, v in sorted(live) for meta in metas.get((f, v), [None])]


def wait_for_rigs(session: zenoh.Session, fleet: str, ids: Iterable[str], timeout: float = 5.0) -> dict[str, RigInfo]:
    """Wait until every rig in ``ids`` is live with metadata, announced once; ``{id: RigInfo}``.

    Duplicates are caught only if both announcements are visible when the rigs are found.
    Raises :class:`RigsMissingError` naming the missing (or duplicated) ids after ``timeout``.
    """
    check_name(fleet, "fleet name")
    wanted = sorted({check_vehicle(i) for i in ids})
    deadline = time.monotonic() + timeout
    while True:
        rigs = list_rigs(session, fleet, timeout=min(1.0, max(deadline - time.monotonic(), 0.05)))
        found: dict[str, list[RigInfo]] = {}
        for rig in rigs:
            found.setdefault(rig.vehicle, []).append(rig)
        missing = [i for i in wanted if not any(r.meta is not None for r in found.get(i, []))]
        duplicated = [i for i in wanted if len(found.get(i, [])) > 1]
        if not missing and not duplicated:
            return {i: found[i][0] for i in wanted}
        if time.monotonic() >= deadline:
            break
        time.sleep(_POLL)
    problems = []
    if missing:
        silent = [i for i in missing if i in found]
        problems.append(f"missing {', '.join(missing)}"
                        + (f" (alive but not answering metadata: {', '.join(silent)}; with access control the "
                           "router passes a rig's metadata on only if acl.rigs lists its identity for that "
                           "vehicle)" if silent else ""))
    if duplicated:
        problems.append(f"announced by more than one process: {', '.join(duplicated)}")
    present = sorted(found)
    raise RigsMissingError(
        f"fleet {fleet!r}: rigs not ready after {timeout:g} s: {'; '.join(problems)}; "
        f"present: {', '.join(present) if present else 'none'}",
        missing, duplicated)

"""Key-expression scheme of the helilab bus.

=====================================  ==================================================
key                                    use
=====================================  ==================================================
``helilab/<fleet>/<vehicle>/state``    plant -> agents: measured/simulated state
``helilab/<fleet>/<vehicle>/truth``    plant -> recorder: true state, applied input, timing
``helilab/<fleet>/<vehicle>/cmd``      agent -> plant: input command
``helilab/<fleet>/<vehicle>/z``        performance output ``z = H x``
``helilab/<fleet>/<vehicle>/status``   health/diagnostics of a vehicle
``helilab/<fleet>/<vehicle>/log``      UTF-8 text: reasons for refusals, aborts, errors
``helilab/<fleet>/<vehicle>/event``    typed safety events: landing, safe state (:mod:`fleet.bus.events`)
``helilab/<fleet>/<vehicle>/meta``     queryable: JSON metadata of a rig
``helilab/<fleet>/<vehicle>/config``   queryable (supervisor): JSON run configuration of the rig
``helilab/<fleet>/<vehicle>/gains``    queryable (supervisor): the agent's, with the gain K
``helilab/<fleet>/ref``                fleet reference trajectory
``helilab/<fleet>/control``            fleet-wide control (arm, start, stop, abort): the supervisor
``helilab/<fleet>/abort``              ABORT only: monitors (a dashboard's stop) and the supervisor
``helilab/<fleet>/rigs/<vehicle>``     liveliness token of a live rig
``helilab/<fleet>/@<host>/state``      rig host -> controllers: one bundle of its vehicles' states
``helilab/<fleet>/@<host>/cmd``        controller host -> rig host: one bundle of their commands
``helilab/@replay/<fleet>/...``        a replay (``fleet replay``): the same scheme under :data:`REPLAY`
=====================================  ==================================================

Replays live in a key space of their own, :data:`REPLAY` (``helilab/@replay``), whose ``@replay``
chunk is verbatim: no wildcard matches it, so no rig, agent or supervisor (whose keys are all
built under :data:`ROOT`) can ever receive a replay's samples, answers or tokens, whatever it
subscribes to; a monitor that wants to show replays subscribes there by name. Every builder
and parser takes ``space`` (:data:`ROOT` or :data:`REPLAY`).

Host keys (:func:`host_key`) carry one *bundle* per tick (:func:`fleet.wire.decode_bundle`)
instead of one sample per vehicle. Their ``@`` chunk is a zenoh *verbatim* chunk: no wildcard
matches it (``helilab/**`` and ``helilab/*/*/state`` do not), so a bundle reaches only who
subscribes to that exact key, and a router's ACL allows it only by a rule naming it. The
supervisor decides which rig hosts bundle and tells every process (``bundles`` in the run
configuration); receivers accept in a bundle only the vehicles it lists for that host.

Fleet and vehicle names are single key chunks: 1-64 characters from ``[A-Za-z0-9_-]``,
starting with a letter or digit, so they can never form zenoh wildcards (``*``, ``**``,
``$*``) or forbidden characters (``?``, ``#``), nor empty chunks. The vehicle names
``ref``, ``control``, ``abort`` and ``rigs`` are reserved. Builders accept ``"*"`` for the fleet or
vehicle to make a pattern for subscribing or querying; publish only on concrete keys.
"""

from __future__ import annotations

import re

from vehicles.errors import UserError

ROOT = "helilab"
REPLAY = f"{ROOT}/@replay"  # the key space of replays: a verbatim chunk, matched by no wildcard
SPACES = (ROOT, REPLAY)
VEHICLE_TOPICS = ("state", "truth", "cmd", "z", "status", "log", "event", "meta", "config", "gains")
FLEET_TOPICS = ("ref", "control", "abort")
HOST_TOPICS = ("state", "cmd")
RIGS = "rigs"
RESERVED_VEHICLES = frozenset(FLEET_TOPICS + (RIGS,))
MAX_NAME = 64
WILDCARD = "*"

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")


class KeyNameError(UserError, ValueError):
    """A fleet/vehicle name or key that does not fit the bus key scheme."""


def check_name(name: str, what: str = "name", *, wildcard: bool = False) -> str:
    """Return ``name`` if it is a valid fleet/vehicle name, else raise :class:`KeyNameError`.

    With ``wildcard=True`` the single-chunk wildcard ``"*"`` is accepted too.
    """
    if not isinstance(name, str):
        raise KeyNameError(f"{what} must be a string, got {type(name).__name__}")
    if wildcard and name == WILDCARD:
        return name
    if not name:
        raise KeyNameError(f"{what} is empty (zenoh forbids empty key chunks)")
    if len(name) > MAX_NAME:
        raise KeyNameError(f"{what} {name!r} is {len(name)} characters long, at most {MAX_NAME}")
    if "/" in name:
        raise KeyNameError(f"{what} {name!r} contains '/': it must be a single key chunk")
    special = sorted(set(name) & set("*$?#"))
    if special:
        raise KeyNameError(f"{what} {name!r} contains {', '.join(map(repr, special))}: "
                           "zenoh reserves these for wildcards and selectors")
    if not _NAME.fullmatch(name):
        bad = sorted({c for c in name if not (c.isascii() and (c.isalnum() or c in "_-"))})
        why = f"contains {', '.join(map(repr, bad))}" if bad else "must start with a letter or digit"
        raise KeyNameError(f"{what} {name!r} {why}; allowed: letters, digits, '_' and '-'")
    return name


def is_name(name: str) -> bool:
    """Whether ``name`` passes :func:`check_name` (a valid single key chunk)."""
    try:
        check_name(name)
    except KeyNameError:
        return False
    return True


def check_vehicle(name: str, *, wildcard: bool = False) -> str:
    """Like :func:`check_name`, also refusing the reserved vehicle names."""
    check_name(name, "vehicle name", wildcard=wildcard)
    if name in RESERVED_VEHICLES:
        raise KeyNameError(f"vehicle name {name!r} is reserved (reserved: {', '.join(sorted(RESERVED_VEHICLES))})")
    return name


def _space(space: str) -> str:
    if space not in SPACES:
        raise KeyNameError(f"unknown key space {space!r}; expected one of {', '.join(SPACES)}")
    return space


def vehicle_key(fleet: str, vehicle: str, topic: str, space: str = ROOT) -> str:
    """``helilab/<fleet>/<vehicle>/<topic>`` (under ``space``), topic one of :data:`VEHICLE_TOPICS`."""
    if topic not in VEHICLE_TOPICS:
        raise KeyNameError(f"unknown vehicle topic {topic!r}; expected one of {', '.join(VEHICLE_TOPICS)}")
    fleet = check_name(fleet, "fleet name", wildcard=True)
    return f"{_space(space)}/{fleet}/{check_vehicle(vehicle, wildcard=True)}/{topic}"


def fleet_key(fleet: str, topic: str, space: str = ROOT) -> str:
    """``helilab/<fleet>/<topic>`` (under ``space``), topic one of :data:`FLEET_TOPICS`."""
    if topic not in FLEET_TOPICS:
        raise KeyNameError(f"unknown fleet topic {topic!r}; expected one of {', '.join(FLEET_TOPICS)}")
    return f"{_space(space)}/{check_name(fleet, 'fleet name', wildcard=True)}/{topic}"


def rig_key(fleet: str, vehicle: str, space: str = ROOT) -> str:
    """``helilab/<fleet>/rigs/<vehicle>`` (under ``space``): the liveliness token of a rig."""
    fleet = check_name(fleet, "fleet name", wildcard=True)
    return f"{_space(space)}/{fleet}/{RIGS}/{check_vehicle(vehicle, wildcard=True)}"


def host_key(fleet: str, host: str, topic: str) -> str:
    """``helilab/<fleet>/@<host>/<topic>``: a host's bundles, topic one of :data:`HOST_TOPICS`."""
    if topic not in HOST_TOPICS:
        raise KeyNameError(f"unknown host topic {topic!r}; expected one of {', '.join(HOST_TOPICS)}")
    return f"{ROOT}/{check_name(fleet, 'fleet name')}/@{check_name(host, 'host name')}/{topic}"


def host_name(vehicles: list[str]) -> str:
    """The bundle name of a rig host serving ``vehicles``: its first vehicle's id (each vehicle has
    one rig, so it is unique in a fleet; ``helilab/<fleet>/@heli1/state`` reads "heli1's host")."""
    return check_vehicle(vehicles[0])


def _chunks(key: str, space: str) -> list[str]:
    """The chunks of ``key`` after ``space`` (none if it lies outside it)."""
    prefix = _space(space) + "/"
    return str(key)[len(prefix):].split("/") if str(key).startswith(prefix) else []


def parse_vehicle_key(key: str, space: str = ROOT) -> tuple[str, str, str]:
    """``(fleet, vehicle, topic)`` of a concrete vehicle key of ``space``."""
    parts = _chunks(key, space)
    if len(parts) != 3 or parts[2] not in VEHICLE_TOPICS:
        raise KeyNameError(f"{key!r} is not a {space}/<fleet>/<vehicle>/<topic> key")
    return check_name(parts[0], "fleet name"), check_vehicle(parts[1]), parts[2]


def parse_rig_key(key: str, space: str = ROOT) -> tuple[str, str]:
    """``(fleet, vehicle)`` of a concrete rig liveliness key of ``space``."""
    parts = _chunks(key, space)
    if len(parts) != 3 or parts[1] != RIGS:
        raise KeyNameError(f"{key!r} is not a {space}/<fleet>/rigs/<vehicle> key")
    return check_name(parts[0], "fleet name"), check_vehicle(parts[2])

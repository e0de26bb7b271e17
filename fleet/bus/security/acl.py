"""The router's access control: an ``acl`` section of a lab security file -> zenoh ACL rules.

zenoh 1.10 checks every message a router receives (ingress) and sends (egress) against
rules whose key expression *includes* the message's key, default deny, per subject (the
usrpwd user name and/or the client certificate's common name of the link). helilab
generates an allow list (a deny rule on ``helilab/*/*/cmd`` would not stop a put on
``helilab/**``, which zenoh delivers to every intersecting subscriber; an allow list does):

Publishing (ingress put/delete, reply and queryable declarations):

* controllers: ``helilab/<fleet>/*/cmd``, ``helilab/<fleet>/control``, ``helilab/<fleet>/abort``,
  ``helilab/<fleet>/ref`` and the ``config`` and ``gains`` queryables and replies (the run configurations; an agent's,
  on ``gains``, carries the gain), for the fleets of ``acl.fleets``;
* without ``acl.rigs``: everybody authenticated publishes the rigs' topics (:data:`OPEN_KEYS`);
  with it, a vehicle's ``state``, ``z``, ``truth``, ``event`` and ``meta`` belong to its rig
  identities, its ``status`` and ``log`` to them and the controllers (agents report there);
* monitors (``acl.readers.monitors``): ``helilab/<fleet>/abort`` and nothing else (a dashboard's
  emergency stop; the rigs obey an ABORT there and nothing else, see :mod:`fleet.bus.protocol`);
* everybody: keys deeper than the scheme, ``acl.open`` and the replay key space
  ``helilab/@replay/**`` (:data:`fleet.bus.keys.REPLAY`), which no rig, agent or supervisor reads.
  With ``acl.rigs``, an identity that is neither controller, rig nor monitor (e.g. the one a
  ``fleet replay`` runs under) can therefore publish nothing that a rig or an agent reads.

Reading (egress put/delete/reply), only with ``acl.rigs`` (without it any identity may be a
rig, so every one may read what a rig reads):

* controllers: everything;
* the rig identities of vehicle v: v's topics (its commands and its run configuration
  included, not its agent's ``gains``), the fleet's ``control``, ``abort`` and ``ref``, and ``state`` / ``z`` of the vehicles that
  ``acl.readers.needs`` lists for v (those its controller needs, when it runs there);
* monitors: every vehicle's ``state``, ``z``, ``truth``, ``cmd``, ``status``, ``log``, ``event``,
  ``meta`` and the fleet's ``control``, ``abort`` and ``ref``, never ``config`` or ``gains``; and the
  replay key space (controllers too; rigs never: they read nothing a replay sends);
* everybody: rig metadata and liveliness (``fleet rigs``), keys deeper than the scheme, ``acl.open``.

Host keys (``helilab/<fleet>/@<host>/state`` and ``.../cmd``, :mod:`fleet.bus.bundles`), only with
``acl.rigs``: a zenoh verbatim chunk that no wildcard rule covers, so each is named. The host is
a rig identity: it alone publishes ``@<identity>/state`` and receives ``@<identity>/cmd``; the
controllers publish every rig identity's ``cmd`` bundle and receive its ``state`` bundle. What a
bundle may carry (only vehicles that list that identity in ``acl.rigs``) is the receivers'
check, from the run configuration the supervisor validated against this section.

Subscribing itself (``declare_subscriber``), queries and liveliness are allowed to everybody:
what a subscriber may *receive* is filtered on egress, so a wildcard subscription gets the
samples its identity may read and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: zenoh ACL message types (zenoh 1.10); any other message type is denied (default deny).
ACL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
#: messages a router accepts (ingress) only on allow-listed keys: those that carry data to
#: subscribers or queriers, and queryable declarations (a *complete* queryable on
#: ``helilab/**`` would otherwise capture every query the supervisor should answer).
ALLOW_LISTED = ("put", "delete", "reply", "declare_queryable")
#: messages a router delivers (egress) only on the keys the receiving identity may read.
DATA = ("put", "delete", "reply")

#: controller-only put/delete keys, ``{fleet}`` replaced by each fleet of ``acl.fleets``.
PROTECTED_PUT = ("helilab/{fleet}/*/cmd", "helilab/{fleet}/control", "helilab/{fleet}/abort", "helilab/{fleet}/ref")
#: controller-only reply and queryable keys (queryables served by the supervisor).
PROTECTED_REPLY = ("helilab/{fleet}/*/config", "helilab/{fleet}/*/gains")
#: keys on which every authenticated session may put, delete, reply and declare queryables.
#: They do not intersect the protected keys; the last one covers keys deeper than the scheme.
OPEN_KEYS = ("helilab/*/*/state", "helilab/*/*/z", "helilab/*/*/truth", "helilab/*/*/status",
             "helilab/*/*/log", "helilab/*/*/event", "helilab/*/*/meta", "helilab/*/*/*/*/**")
DEEPER = "helilab/*/*/*/*/**"
#: the replay key space: its ``@replay`` chunk is verbatim, so no ``**`` rule covers it and it is named
REPLAYS = "helilab/@replay/**"
#: with ``acl.rigs``: what only the rig identities of ``{vehicle}`` may put/delete ...
RIG_PUT = ("helilab/{fleet}/{vehicle}/state", "helilab/{fleet}/{vehicle}/z", "helilab/{fleet}/{vehicle}/truth",
           "helilab/{fleet}/{vehicle}/event")
#: ... and reply on / declare queryables on (its metadata);
RIG_REPLY = ("helilab/{fleet}/{vehicle}/meta",)
#: ... and, with the controllers (agents report there too), put/delete on.
REPORT_PUT = ("helilab/{fleet}/{vehicle}/status", "helilab/{fleet}/{vehicle}/log")

#: reading with ``acl.rigs``: what every authenticated identity may receive ...
PUBLIC_READ = ("helilab/*/*/meta", "helilab/*/rigs/*", DEEPER)
#: ... what the rig identities of ``{vehicle}`` may receive ...
RIG_READ = tuple(f"helilab/{{fleet}}/{{vehicle}}/{t}" for t in ("state", "z", "truth", "cmd", "status", "log", "meta",
                                                                  "config")) \
    + ("helilab/{fleet}/control", "helilab/{fleet}/abort", "helilab/{fleet}/ref")
#: ... of each vehicle their controller needs (``acl.readers.needs``) ...
NEEDED_READ = ("helilab/{fleet}/{vehicle}/state", "helilab/{fleet}/{vehicle}/z")
#: ... and what monitors may receive (no ``config``: it carries the gains).
MONITOR_READ = tuple(f"helilab/{{fleet}}/*/{t}" for t in ("state", "z", "truth", "cmd", "status", "log", "event",
                                                             "meta")) \
    + ("helilab/{fleet}/control", "helilab/{fleet}/abort", "helilab/{fleet}/ref")
#: ... and publish: ABORT only, on its own key (the ACL cannot look into payloads)
MONITOR_PUT = ("helilab/{fleet}/abort",)
#: with ``acl.rigs``: the host keys of a rig identity (its name formatted in as ``{vehicle}``), published
#: by it (state) and the controllers (cmd)
HOST_STATE, HOST_CMD = ("helilab/{fleet}/@{vehicle}/state",), ("helilab/{fleet}/@{vehicle}/cmd",)


@dataclass(frozen=True)
class Acl:
    """Who may do what on the bus (see the module docstring).

    ``controllers`` command ``fleets``; ``open``: extra keys everybody may publish on;
    ``rigs``: vehicle id -> the identities that alone may speak for that vehicle's rig (when
    given, a vehicle not listed has no rig that may publish, and reading is restricted);
    ``monitors``: identities that read everything but the run configurations and may publish
    ``abort``; ``needs``: vehicle id -> the vehicles whose state its rig identities may read.
    """

    controllers: tuple[str, ...]
    fleets: tuple[str, ...] = ("*",)
    open: tuple[str, ...] = ()
    rigs: tuple[tuple[str, tuple[str, ...]], ...] = ()
    monitors: tuple[str, ...] = ()
    needs: tuple[tuple[str, tuple[str, ...]], ...] = ()


def rig_vehicles(acl: Acl) -> dict[str, set[str]]:
    """Rig identity -> the vehicles that list it in ``acl.rigs`` (those it may speak for)."""
    out: dict[str, set[str]] = {}
    for vehicle, names in acl.rigs:
        for name in names:
            out.setdefault(name, set()).add(vehicle)
    return out


def host_identities(acl: Acl) -> list[str]:
    """The rig identities that may send host bundles: every one in ``acl.rigs`` whose name is a key
    chunk (:func:`fleet.bus.keys.check_name`), sorted."""
    from ..keys import is_name

    return sorted(name for name in rig_vehicles(acl) if is_name(name))


def access_control(acl: Acl, by_user: bool, by_cert: bool) -> dict[str, Any]:
    """The zenoh ``access_control`` section for ``acl``; subjects match usrpwd user names
    (``by_user``) and/or certificate common names (``by_cert``; with both, both must match)."""
    keyed = lambda keys, vehicle="*": [k.format(fleet=f, vehicle=vehicle) for f in acl.fleets  # noqa: E731
                                       for k in keys]
    others = [m for m in ACL_MESSAGES if m not in ALLOW_LISTED]
    put, reply = ["put", "delete"], ["reply", "declare_queryable"]
    restricted = bool(acl.rigs)  # rigs listed: their keys are theirs, and reading is restricted
    open_keys = [DEEPER] if restricted else list(OPEN_KEYS)
    hosts = host_identities(acl) if restricted else []
    host_keys = [k for h in hosts for k in keyed(HOST_STATE + HOST_CMD, h)]  # "**" does not cover them
    rules: list[dict[str, Any]] = [
        {"id": "declare_and_query", "messages": others, "flows": ["ingress", "egress"],
         "permission": "allow", "key_exprs": ["**", REPLAYS] + host_keys},
        {"id": "announce", "messages": ["declare_queryable"], "flows": ["egress"], "permission": "allow",
         "key_exprs": ["**", REPLAYS]},
        {"id": "deliver", "messages": list(DATA), "flows": ["egress"], "permission": "allow",
         "key_exprs": list(PUBLIC_READ) + list(acl.open) if restricted else ["**", REPLAYS]},
        {"id": "publish_open", "messages": list(ALLOW_LISTED), "flows": ["ingress"],
         "permission": "allow", "key_exprs": open_keys + list(acl.open) + [REPLAYS]},
        {"id": "command", "messages": put, "flows": ["ingress"], "permission": "allow",
         "key_exprs": keyed(PROTECTED_PUT) + (keyed(REPORT_PUT) if restricted else [])},
        {"id": "configure", "messages": reply, "flows": ["ingress"],
         "permission": "allow", "key_exprs": keyed(PROTECTED_REPLY)},
    ]
    subject_of: dict[str, str] = {}  # identity name -> subject id

    def subject(name: str) -> str:
        if name not in subject_of:
            subject_of[name] = f"identity{len(subject_of)}"
        return subject_of[name]

    controller_rules = ["command", "configure"]
    if restricted:
        rules.append({"id": "read_all", "messages": list(DATA), "flows": ["egress"], "permission": "allow",
                      "key_exprs": ["**", REPLAYS] + [k for h in hosts for k in keyed(HOST_STATE, h)]})
        controller_rules.append("read_all")
        if hosts:
            rules.append({"id": "command_hosts", "messages": put, "flows": ["ingress"], "permission": "allow",
                          "key_exprs": [k for h in hosts for k in keyed(HOST_CMD, h)]})
            controller_rules.append("command_hosts")
    policies = [{"id": "everybody", "rules": ["declare_and_query", "announce", "deliver", "publish_open"],
                 "subjects": ["authenticated"]},
                {"id": "controllers", "rules": controller_rules,
                 "subjects": [subject(name) for name in acl.controllers]}]
    needs = dict(acl.needs)
    for i, (vehicle, names) in enumerate(acl.rigs):
        reads = keyed(RIG_READ, vehicle) + [k for w in needs.get(vehicle, ()) for k in keyed(NEEDED_READ, w)]
        rules += [{"id": f"rig{i}_publish", "messages": put, "flows": ["ingress"], "permission": "allow",
                   "key_exprs": keyed(RIG_PUT + REPORT_PUT, vehicle)},
                  {"id": f"rig{i}_meta", "messages": reply, "flows": ["ingress"], "permission": "allow",
                   "key_exprs": keyed(RIG_REPLY, vehicle)},
                  {"id": f"rig{i}_read", "messages": list(DATA), "flows": ["egress"], "permission": "allow",
                   "key_exprs": reads}]
        policies.append({"id": f"rig{i}", "rules": [f"rig{i}_publish", f"rig{i}_meta", f"rig{i}_read"],
                         "subjects": [subject(name) for name in names]})
    for j, name in enumerate(hosts):  # a rig identity's own host keys
        rules += [{"id": f"host{j}_publish", "messages": put, "flows": ["ingress"], "permission": "allow",
                   "key_exprs": keyed(HOST_STATE, name)},
                  {"id": f"host{j}_read", "messages": list(DATA), "flows": ["egress"], "permission": "allow",
                   "key_exprs": keyed(HOST_CMD, name)}]
        policies.append({"id": f"host{j}", "rules": [f"host{j}_publish", f"host{j}_read"],
                         "subjects": [subject(name)]})
    if acl.monitors:
        rules += [{"id": "monitor_read", "messages": list(DATA), "flows": ["egress"], "permission": "allow",
                   "key_exprs": keyed(MONITOR_READ) + [REPLAYS]},
                  {"id": "monitor_abort", "messages": put, "flows": ["ingress"], "permission": "allow",
                   "key_exprs": keyed(MONITOR_PUT)}]
        policies.append({"id": "monitors", "rules": ["monitor_read", "monitor_abort"],
                         "subjects": [subject(name) for name in acl.monitors]})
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

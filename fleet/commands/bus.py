"""Bus subcommands: ``fleet router``, ``fleet rig``, ``fleet rigs``, ``fleet agent``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import vehicles

from ..config.errors import UsageError, UserError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a Zenoh router for rigs and controllers on different hosts",
                       description="Run Zenoh's own router mode in this process until Ctrl-C. Rigs, agents and "
                       "'fleet run --backend bus' join it with --connect (client mode).")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT})")
    p.add_argument("--config", metavar="FILE", help="zenoh JSON5 configuration file")
    add_security(p)
    add_lowlatency(p)
    p.set_defaults(handler=router)

    p = sub.add_parser("rig", help="run the rigs of one computer: one or several vehicles' plants on the bus",
                       description="Join the bus as the rig of one vehicle (--id once) or as a rig host of several "
                       "(--id repeated, or --host FILE), announce each vehicle (liveliness token and metadata) and "
                       "serve runs: arm for an experiment whose vehicles match these rigs' types and parameters, "
                       "tick every plant in one loop, publish measurements, apply commands. --vehicle, --params, "
                       "--driver and --rig-config are given once (for every --id) or once per --id, in order.")
    p.add_argument("action", nargs="?", choices=["check"],
                   help="check: the bring-up of a real rig before its first flight (with --vehicle and --rig-config: "
                        "live angles, encoder signs and counts per revolution by hand, the resting angle, an optional "
                        "motor pulse; corrects the rig configuration; docs/drivers.md)")
    p.add_argument("--pulse", type=float, default=0.0, metavar="VOLTS",
                   help="check: pulse each motor at VOLTS at the DAC (after you confirm); default: no pulse")
    p.add_argument("--id", action="append", metavar="ID",
                   help="vehicle id in the experiment's fleet (e.g. heli2); repeat for a rig host")
    p.add_argument("--host", metavar="FILE", type=Path,
                   help="rig-host file listing the vehicles with their type, parameters, driver and rig configuration "
                        "(instead of --id ...; see fleet.bus.righost)")
    p.add_argument("--vehicle", action="append", metavar="TYPE",
                   help=f"vehicle type: {', '.join(vehicles.type_names())}")
    p.add_argument("--params", action="append", metavar="FILE_OR_SET",
                   help="parameter set of the rig (shipped name or YAML file; default: the type's default set)")
    p.add_argument("--driver", action="append", metavar="NAME",
                   help="plant driver, by its name in the driver registry (default: the simulated truth plant; "
                        "built-in and plug-in drivers: docs/drivers.md)")
    p.add_argument("--rig-config", action="append", metavar="FILE",
                   help="rig configuration: safety settings, and the board (channels, gains) for real drivers")
    p.add_argument("--connect-timeout", type=float, default=math.inf, metavar="SECONDS",
                   help="give up when no router let this rig in within SECONDS (default: keep trying; it says so "
                        "after 3 s)")
    add_node_options(p, fleet_required=False)  # (not for check)
    p.set_defaults(handler=rig)

    p = sub.add_parser("agent", help="run the controllers of one, several or all vehicles on the bus",
                       description="Join the bus as the controller of one vehicle (--id once), or as a controller "
                       "host of several (--id repeated) or of every vehicle of the experiment armed (--all): one "
                       "control step per tick for all of them, one command per vehicle on its own key. The gain "
                       "and the experiment come from the supervisor when the run is armed.")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--id", action="append", metavar="ID", help="vehicle id in the experiment's fleet (repeatable)")
    who.add_argument("--all", action="store_true", help="every vehicle of the experiment")
    add_node_options(p)
    p.set_defaults(handler=agent)

    p = sub.add_parser("rigs", help="list the live rigs on the bus and their metadata",
                       description="Ask the bus which rigs are alive (their liveliness tokens) and print each one's "
                       "metadata: fleet, vehicle id, vehicle type, driver, control rate and helilab version.")
    add_connect(p)
    p.add_argument("--fleet", default="*", help="only this fleet")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_security(p)
    add_lowlatency(p)
    p.set_defaults(handler=rigs)


def add_node_options(p: argparse.ArgumentParser, fleet_required: bool = True) -> None:
    """The options a rig and an agent share: fleet, router, one run or many, security, transport."""
    p.add_argument("--fleet", required=fleet_required, help="fleet name on the bus (the experiment's name)")
    add_connect(p)
    p.add_argument("--once", action="store_true", help="exit after one run")
    add_security(p)
    add_lowlatency(p)
    p.add_argument("--direct", action="store_true",
                   help="join as a zenoh peer on loopback that links directly to the other peers the router tells it "
                        "about (samples between two such hosts skip the router hop); needs a router with gossip (the "
                        "one fleet run hosts; not 'fleet router') and a bus without access control, since those links "
                        "bypass the router's ACL; a controller host arms only once it reaches its rigs")


def add_connect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"router endpoint (repeatable; default {DEFAULT_ENDPOINT})")


def add_security(p: argparse.ArgumentParser) -> None:
    p.add_argument("--security", metavar="FILE", type=Path,
                   help="lab security file: credentials, TLS certificates, access control (docs/security.md)")


def add_lowlatency(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-lowlatency", dest="lowlatency", action="store_false",
                   help="zenoh's default transport instead of its lowlatency one (a link uses lowlatency only "
                        "when both of its ends ask for it, so mixed buses work either way)")


def security_of(args: argparse.Namespace):
    from ..bus.security import load_security

    return load_security(args.security) if args.security else None


def router(args: argparse.Namespace) -> int:
    from ..bus.security import secure_endpoints
    from ..bus.session import run_router

    listen, security = args.listen or [DEFAULT_ENDPOINT], security_of(args)
    # tls/... when the security file turns TLS on (once run_router has checked the endpoints)
    run_router(listen, args.config, security=security, lowlatency=args.lowlatency,
               on_ready=lambda s: print(f"fleet router: listening on {', '.join(secure_endpoints(listen, security))}",
                                        flush=True))
    return 0


def rig(args: argparse.Namespace) -> int:
    if args.action == "check":
        return rig_check(args)
    from ..bus.rig import RigProcess

    if not args.fleet:
        raise UsageError("fleet rig: --fleet FLEET is required (the experiment's name)")

    specs = rig_specs(args)
    drivers = sorted({s.driver for s in specs})
    print(f"fleet rig: {', '.join(f'{s.vehicle} ({s.vehicle_type})' for s in specs)}, driver {'/'.join(drivers)}, "
          f"on fleet {args.fleet}", flush=True)
    node = RigProcess(args.fleet, specs, args.connect or [DEFAULT_ENDPOINT], security=security_of(args),
                      lowlatency=args.lowlatency, connect_timeout=args.connect_timeout,
                      console=lambda text: print(f"fleet rig: {text}", flush=True), direct=args.direct)
    node.install_signal_handlers()
    try:
        return node.serve(once=args.once)
    finally:
        node.close()


def rig_check(args: argparse.Namespace) -> int:
    """``fleet rig check --vehicle TYPE --rig-config FILE [--pulse VOLTS]``: the bring-up, on the console."""
    from ..bus.drivers.rigcheck import rig_check as bring_up

    if not args.rig_config or len(args.rig_config) != 1 or not args.vehicle or len(args.vehicle) != 1:
        raise UsageError("fleet rig check needs one --vehicle TYPE and one --rig-config FILE")
    vtype = vehicles.get_type(args.vehicle[0])
    if not 0.0 <= args.pulse <= 2.0:
        raise UsageError(f"--pulse {args.pulse:g}: a bring-up pulse is between 0 and 2 V at the DAC")

    def ask(prompt: str) -> str:
        print(f"fleet rig check: {prompt} ", end="", flush=True)
        line = sys.stdin.readline()
        if not line:
            raise UsageError("fleet rig check: the console closed before the bring-up ended")
        return line

    bring_up(args.rig_config[0], vtype, ask, lambda text: print(f"fleet rig check: {text}", flush=True),
             pulse=args.pulse)  # a DriverError (what to fix) is the user's: one line
    return 0


def per_id(args: argparse.Namespace, option: str, ids: list[str], default=None) -> list:
    """The values of a repeatable option given once (for every id) or once per id, in order."""
    values = getattr(args, option.replace("-", "_")) or []
    if not values:
        return [default] * len(ids)
    if len(values) == 1:
        return values * len(ids)
    if len(values) != len(ids):
        raise UsageError(f"--{option} given {len(values)} times for {len(ids)} --id ({', '.join(ids)}): give it once "
                         "for every vehicle or once per --id, in the order of the --id options")
    return values


def rig_specs(args: argparse.Namespace) -> list:
    """The vehicles of ``fleet rig`` (``--id`` options or ``--host FILE``), each checked before the
    process joins the bus; errors name the vehicle (and the file and YAML path)."""
    from ..bus.drivers.registry import SIMULATION
    from ..bus.keys import check_vehicle
    from ..bus.righost import load_rig_host
    from ..bus.rig import RigSpec
    from ..experiment import load_param_set

    if args.host is not None:
        if args.id or args.vehicle or args.params or args.driver or args.rig_config:
            raise UsageError("--host FILE lists the vehicles with their type, parameters, driver and rig "
                             "configuration: give none of --id, --vehicle, --params, --driver, --rig-config with it")
        rows = [(r.id, r.vehicle, r.params, r.driver, r.rig_config) for r in load_rig_host(args.host)]
    elif not args.id:
        raise UsageError("give the vehicles: --id ID (repeatable) with --vehicle TYPE, or --host FILE")
    else:
        ids = args.id
        if not args.vehicle:
            raise UsageError("--vehicle TYPE is required with --id")
        if len(set(ids)) != len(ids):
            raise UsageError(f"--id: each vehicle at most once (got {', '.join(ids)})")
        rows = list(zip(ids, per_id(args, "vehicle", ids), per_id(args, "params", ids),
                        per_id(args, "driver", ids, SIMULATION), per_id(args, "rig-config", ids)))
    specs = []
    for vid, type_name, param_set, driver, rig_config in rows:
        check_vehicle(vid)
        try:
            vtype = vehicles.get_type(type_name)
            params = vehicles.instance_params(vtype, [load_param_set(param_set or vtype.default_param_set, vtype)],
                                              None, ["--params"]).row(0)  # a file: the bounded YAML reader
            check_rig_config(driver, rig_config, vtype)
        except UserError as exc:
            raise UsageError(f"rig {vid}: {exc}") from None
        specs.append(RigSpec(vid, vtype.name, params, driver, rig_config))
    return specs


def check_rig_config(driver: str, rig_config: str | None, vtype) -> None:
    """Everything a rig will need is checked before it announces itself: its safety settings (merged
    onto the type's defaults) and its driver's configuration (a real driver's hardware keys and SDK)."""
    from ..bus.drivers.registry import get_driver
    from ..bus.safety import SafetyConfig

    SafetyConfig.for_vehicle(vtype.name, rig_config)
    get_driver(driver).check_config(rig_config, vtype)  # a DriverError: the user's (rig_specs names the rig)


def agent(args: argparse.Namespace) -> int:
    from ..bus.agent import ControllerHost
    from ..bus.keys import check_vehicle

    ids = [] if args.all else [check_vehicle(i) for i in args.id]
    if len(set(ids)) != len(ids):
        raise UsageError(f"--id: each vehicle at most once (got {', '.join(ids)})")
    node = ControllerHost(args.fleet, ids, args.connect or [DEFAULT_ENDPOINT], security=security_of(args),
                          lowlatency=args.lowlatency, direct=args.direct)
    node.install_signal_handlers()
    print(f"fleet agent: {', '.join(ids) if ids else 'every vehicle'} on fleet {args.fleet}, waiting to be armed",
          flush=True)
    try:
        return node.serve(once=args.once)
    finally:
        node.close()


def rigs(args: argparse.Namespace) -> int:
    from ..bus.presence import list_rigs
    from ..bus.session import open_client

    # one try: no router there is a one-line error naming the endpoint and why (fleet.bus.refusal)
    with open_client(args.connect or [DEFAULT_ENDPOINT], timeout=0.0, security=security_of(args),
                     lowlatency=args.lowlatency) as session:
        found = list_rigs(session, args.fleet, timeout=args.timeout)
    if args.json:
        print(json.dumps([{"fleet": r.fleet, "id": r.vehicle, "meta": r.meta} for r in found], indent=2))
        return 0
    if not found:
        print("no live rigs", file=sys.stderr)
        return 1
    print(f"{'fleet':<24}{'id':<12}{'type':<14}{'driver':<9}{'rate Hz':>8}  {'host':<14}software")
    for r in found:
        meta = r.meta or {}
        sw = meta.get("software", {})
        host = meta.get("host") or "-"  # the rig host it flies in (fleet.bus.bundles); "-": a rig on its own
        print(f"{r.fleet:<24}{r.vehicle:<12}{meta.get('type', '?'):<14}{meta.get('driver', '?'):<9}"
              f"{meta.get('rate_hz', 0):>8g}  {str(host):<14}helilab {sw.get('helilab', '?')}")
    return 0

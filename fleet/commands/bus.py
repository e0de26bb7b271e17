"""Bus subcommands: ``fleet router``, ``fleet rig``, ``fleet rigs``, ``fleet agent``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import vehicles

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

    p = sub.add_parser("rig", help="run a rig: one vehicle's plant on the bus, waiting to be armed",
                       description="Join the bus as the rig of one vehicle, announce it (liveliness token and "
                       "metadata) and serve runs: arm for an experiment whose vehicle matches this rig's type and "
                       "parameters, tick the plant, publish measurements, apply commands.")
    p.add_argument("--vehicle", required=True, help=f"vehicle type: {', '.join(vehicles.type_names())}")
    p.add_argument("--id", required=True, help="vehicle id in the experiment's fleet (e.g. heli2)")
    p.add_argument("--params", metavar="FILE_OR_SET", help="parameter set of this rig (shipped name or YAML file)")
    p.add_argument("--driver", choices=["sim", "quanser"], default="sim", help="plant driver (default sim)")
    p.add_argument("--rig-config", metavar="FILE", help="hardware configuration (channels, gains) for real drivers")
    p.add_argument("--connect-timeout", type=float, default=math.inf, metavar="SECONDS",
                   help="give up when no router let this rig in within SECONDS (default: keep trying; it says so "
                        "after 3 s)")
    add_node_options(p)
    p.set_defaults(handler=rig)

    p = sub.add_parser("agent", help="run the controller of one vehicle on the bus",
                       description="Join the bus as the agent (controller) of one vehicle; the gain and the "
                       "experiment come from the supervisor when the run is armed.")
    p.add_argument("--id", required=True, help="vehicle id in the experiment's fleet")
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


def add_node_options(p: argparse.ArgumentParser) -> None:
    """The options a rig and an agent share: fleet, router, one run or many, security, transport."""
    p.add_argument("--fleet", required=True, help="fleet name on the bus (the experiment's name)")
    add_connect(p)
    p.add_argument("--once", action="store_true", help="exit after one run")
    add_security(p)
    add_lowlatency(p)


def add_connect(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"router endpoint (repeatable; default {DEFAULT_ENDPOINT})")


def add_security(p: argparse.ArgumentParser) -> None:
    p.add_argument("--security", metavar="FILE", type=Path,
                   help="lab security file: credentials, TLS certificates, access control (README, 'Security')")


def add_lowlatency(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-lowlatency", dest="lowlatency", action="store_false",
                   help="zenoh's default transport instead of its lowlatency one (a link uses lowlatency only "
                        "when both of its ends ask for it, so mixed buses work either way)")


def security_of(args: argparse.Namespace):
    from ..bus.security import load_security

    return load_security(args.security) if args.security else None


def router(args: argparse.Namespace) -> int:
    from ..bus.session import run_router

    listen = args.listen or [DEFAULT_ENDPOINT]
    run_router(listen, args.config, security=security_of(args), lowlatency=args.lowlatency,
               on_ready=lambda s: print(f"fleet router: listening on {', '.join(listen)}", flush=True))
    return 0


def rig(args: argparse.Namespace) -> int:
    from ..bus.rig import RigProcess

    vtype = vehicles.get_type(args.vehicle)
    if args.driver not in vtype.drivers:
        raise ValueError(f"--driver {args.driver}: cannot fly a {vtype.name} (its drivers: {', '.join(vtype.drivers)})")
    params = vehicles.instance_params(vtype, [vehicles.load_param_set(args.params or vtype.default_param_set, vtype)],
                                      None, ["--params"]).row(0)
    check_rig_config(args, vtype)
    print(f"fleet rig: {args.id} ({vtype.name}, driver {args.driver}) on fleet {args.fleet}", flush=True)
    node = RigProcess(args.fleet, args.id, vtype.name, params, args.driver, args.connect or [DEFAULT_ENDPOINT],
                      args.rig_config, security=security_of(args), lowlatency=args.lowlatency,
                      connect_timeout=args.connect_timeout, console=lambda text: print(f"fleet rig: {text}", flush=True))
    node.install_signal_handlers()
    try:
        return node.serve(once=args.once)
    finally:
        node.close()


def check_rig_config(args: argparse.Namespace, vtype) -> None:
    """Everything a rig will need is checked before it announces itself: its safety settings (merged
    onto the type's defaults) and, for a real driver, its hardware configuration and SDK."""
    from ..bus.drivers import DriverError, QuanserConfig, QuanserDriver
    from ..bus.safety import SafetyConfig

    SafetyConfig.for_vehicle(vtype.name, args.rig_config)
    if args.driver == "quanser":
        if args.rig_config is None:
            raise ValueError("--driver quanser needs --rig-config FILE (encoder and DAC channels, gains; README "
                             "'The bus')")
        try:
            QuanserConfig.load(args.rig_config, 1.0)
            QuanserDriver.check_sdk()
        except DriverError as exc:
            raise ValueError(str(exc)) from None


def agent(args: argparse.Namespace) -> int:
    from ..bus.agent import AgentProcess

    node = AgentProcess(args.fleet, args.id, args.connect or [DEFAULT_ENDPOINT], security=security_of(args),
                        lowlatency=args.lowlatency)
    node.install_signal_handlers()
    print(f"fleet agent: {args.id} on fleet {args.fleet}, waiting to be armed", flush=True)
    try:
        return node.serve(once=args.once)
    finally:
        node.close()


def rigs(args: argparse.Namespace) -> int:
    from ..bus.presence import list_rigs
    from ..bus.session import open_session

    with open_session(connect=args.connect or [DEFAULT_ENDPOINT], mode="client", security=security_of(args),
                      lowlatency=args.lowlatency) as session:
        found = list_rigs(session, args.fleet, timeout=args.timeout)
    if args.json:
        print(json.dumps([{"fleet": r.fleet, "id": r.vehicle, "meta": r.meta} for r in found], indent=2))
        return 0
    if not found:
        print("no live rigs", file=sys.stderr)
        return 1
    print(f"{'fleet':<24}{'id':<12}{'type':<14}{'driver':<9}{'rate Hz':>8}  software")
    for r in found:
        meta = r.meta or {}
        sw = meta.get("software", {})
        print(f"{r.fleet:<24}{r.vehicle:<12}{meta.get('type', '?'):<14}{meta.get('driver', '?'):<9}"
              f"{meta.get('rate_hz', 0):>8g}  helilab {sw.get('helilab', '?')}")
    return 0

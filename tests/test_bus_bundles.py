"""Bundles: one sample per host and tick on a host key (fleet.bus.bundles), taken whole or not
at all, carrying only the vehicles the supervisor listed for that host. The forgery test runs a
controller host's own code on a real loopback router (no security: the receiver's check is
all that stands between a host and another host's vehicles)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from fleet import wire
from fleet.bus.agent import ControllerHost
from fleet.bus.bundles import bundle_host, host_bundles
from fleet.bus.keys import KeyNameError, host_key
from fleet.bus.origin import FOREIGN_KEY, HEADER_CRC, HEADER_INDEX, BundleOrigins
from fleet.bus.presence import RigInfo
from fleet.bus.security import Security
from fleet.bus.security.acl import Acl
from fleet.bus.security.file import Identity
from fleet.bus.security.redact import Secret
from fleet.bus.session import free_tcp_port, open_client, open_session, tcp_endpoint
from fleet.experiment import load_experiment
from fleet.output import resolved_document
from fleet.pipeline import gains, prepare
from waits import wait_subscribed, wait_until

ROOT = Path(__file__).resolve().parents[1]
IDS = ["heli1", "heli2", "heli3"]


def message(vehicle: int, vid: str, n: int = 6, tick: int = 0, kind=wire.Kind.STATE) -> bytes:
    return wire.encode(wire.Message(kind, np.linspace(0, 1, n), vehicle=vehicle,
                                    vehicle_hash=wire.vehicle_hash(vid), seq=tick + 1, tick=tick))


def test_a_bundle_is_its_messages_back_to_back():
    msgs = wire.decode_bundle(message(0, "heli1") + message(2, "heli3", n=9))
    assert [(m.vehicle, m.payload.size) for m in msgs] == [(0, 6), (2, 9)]


@pytest.mark.parametrize("buf, reason", [
    (b"", "truncated"),
    (message(0, "heli1") + message(1, "heli2")[:-1], "truncated"),  # the last message cut short
    (message(0, "heli1") + b"\x00" * 7, "truncated"),  # trailing bytes that are no header
    (message(0, "heli1") + b"XXXX" + message(1, "heli2")[4:], "magic"),
    (message(0, "heli1") + message(1, "heli2").replace(b"\x00\x00\x00\x00\x00\x00\xf0?", b"\x00\x00\x00\x00\x00\x00\xf0\x7f"),
     "nonfinite"),  # 1.0 -> inf in the second message
    (message(0, "heli1") * (wire.MAX_BUNDLE + 1), "oversized"),
    (message(0, "heli1") + message(1, "heli2") + message(0, "heli1", tick=1), "duplicate"),  # one vehicle twice
])
def test_a_bundle_with_any_bad_part_is_refused_whole(buf, reason):
    with pytest.raises(wire.WireError) as err:
        wire.decode_bundle(buf)
    assert err.value.reason == reason
    drops = wire.DropCounter("t")
    assert drops.decode_bundle(buf) == [] and drops.counts == {reason: 1}


def test_a_bundle_longer_than_its_host_may_send_is_refused_before_it_is_decoded():
    three = message(0, "heli1") + message(1, "heli2") + message(2, "heli3")
    assert len(wire.decode_bundle(three, max_messages=3)) == 3
    with pytest.raises(wire.WireError, match="oversized"):
        wire.decode_bundle(three, max_messages=2)


def test_bundle_origins_accept_only_the_vehicles_listed_for_the_host():
    origins = BundleOrigins("lab", IDS, {"heli1": ["heli1", "heli2"]}, "state")
    key = host_key("lab", "heli1", "state")
    ok = wire.decode(message(1, "heli2"))
    assert origins.check(key, ok) is None
    assert origins.check(key, wire.decode(message(2, "heli3")))[0] == HEADER_INDEX  # not that host's vehicle
    assert origins.check(key, wire.decode(message(1, "heli3")))[0] == HEADER_CRC  # heli2's index, heli3's CRC
    assert origins.check(host_key("lab", "heli3", "state"), ok)[0] == FOREIGN_KEY  # no such host in the run
    assert origins.check("helilab/lab/heli2/state", ok)[0] == FOREIGN_KEY


def test_host_keys_are_verbatim_chunks_no_wildcard_reaches():
    key = zenoh.KeyExpr(host_key("lab", "heli1", "state"))
    assert str(key) == "helilab/lab/@heli1/state"
    for pattern in ("helilab/**", "helilab/lab/*/state", "helilab/*/*/*/*/**", "**"):
        assert not zenoh.KeyExpr(pattern).intersects(key), pattern
    with pytest.raises(KeyNameError):
        host_key("lab", "heli*", "state")
    with pytest.raises(KeyNameError):
        host_key("lab", "heli1", "truth")


def test_the_supervisor_bundles_hosts_of_two_or_more_and_on_a_secured_bus_only_what_the_acl_allows():
    def info(vid, host):
        return RigInfo("lab", vid, {"id": vid, "host": host})
    rigs = {"heli1": info("heli1", "hostA"), "heli2": info("heli2", "hostA"), "heli3": info("heli3", None),
            "heli4": info("heli4", "bad/name"), "heli5": info("heli5", "heli5"), "heli6": RigInfo("lab", "heli6", None),
            "heli7": info("heli7", "hostB"), "heli8": info("heli8", "hostB")}
    ids = list(rigs)
    assert host_bundles(rigs, ids, None) == {"hostA": ["heli1", "heli2"], "hostB": ["heli7", "heli8"]}
    secured = lambda **acl: Security(Path("lab.yaml"), acl=Acl(controllers=("ctl",), **acl))  # noqa: E731
    assert host_bundles(rigs, ids, Security(Path("client.yaml"))) == {}  # the supervisor cannot see the ACL
    assert host_bundles(rigs, ids, secured()) == {}  # acl without rigs: no identity is a host
    rig_ids = (("heli1", ("hostA",)), ("heli2", ("hostA",)), ("heli7", ("hostB",)), ("heli8", ("other",)))
    # hostB may not speak for heli8: no bundle for it (its vehicles keep their own keys)
    assert host_bundles(rigs, ids, secured(rigs=rig_ids)) == {"hostA": ["heli1", "heli2"]}
    # a rig identity that reads heli2 for a controller of its own reads heli2's own key: no bundle with heli2
    assert host_bundles(rigs, ids, secured(rigs=rig_ids, needs=(("heli3", ("heli2",)),))) == {}


def test_a_rig_host_bundles_under_its_first_vehicle_or_its_usrpwd_identity():
    assert bundle_host(["heli2", "heli1"], None) == "heli2"
    assert bundle_host(["heli1", "heli2"], Security(Path("tls.yaml"))) is None  # a certificate only: unnamed
    ident = lambda user: Security(Path("id.yaml"), identity=Identity(user, Path("pw"), Secret("x")))  # noqa: E731
    assert bundle_host(["heli1", "heli2"], ident("lab-pc-1")) == "lab-pc-1"
    assert bundle_host(["heli1", "heli2"], ident("lab.pc")) is None  # not a key chunk


@pytest.fixture
def router():
    port = free_tcp_port()
    session = open_session(listen=[tcp_endpoint(port)], mode="router")
    try:
        yield tcp_endpoint(port)
    finally:
        session.close()


@pytest.mark.bus
def test_a_host_cannot_speak_for_a_vehicle_outside_its_bundle(tmp_path, router):
    """heli2's controller takes heli1's state from host heli1's bundle; the same host slipping
    heli2's state into its bundle is dropped and counted, and heli2's own key still counts."""
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc.update(name="bundles", design={**doc["design"], "strategies": ["serial"]},
               run={"duration": 0.1, "control_rate": 100})
    (tmp_path / "bundles.yaml").write_text(yaml.safe_dump(doc))
    exp = load_experiment(tmp_path / "bundles.yaml")
    prep = prepare(exp)
    node = ControllerHost(exp.name, ["heli2"], [router], connect_timeout=10)
    publisher = open_client([router], timeout=10)
    subs = []
    try:
        node.setup({"run": 1, "mode": "lockstep", "strategy": "serial", "experiment": resolved_document(exp),
                    "vehicle": 1, "host_tuning": False, "K": gains(exp, prep, "serial")[0].tolist(),
                    "bundles": {"heli1": ["heli1"]}})
        assert node.needed == {0, 1}
        subs = node.subscribe()
        wait_subscribed(publisher, host_key(exp.name, "heli1", "state"), f"helilab/{exp.name}/heli2/state")
        x0 = [m.x0 for m in prep.models]
        state = lambda i, vid: wire.encode(wire.Message(wire.Kind.STATE, x0[i], vehicle=i,  # noqa: E731
                                                        vehicle_hash=wire.vehicle_hash(vid), seq=1, tick=0))
        publisher.put(host_key(exp.name, "heli1", "state"), state(0, "heli1") + state(1, "heli2"))
        wait_until(lambda: node.drops.total >= 1, 5, "heli2's state in heli1's bundle dropped", 0.02)
        assert node.drops.counts == {HEADER_INDEX: 1} and node.k == 0  # heli1's state taken, heli2's not
        assert set(node.pending[0]) == {0}
        publisher.put(f"helilab/{exp.name}/heli2/state", state(1, "heli2"))
        wait_until(lambda: node.k >= 1, 5, "the agent stepping on heli2's own state", 0.02,
                   lambda: f"counts {node.drops.counts}")
        assert node.k == 1, node.drops.counts
    finally:
        for sub in subs:
            sub.undeclare()
        node.close_run()
        node.close()
        publisher.close()

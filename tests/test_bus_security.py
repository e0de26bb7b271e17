"""Bus security on loopback: usrpwd authentication, mutual TLS, the router's access control.

Every session listens/connects on 127.0.0.1 (TLS clients connect to ``tls/localhost:PORT``
or ``tls/127.0.0.1:PORT``, both in the test router certificate's SAN) with scouting off; the
router runs in this process, the log check in a child process ended by its PID. Certificates
are throwaway ones made by ``tests/certs.py`` (importable as ``certs``: pytest puts tests/ on
sys.path, as for ``netns``).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml
import zenoh
from certs import make_pki
from waits import send_until_marked, wait_declared, wait_subscribed, wait_until

from fleet.bus.presence import announce_rig, list_rigs
from fleet.bus.protocol import ProtocolError, config_parts, fetch_config
from fleet.bus.security import (
    OPEN_KEYS,
    PROTECTED_PUT,
    PROTECTED_REPLY,
    Secret,
    Security,
    SecurityConfigError,
    endpoint_scheme,
    load_security,
    redact,
    safe_rust_log,
    secure_endpoint,
    secure_endpoints,
)
from fleet.bus.session import free_tcp_port, open_session


pytestmark = pytest.mark.bus

PASSWORDS = {"controller": "c0ntroller-Pw-91", "intruder": "intrud3r-Pw-27", "rig": "r1g-Pw-55",
             "dashboard": "d4shboard-Pw-13"}
SECRETS = tuple(PASSWORDS.values())
CMD, CONTROL, STATE = "helilab/lab/heli1/cmd", "helilab/lab/control", "helilab/lab/heli1/state"
ABORT = "helilab/lab/abort"


# ----------------------------------------------------------------------------- helpers

@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    """A lab folder: certs/ (CA 'ca' and a foreign CA 'other'), secrets/ (users and passwords)."""
    root = tmp_path_factory.mktemp("lab")
    make_pki(root / "certs", clients=("controller", "intruder", "rig"))
    make_pki(root / "other", ca_name="other", clients=("controller",))
    secrets = root / "secrets"
    secrets.mkdir()
    for user, password in PASSWORDS.items():
        write_private(secrets / f"{user}.pass", password + "\n")
    write_private(secrets / "users.txt", "".join(f"{u}:{p}\n" for u, p in PASSWORDS.items()))
    return root


def write_private(path: Path, text: str) -> Path:
    path.write_text(text)
    path.chmod(0o600)
    return path


def security_file(lab: Path, name: str, doc: dict) -> Security:
    path = lab / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_security(path)


def identity(user: str) -> dict:
    return {"user": user, "password_file": f"secrets/{user}.pass"}


def tls_client(lab: Path, name: str, ca: str = "certs/ca.pem", folder: str = "certs") -> dict:
    return {"ca": ca, "cert": f"{folder}/{name}.pem", "key": f"{folder}/{name}.key", "mutual": True}


ROUTER_TLS = {"ca": "certs/ca.pem", "cert": "certs/router.pem", "key": "certs/router.key", "mutual": True}


@contextmanager
def router(security: Security) -> Iterator[int]:
    """A router session on 127.0.0.1 (tcp or tls as ``security`` says); yields its port."""
    port = free_tcp_port()
    session = open_session(listen=[f"{endpoint_scheme(security)}/127.0.0.1:{port}"], mode="router",
                           extra=security.zenoh_settings("router"))
    try:
        yield port
    finally:
        session.close()


def client(security: Security | None, port: int, host: str = "127.0.0.1") -> zenoh.Session:
    endpoint = secure_endpoint(f"tcp/{host}:{port}", security)
    return open_session(connect=[endpoint], mode="client",
                        extra=security.zenoh_settings("client") if security is not None else None)


def refused(security: Security | None, port: int, host: str = "127.0.0.1") -> bool:
    try:
        client(security, port, host).close()
    except ConnectionError:
        return True
    return False


class Inbox:
    """Collects samples of a subscriber; ``wait_for`` waits for one with a deadline."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.key = key
        self.samples: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))

    def payloads(self) -> list[bytes]:
        with self._lock:
            return [p for _, p in self.samples]

    def wait_for(self, payload: bytes, timeout: float = 10.0, why: str = "") -> None:
        """Until ``payload`` has arrived; AssertionError after ``timeout`` s, naming what did arrive."""
        what = f"{payload!r} on {self.key}" + (f" ({why})" if why else "")
        wait_until(lambda: payload in self.payloads(), timeout, what, 0.01,
                   lambda: f"got {repr(self.payloads())[:2000]}")


def assert_rig_listed(rig: zenoh.Session, observers: list[zenoh.Session]) -> None:
    """``rig`` announces heli1 of fleet lab; every observer finds it with its metadata (10 s each)."""
    with announce_rig(rig, "lab", "heli1", vehicle_type="tandem3dof", parameters={"m": 1.0},
                      rate_hz=100.0, driver="sim"):
        for n, who in enumerate(observers):
            found = wait_until(lambda who=who: (rigs := list_rigs(who, "lab", timeout=0.5)) and rigs[0].meta and rigs,
                               10.0, f"heli1 listed with its metadata by observer {n}", period=0)
            assert [(r.vehicle, r.meta["type"]) for r in found] == [("heli1", "tandem3dof")]


def marker_key(who: str) -> str:
    """A key deeper than the scheme, on which every identity may publish and which every one receives
    (fleet.bus.security.acl: DEEPER): ``who``'s marker, put on its session after samples the router
    must refuse; a session's samples travel its link in order, so once the marker is in, a sample put
    before it that the router let through is in too."""
    return f"helilab/lab/mark/{who}/end"


def settle(publisher: zenoh.Session, *keys: str) -> None:
    """Until ``publisher`` knows a subscriber of each of ``keys`` (matching status, bounded): pass keys
    only other sessions subscribe, declared last, so that the declarations before them are known too."""
    wait_subscribed(publisher, *keys)


# ----------------------------------------------------------------------------- the security file

def test_load_resolves_paths_and_builds_zenoh_settings(lab):
    router_sec = security_file(lab, "router", {"users_file": "secrets/users.txt", "tls": ROUTER_TLS,
                                               "acl": {"controllers": ["controller"]}})
    assert router_sec.users == ("controller", "intruder", "rig", "dashboard")
    settings = router_sec.zenoh_settings("router")
    assert settings["transport/auth/usrpwd/dictionary_file"] == str(lab / "secrets/users.txt")
    assert settings["transport/link/tls/listen_certificate"] == str(lab / "certs/router.pem")
    assert settings["transport/link/tls/listen_private_key"] == str(lab / "certs/router.key")
    assert settings["transport/link/tls/root_ca_certificate"] == str(lab / "certs/ca.pem")
    assert settings["transport/link/tls/enable_mtls"] is True
    assert settings["transport/link/protocols"] == ["tls"]
    assert settings["access_control/enabled"] is True and settings["access_control/default_permission"] == "deny"
    assert "transport/auth/usrpwd/password" not in settings
    json.dumps(settings)  # plain JSON for make_config

    ctl = security_file(lab, "controller", {"identity": identity("controller"),
                                            "tls": tls_client(lab, "controller")})
    settings = ctl.zenoh_settings("client")
    assert settings["transport/auth/usrpwd/user"] == "controller"
    assert json.dumps(settings["transport/auth/usrpwd/password"]) == json.dumps(PASSWORDS["controller"])
    assert settings["transport/link/tls/connect_certificate"] == str(lab / "certs/controller.pem")
    assert settings["transport/link/tls/enable_mtls"] is True
    assert not any(k.startswith("access_control") or k.endswith("dictionary_file") for k in settings)
    ctl_no_cert = security_file(lab, "c2", {"tls": {"ca": "certs/ca.pem", "mutual": True}})
    with pytest.raises(SecurityConfigError, match="a router listening on TLS needs its certificate"):
        ctl_no_cert.zenoh_settings("router")
    with pytest.raises(SecurityConfigError, match="mutual TLS needs this client's certificate"):
        ctl_no_cert.zenoh_settings("client")
    with pytest.raises(SecurityConfigError, match="role 'server'"):
        ctl.zenoh_settings("server")


def test_endpoints_become_tls_when_tls_is_on(lab):
    tls = security_file(lab, "tls", {"tls": {"ca": "certs/ca.pem"}})
    plain = security_file(lab, "plain", {"identity": identity("rig")})
    assert endpoint_scheme(tls) == "tls" and endpoint_scheme(plain) == endpoint_scheme(None) == "tcp"
    assert secure_endpoint("tcp/127.0.0.1:7447", tls) == "tls/127.0.0.1:7447"
    assert secure_endpoint("tcp/[::1]:7447#iface=lo", tls) == "tls/[::1]:7447#iface=lo"
    assert secure_endpoint("tls/localhost:7447", tls) == "tls/localhost:7447"
    assert secure_endpoints(["tcp/127.0.0.1:7447"], plain) == ["tcp/127.0.0.1:7447"]
    assert secure_endpoint("tcp/127.0.0.1:7447", None) == "tcp/127.0.0.1:7447"
    with pytest.raises(SecurityConfigError, match="only tcp/ or tls/"):
        secure_endpoint("udp/127.0.0.1:7447", tls)
    with pytest.raises(SecurityConfigError, match="expected <protocol>/<address>"):
        secure_endpoint("127.0.0.1:7447", tls)


def test_a_controller_carries_the_lab_acl_without_the_users_file_a_router_does_not(lab):
    """The supervisor reads acl.rigs to bundle: identity names, no passwords; a router needs authentication."""
    acl = {"controllers": ["controller"], "rigs": {"heli1": ["rig"], "heli2": ["rig"]}}
    ctl = security_file(lab, "ctl-acl", {"identity": identity("controller"), "acl": acl})
    assert ctl.users_file is None and dict(ctl.acl.rigs) == {"heli1": ("rig",), "heli2": ("rig",)}
    assert "transport/auth/usrpwd/dictionary_file" not in ctl.zenoh_settings("client")
    with pytest.raises(SecurityConfigError, match="a router's access control needs authenticated identities"):
        ctl.zenoh_settings("router")


@pytest.mark.parametrize("doc, where, message", [
    ({"identity": {"user": "controller", "password": "c0ntroller-Pw-91"}}, "identity.password", "never write"),
    ({"identity": {"user": "controller", "password_file": "secrets/none.pass"}}, "identity.password_file",
     "does not exist"),
    ({"identity": {"user": "a:b", "password_file": "secrets/rig.pass"}}, "identity.user", "must not contain"),
    ({"identity": identity("rig"), "colour": 1}, "(top level)", "unknown key 'colour'"),
    ({"tls": {"ca": "certs/ca.pem", "cert": "certs/rig.pem"}}, "tls", "both cert and key"),
    ({"tls": {"ca": "certs/rig.key"}}, "tls.ca", "not a PEM certificate"),
    ({"tls": {"ca": "certs/ca.pem", "mutual": "yes"}}, "tls.mutual", "true or false"),
    ({"acl": {"controllers": ["controller"]}}, "acl", "needs authenticated identities"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["ctl"]}}, "acl.controllers", "not in users_file"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": []}}, "acl.controllers", "at least one"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["rig"], "fleets": ["a/b"]}}, "acl.fleets[0]",
     "contains '/'"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["rig"], "open": ["helilab/**"]}}, "acl.open[0]",
     "intersects the controller-only key"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["rig"], "open": ["a//b"]}}, "acl.open[0]",
     "not a zenoh key expression"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": {"heli1": ["rig1"]}}},
     "acl.rigs.heli1", "not in users_file"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": {"heli1": []}}},
     "acl.rigs.heli1", "at least one rig identity"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": ["rig"]}},
     "acl.rigs", "expected a mapping"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "readers": {"monitors": ["rig"]}}},
     "acl.readers", "read rules need acl.rigs"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": {"heli1": ["rig"]},
                                                 "readers": {"monitors": ["screen"]}}},
     "acl.readers.monitors", "not in users_file"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": {"heli1": ["rig"]},
                                                 "readers": {"needs": {"heli2": ["heli1"]}}}},
     "acl.readers.needs.heli2", "not a vehicle of acl.rigs"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": {"heli1": ["rig"]},
                                                 "readers": {"watchers": []}}},
     "acl.readers", "unknown key 'watchers'"),
    ({"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": {"heli1": ["rig"]},
                                                 "open": ["helilab/lab/*/state"]}},
     "acl.open[0]", "intersects the rig-only key"),
    ([], "", "expected a mapping"),
    ({}, "", "empty"),
])
def test_bad_security_files_name_file_and_setting(lab, doc, where, message):
    path = lab / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(SecurityConfigError) as info:
        load_security(path)
    text = str(info.value)
    assert text.startswith(f"security file {path}") and message in text
    assert f"{path}: {where}:" in text if where else True
    assert not any(secret in text for secret in SECRETS)


def test_secrets_stay_out_of_reprs_errors_and_logs(lab, caplog):
    leaky = lab / "secrets/leaky.pass"
    leaky.write_text(PASSWORDS["controller"])
    leaky.chmod(0o644)
    with caplog.at_level(logging.DEBUG, logger="fleet.bus.security"):
        sec = security_file(lab, "leaky", {"identity": {"user": "controller", "password_file": "secrets/leaky.pass"},
                                           "users_file": "secrets/users.txt"})
    assert "chmod 600" in caplog.text and PASSWORDS["controller"] not in caplog.text
    settings = sec.zenoh_settings("peer")
    password = settings["transport/auth/usrpwd/password"]
    assert isinstance(password, Secret) and password == PASSWORDS["controller"]
    for text in (repr(sec), str(sec), repr(sec.identity), repr(settings), str(settings), repr(redact(settings)),
                 json.dumps(redact(settings))):
        assert PASSWORDS["controller"] not in text, text
    assert "'***'" in repr(settings)

    # malformed secret files: the message gives the line number, never the line
    for name, text in [("users1.txt", "controller:ok-1\nc0ntroller-Pw-91\n"), ("users2.txt", "c0ntroller-Pw-91:\n")]:
        write_private(lab / "secrets" / name, text)
        with pytest.raises(SecurityConfigError, match="line") as info:
            security_file(lab, "u", {"users_file": f"secrets/{name}"})
        assert PASSWORDS["controller"] not in str(info.value)
    write_private(lab / "secrets/two.pass", "c0ntroller-Pw-91\nintrud3r-Pw-27\n")
    with pytest.raises(SecurityConfigError, match="exactly one line") as info:
        security_file(lab, "p", {"identity": {"user": "controller", "password_file": "secrets/two.pass"}})
    assert not any(secret in str(info.value) for secret in SECRETS)
    bad_yaml = lab / "badyaml.yaml"
    bad_yaml.write_text("identity: {user: controller, password: c0ntroller-Pw-91\n")
    with pytest.raises(SecurityConfigError, match="not valid YAML") as info:
        load_security(bad_yaml)
    assert PASSWORDS["controller"] not in str(info.value)


LOG_CHILD = textwrap.dedent("""
    import sys, zenoh
    from fleet.bus.security import init_zenoh_log, load_security
    from fleet.bus.session import free_tcp_port, open_session
    if sys.argv[3] == "safe":
        init_zenoh_log("error")
    else:
        zenoh.init_log_from_env_or("error")
    router, ctl = load_security(sys.argv[1]), load_security(sys.argv[2])
    port = free_tcp_port()
    r = open_session(listen=[f"tcp/127.0.0.1:{port}"], mode="router", extra=router.zenoh_settings("router"))
    c = open_session(connect=[f"tcp/127.0.0.1:{port}"], mode="client", extra=ctl.zenoh_settings("client"))
    c.put("helilab/lab/heli1/state", b"x")
    c.close(); r.close()
    print("done", flush=True)
""")


@pytest.mark.parametrize("mode", ["safe", "raw"])
def test_zenoh_trace_log_hides_the_password_with_init_zenoh_log(lab, mode):
    """zenoh itself logs its config with the password at DEBUG; init_zenoh_log caps that target."""
    router_sec = lab / "log-router.yaml"
    router_sec.write_text(yaml.safe_dump({"users_file": "secrets/users.txt"}))
    ctl = lab / "log-ctl.yaml"
    ctl.write_text(yaml.safe_dump({"identity": identity("controller")}))
    env = {**os.environ, "RUST_LOG": "trace"}
    proc = subprocess.Popen([sys.executable, "-c", LOG_CHILD, str(router_sec), str(ctl), mode], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
    assert "done" in out and "TRACE" in out, out[-2000:]
    leaked = PASSWORDS["controller"] in out
    assert leaked is (mode == "raw")  # "raw": documents zenoh 1.10's behaviour that makes init_zenoh_log needed


def test_open_keys_never_intersect_controller_only_keys():
    protected = [zenoh.KeyExpr(k.format(fleet="*")) for k in PROTECTED_PUT + PROTECTED_REPLY]
    for key in OPEN_KEYS:
        assert not any(zenoh.KeyExpr(key).intersects(p) for p in protected), key
    for key in (CMD, CONTROL, "helilab/lab/ref", "helilab/lab/heli1/config", "helilab/lab/heli1/gains"):
        assert not any(zenoh.KeyExpr(o).includes(zenoh.KeyExpr(key)) for o in OPEN_KEYS)


def test_safe_rust_log():
    assert safe_rust_log(None) == "error,zenoh::api::session=error"
    assert safe_rust_log("debug,zenoh::api::session=trace,zenoh_transport=warn") == \
        "debug,zenoh_transport=warn,zenoh::api::session=warn"


# ----------------------------------------------------------------------------- authentication

def test_usrpwd_router_refuses_missing_and_wrong_credentials(lab):
    router_sec = security_file(lab, "router", {"users_file": "secrets/users.txt"})
    write_private(lab / "secrets/wrong.pass", "not-the-password")
    with router(router_sec) as port:
        assert refused(None, port), "a client without credentials must not connect"
        wrong = security_file(lab, "wrong", {"identity": {"user": "controller", "password_file": "secrets/wrong.pass"}})
        assert refused(wrong, port), "a wrong password must be refused"
        stranger = security_file(lab, "stranger", {"identity": {"user": "stranger",
                                                                "password_file": "secrets/controller.pass"}})
        assert refused(stranger, port), "a user not in the dictionary must be refused"
        # a peer without credentials opens (zenoh peers do not fail on connect) but has no link
        peer = open_session(connect=[f"tcp/127.0.0.1:{port}"], mode="peer")
        try:
            assert list(peer.info.routers_zid()) == [] and list(peer.info.peers_zid()) == []
        finally:
            peer.close()
        ctl = client(security_file(lab, "controller", {"identity": identity("controller")}), port)
        rig = client(security_file(lab, "rig", {"identity": identity("rig")}), port)
        try:
            inbox = Inbox(rig, STATE)
            settle(ctl, STATE)
            ctl.put(STATE, b"hello")
            inbox.wait_for(b"hello")
        finally:
            ctl.close()
            rig.close()


def test_mutual_tls_refuses_clients_without_a_certificate_of_the_lab_ca(lab):
    router_sec = security_file(lab, "router-tls", {"tls": ROUTER_TLS})
    with router(router_sec) as port:
        no_cert = security_file(lab, "no-cert", {"tls": {"ca": "certs/ca.pem"}})
        assert refused(no_cert, port, "localhost"), "mutual TLS: a client without certificate must be refused"
        foreign = security_file(lab, "foreign", {"tls": tls_client(lab, "controller", folder="other")})
        assert refused(foreign, port, "localhost"), "a certificate of another CA must be refused"
        distrust = security_file(lab, "distrust", {"tls": tls_client(lab, "controller", ca="other/other.pem")})
        assert refused(distrust, port, "localhost"), "a client must refuse a router its CA did not sign"
        assert refused(None, port), "plain tcp to the TLS port must fail"
        good = security_file(lab, "good", {"tls": tls_client(lab, "controller")})
        rig_sec = security_file(lab, "rig-tls", {"tls": tls_client(lab, "rig")})
        ctl = client(good, port, "localhost")
        by_ip = client(good, port, "127.0.0.1")  # the router certificate has IP:127.0.0.1 in its SAN
        rig = client(rig_sec, port, "localhost")
        try:
            inbox = Inbox(rig, STATE)
            settle(ctl, STATE)
            settle(by_ip, STATE)
            ctl.put(STATE, b"over-tls")
            by_ip.put(STATE, b"by-ip")
            inbox.wait_for(b"over-tls")
            inbox.wait_for(b"by-ip")
        finally:
            for s in (ctl, by_ip, rig):
                s.close()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl command")
def test_certificates_made_with_the_openssl_command_work_too(lab, tmp_path):
    make_pki(tmp_path / "certs", clients=("controller",), backend="openssl")
    with router(security_file(tmp_path, "router", {"tls": ROUTER_TLS})) as port:
        client(security_file(tmp_path, "ctl", {"tls": tls_client(tmp_path, "controller")}), port, "localhost").close()
        foreign = {"ca": "certs/ca.pem", "cert": str(lab / "other/controller.pem"),
                   "key": str(lab / "other/controller.key"), "mutual": True}
        assert refused(security_file(tmp_path, "foreign", {"tls": foreign}), port, "localhost")


def test_tls_without_mutual_lets_clients_in_without_a_certificate(lab):
    router_sec = security_file(lab, "router-tls1", {"tls": {**ROUTER_TLS, "mutual": False}})
    with router(router_sec) as port:
        anon = security_file(lab, "anon", {"tls": {"ca": "certs/ca.pem"}})
        client(anon, port, "localhost").close()
        assert refused(security_file(lab, "anon2", {"tls": {"ca": "other/other.pem"}}), port, "localhost")


# ----------------------------------------------------------------------------- access control

def assert_only_controller_commands(ctl: zenoh.Session, intruder: zenoh.Session, rig: zenoh.Session) -> None:
    """The intruder's puts on command keys (also through wildcards) never reach the rig."""
    cmd, control, state, snoop = Inbox(rig, CMD), Inbox(rig, CONTROL), Inbox(rig, STATE), Inbox(intruder, CMD)
    settle(ctl, CONTROL)  # the rig's last command-side subscriber (the intruder's snoop matches CMD too)
    settle(intruder, STATE)
    for key in (CMD, CONTROL, "helilab/lab/ref", "helilab/lab/*/cmd", "helilab/**", "**", "helilab/lab/heli1/*"):
        intruder.put(key, b"forged")
        intruder.delete(key)
    intruder.put(STATE, b"intruder-state")
    ctl.put(CMD, b"real-cmd")
    ctl.put(CONTROL, b"real-control")
    # the controller's samples arrive, the intruder's own state arrives (open key) ...
    cmd.wait_for(b"real-cmd")
    control.wait_for(b"real-control")
    state.wait_for(b"intruder-state")
    snoop.wait_for(b"real-cmd", why="every authenticated session may subscribe to commands")
    # ... and nothing forged: every forged put and delete left the intruder before its own state, which arrived
    assert cmd.samples == [(CMD, b"real-cmd")] and control.samples == [(CONTROL, b"real-control")]
    assert b"forged" not in state.payloads()


def test_acl_only_the_controller_user_may_command_rigs(lab):
    router_sec = security_file(lab, "router-acl", {"users_file": "secrets/users.txt",
                                                   "acl": {"controllers": ["controller"], "fleets": ["lab"]}})
    sessions = {}
    with router(router_sec) as port:
        try:
            for user in PASSWORDS:
                sessions[user] = client(security_file(lab, user, {"identity": identity(user)}), port)
            ctl, intruder, rig = sessions["controller"], sessions["intruder"], sessions["rig"]
            assert_only_controller_commands(ctl, intruder, rig)

            # the controller may only command its fleets
            other = Inbox(rig, "helilab/other/heli1/cmd")
            marker = Inbox(rig, STATE)
            send_until_marked(lambda: (ctl.put("helilab/other/heli1/cmd", b"not-my-fleet"), ctl.put(STATE, b"marker")),
                              lambda: b"marker" in marker.payloads())
            assert other.samples == []

            # run configurations: only the controller's queryable answers reach the rig, and a
            # "complete" queryable of the intruder cannot capture the queries either
            def serve(session: zenoh.Session, key: str, body: dict, complete: bool = False):
                def answer(query: zenoh.Query) -> None:
                    for part in config_parts(body):
                        query.reply("helilab/lab/heli1/config", part)
                return session.declare_queryable(key, answer, complete=complete)
            forged = [serve(intruder, "helilab/lab/heli1/config", {"K": "forged"}),
                      serve(intruder, "helilab/**", {"K": "forged"}, complete=True)]
            wait_declared(intruder, rig, "helilab/lab/heli9/state")
            with pytest.raises(ProtocolError, match="no configuration"):
                fetch_config(rig, "helilab/lab/heli1/config", timeout=1.0)
            real = serve(ctl, "helilab/lab/*/config", {"K": "real"})
            wait_declared(ctl, rig, "helilab/lab/heli9/state")
            for _ in range(3):
                assert fetch_config(rig, "helilab/lab/heli1/config", timeout=2.0)["K"] == "real"
            real.undeclare()
            for queryable in forged:
                queryable.undeclare()

            # presence (liveliness token + metadata queryable) works for everybody
            assert_rig_listed(rig, [ctl, intruder])
        finally:
            for s in sessions.values():
                s.close()


def test_acl_rigs_only_a_vehicles_rig_identity_speaks_for_it(lab):
    """With acl.rigs, a forged measurement (or status, or metadata) of heli1 never reaches the
    controller, not even through a wildcard put; heli1's rig cannot speak for heli2 either."""
    router_sec = security_file(lab, "router-rigs", {"users_file": "secrets/users.txt", "acl": {
        "controllers": ["controller"], "fleets": ["lab"], "rigs": {"heli1": ["rig"]}}})
    topics = ("state", "z", "truth", "status", "log")
    with router(router_sec) as port:
        sessions = {user: client(security_file(lab, user, {"identity": identity(user)}), port) for user in PASSWORDS}
        ctl, intruder, rig = sessions["controller"], sessions["intruder"], sessions["rig"]
        try:
            inbox = {t: Inbox(ctl, f"helilab/lab/heli1/{t}") for t in topics}
            heli2 = Inbox(ctl, "helilab/lab/heli2/state")
            marks = Inbox(ctl, marker_key("intruder"))
            Inbox(ctl, "helilab/lab/heli3/state")  # declared last: once the intruder sees it, all of them
            settle(intruder, "helilab/lab/heli3/state")
            for t in topics:
                intruder.put(f"helilab/lab/heli1/{t}", b"forged")
            intruder.put("helilab/**", b"forged")
            intruder.put(marker_key("intruder"), b"intruder-marker")
            rig.put("helilab/lab/heli2/state", b"not-its-vehicle")
            for t in topics:
                rig.put(f"helilab/lab/heli1/{t}", f"real-{t}".encode())
            ctl.put("helilab/lab/heli1/status", b"agent-status")  # agents report on their vehicle's status
            for t in topics:
                inbox[t].wait_for(f"real-{t}".encode(), why=t)
            inbox["status"].wait_for(b"agent-status")
            # the markers: the rig's forged heli2 state went before its real ones, which arrived; the
            # intruder's forged samples before its marker
            marks.wait_for(b"intruder-marker")
            assert all(b"forged" not in inbox[t].payloads() for t in topics)
            assert heli2.payloads() == []

            # metadata: the intruder's queryable on heli1/meta is refused, the rig's answers
            fake = intruder.declare_queryable("helilab/lab/heli1/meta",
                                              lambda q: q.reply("helilab/lab/heli1/meta", b'{"type": "forged"}'))
            wait_declared(intruder, ctl, "helilab/lab/heli9/z")
            assert [r.ok for r in ctl.get("helilab/lab/heli1/meta", timeout=1.0) if r.ok is not None] == []
            fake.undeclare()
            assert_rig_listed(rig, [ctl])
        finally:
            for s in sessions.values():
                s.close()


@contextmanager
def rig_host_lab(lab: Path, name: str) -> Iterator[tuple[zenoh.Session, zenoh.Session, zenoh.Session]]:
    """A router whose acl.rigs lists the identity "rig" for heli1 and heli2 and "intruder" for heli3
    (controllers: "controller"), and a session of each: yields (controller, rig host, intruder)."""
    router_sec = security_file(lab, name, {"users_file": "secrets/users.txt", "acl": {
        "controllers": ["controller"], "fleets": ["lab"],
        "rigs": {"heli1": ["rig"], "heli2": ["rig"], "heli3": ["intruder"]}}})
    with router(router_sec) as port:
        sessions = {user: client(security_file(lab, user, {"identity": identity(user)}), port)
                    for user in ("controller", "rig", "intruder")}
        try:
            yield sessions["controller"], sessions["rig"], sessions["intruder"]
        finally:
            for s in sessions.values():
                s.close()


def test_acl_a_rig_host_identity_speaks_for_the_vehicles_it_serves_and_no_other(lab):
    """A rig host's identity listed for heli1 and heli2 (acl.rigs): its states of heli1 and heli2
    reach the controller, its commands and configurations come to it; when it claims heli3 (another
    identity's) its heli3 samples and metadata are refused and heli3's commands never reach it."""
    with rig_host_lab(lab, "router-righost") as (ctl, host, other):
        states = Inbox(ctl, "helilab/lab/*/state")  # one wildcard subscriber, as a controller host has
        commands = Inbox(host, "helilab/lab/*/cmd")
        configs = ctl.declare_queryable("helilab/lab/*/config", lambda q: [
            q.reply(str(q.key_expr), part) for part in config_parts({"K": None})])
        settle(host, "helilab/lab/heli1/state")
        settle(ctl, "helilab/lab/heli1/cmd")
        for vid in ("heli1", "heli2", "heli3"):
            host.put(f"helilab/lab/{vid}/state", f"host-{vid}".encode())
            ctl.put(f"helilab/lab/{vid}/cmd", f"cmd-{vid}".encode())
        other.put("helilab/lab/heli3/state", b"rig3-heli3")
        states.wait_for(b"host-heli1")
        states.wait_for(b"host-heli2")
        states.wait_for(b"rig3-heli3")
        commands.wait_for(b"cmd-heli1")
        commands.wait_for(b"cmd-heli2")
        # markers after the heli3 samples on the same sessions: once they are in, a heli3 sample let through would be
        send_until_marked(lambda: (host.put("helilab/lab/heli3/state", b"host-heli3"),
                                   host.put("helilab/lab/heli1/state", b"host-marker")),
                          lambda: b"host-marker" in states.payloads())
        send_until_marked(lambda: (ctl.put("helilab/lab/heli3/cmd", b"cmd-heli3"),
                                   ctl.put("helilab/lab/heli1/cmd", b"cmd-marker")),
                          lambda: b"cmd-marker" in commands.payloads())
        assert b"host-heli3" not in states.payloads()
        assert b"cmd-heli3" not in commands.payloads()
        for vid in ("heli1", "heli2"):
            assert fetch_config(host, f"helilab/lab/{vid}/config", timeout=2.0)["K"] is None
        with pytest.raises(ProtocolError, match="no configuration"):
            fetch_config(host, "helilab/lab/heli3/config", timeout=1.0)
        fake = host.declare_queryable("helilab/lab/heli3/meta",
                                      lambda q: q.reply("helilab/lab/heli3/meta", b'{"type": "claimed"}'))
        wait_declared(host, ctl, "helilab/lab/heli9/z")
        assert [r.ok for r in ctl.get("helilab/lab/heli3/meta", timeout=1.0) if r.ok is not None] == []
        fake.undeclare()
        configs.undeclare()


def test_acl_by_certificate_common_name_and_both_factors(lab):
    """mTLS only: subjects are certificate CNs. usrpwd + mTLS: a controller needs both to match."""
    router_sec = security_file(lab, "router-cn", {"tls": ROUTER_TLS, "acl": {"controllers": ["controller"]}})
    with router(router_sec) as port:
        sessions = [client(security_file(lab, f"{n}-cn", {"tls": tls_client(lab, n)}), port, "localhost")
                    for n in ("controller", "intruder", "rig")]
        try:
            assert_only_controller_commands(*sessions)
        finally:
            for s in sessions:
                s.close()

    router_sec = security_file(lab, "router-2f", {"tls": ROUTER_TLS, "users_file": "secrets/users.txt",
                                                  "acl": {"controllers": ["controller"]}})
    with router(router_sec) as port:
        def both(cert: str, user: str) -> zenoh.Session:
            return client(security_file(lab, f"{cert}-{user}", {"tls": tls_client(lab, cert),
                                                               "identity": identity(user)}), port, "localhost")
        assert refused(security_file(lab, "cert-only", {"tls": tls_client(lab, "controller")}), port, "localhost")
        sessions = [both("controller", "controller"), both("intruder", "controller"), both("rig", "rig")]
        try:
            assert_only_controller_commands(*sessions)  # the intruder's cert with the controller's password
        finally:
            for s in sessions:
                s.close()


def test_acl_readers_each_identity_receives_only_what_it_may_read(lab):
    """With acl.rigs the router filters what it delivers: an identity that is neither controller,
    rig nor monitor gets no command, state, control or configuration, even subscribed to
    ``**``; heli1's rig gets its own vehicle's commands and configuration, not heli2's; the
    dashboard (a monitor) reads everything but configurations and may publish on the fleet's
    ``abort`` key and nowhere else (not ``control``: a monitor's START could wedge every rig)."""
    router_sec = security_file(lab, "router-readers", {"users_file": "secrets/users.txt", "acl": {
        "controllers": ["controller"], "fleets": ["lab"], "rigs": {"heli1": ["rig"], "heli2": ["controller"]},
        "readers": {"monitors": ["dashboard"], "needs": {"heli1": ["heli2"]}}}})
    with router(router_sec) as port:
        sessions = {user: client(security_file(lab, user, {"identity": identity(user)}), port) for user in PASSWORDS}
        ctl, intruder, rig, dash = (sessions[u] for u in ("controller", "intruder", "rig", "dashboard"))
        try:
            seen = {user: Inbox(s, "**") for user, s in sessions.items()}
            configs = [ctl.declare_queryable(f"helilab/lab/*/{topic}", lambda q, body=body: [
                q.reply(str(q.key_expr), part) for part in config_parts(body)])
                for topic, body in (("config", {"K": None}), ("gains", {"K": "gains"}))]
            status = "helilab/lab/heli1/status"  # every "**" matches locally: readiness is the rig and the
            # dashboard receiving the controller's status (the same payload as below: invisible in the sets)
            send_until_marked(lambda: ctl.put(status, status.encode()),
                              lambda: all(status.encode() in seen[u].payloads() for u in ("rig", "dashboard")))
            published = {"helilab/lab/heli1/cmd": ctl, "helilab/lab/heli2/cmd": ctl, CONTROL: ctl,
                         "helilab/lab/heli1/state": rig, "helilab/lab/heli2/state": ctl,
                         "helilab/lab/heli3/state": intruder, "helilab/lab/heli1/status": ctl}
            for key, session in published.items():
                session.put(key, key.encode())
            dash.put(CONTROL, b"dashboard-start")  # a monitor's control message: refused by the router
            dash.put(ABORT, b"dashboard-abort")
            intruder.put(CONTROL, b"forged-abort")
            intruder.put(ABORT, b"forged-abort-key")
            seen["controller"].wait_for(b"helilab/lab/heli1/status")
            seen["controller"].wait_for(b"dashboard-abort")
            seen["rig"].wait_for(b"dashboard-abort")
            seen["dashboard"].wait_for(b"helilab/lab/heli1/state")
            before = {u: len(seen[u].samples) for u in ("rig", "dashboard")}
            ctl.put(status, status.encode())  # after every controller sample: once in, they all are
            wait_until(lambda: all(len(seen[u].samples) > before[u] for u in before), 10.0, "the controller's marker")
            mark = marker_key("intruder")
            intruder.put(mark, mark.encode())  # after every intruder sample, and every identity receives it
            wait_until(lambda: all(mark.encode() in inbox.payloads() for inbox in seen.values()), 10.0,
                       "the intruder's marker")
            got = {user: {p.decode() for p in inbox.payloads()} - {mark} for user, inbox in seen.items()}
            assert got["intruder"] == {"helilab/lab/heli3/state", "forged-abort", "forged-abort-key"}, got["intruder"]  # its own, locally
            assert got["rig"] == {"helilab/lab/heli1/cmd", CONTROL, "helilab/lab/heli1/state", "helilab/lab/heli2/state",
                                  "helilab/lab/heli1/status", "dashboard-abort"}, got["rig"]
            assert got["dashboard"] == (set(published) - {"helilab/lab/heli3/state"}) | {"dashboard-abort", "dashboard-start"}, \
                got["dashboard"]  # (its own control sample, locally)
            assert all(not {"forged-abort", "forged-abort-key", "helilab/lab/heli3/state"} & got[u] for u in got if u != "intruder")
            assert all("dashboard-start" not in got[u] for u in got if u != "dashboard")
            # run configurations: the controller gets every one, heli1's rig its own without the gains
            assert fetch_config(ctl, "helilab/lab/heli2/gains", timeout=2.0)["K"] == "gains"
            assert fetch_config(rig, "helilab/lab/heli1/config", timeout=2.0)["K"] is None
            for who, key in ((rig, "helilab/lab/heli1/gains"), (rig, "helilab/lab/heli2/config"),
                             (dash, "helilab/lab/heli1/config"), (dash, "helilab/lab/heli1/gains"),
                             (intruder, "helilab/lab/heli1/config"), (intruder, "helilab/lab/heli1/gains")):
                with pytest.raises(ProtocolError, match="no configuration"):
                    fetch_config(who, key, timeout=1.0)
            for queryable in configs:
                queryable.undeclare()
            # presence stays public: everybody lists heli1's rig with its metadata
            assert_rig_listed(rig, [ctl, intruder, dash])
        finally:
            for s in sessions.values():
                s.close()


def test_refused_clients_are_told_why(lab):
    """open_client names the reason zenoh keeps in its log: nobody listening, missing or refused
    credentials, a router certificate not trusted, a missing or foreign client certificate."""
    from fleet.bus.session import open_client

    def why(security: Security | None, endpoint: str) -> str:
        with pytest.raises(ConnectionError) as info:
            open_client([endpoint], timeout=0.5, security=security)
        return str(info.value)

    assert "nothing accepts connections there" in why(None, f"tcp/127.0.0.1:{free_tcp_port()}")
    write_private(lab / "secrets/wrong.pass", "not-the-password")
    with router(security_file(lab, "router-why", {"users_file": "secrets/users.txt"})) as port:
        assert "probably asks for credentials" in why(None, f"tcp/127.0.0.1:{port}")
        wrong = security_file(lab, "wrong-why", {"identity": {"user": "controller", "password_file": "secrets/wrong.pass"}})
        assert "refused user 'controller'" in why(wrong, f"tcp/127.0.0.1:{port}")
    with router(security_file(lab, "router-tls-why", {"tls": ROUTER_TLS})) as port:
        endpoint = f"tls/localhost:{port}"
        assert "demands a client certificate" in why(security_file(lab, "nc", {"tls": {"ca": "certs/ca.pem"}}), endpoint)
        foreign = security_file(lab, "fc", {"tls": tls_client(lab, "controller", folder="other")})
        assert "does not trust this process's certificate" in why(foreign, endpoint)
        distrust = security_file(lab, "dc", {"tls": tls_client(lab, "controller", ca="other/other.pem")})
        assert "router's certificate is not trusted" in why(distrust, endpoint)
        text = why(distrust, endpoint)
        assert not any(secret in text for secret in SECRETS)


def test_acl_host_keys_are_their_rig_identity_s_and_the_controllers_alone(lab):
    """Host bundles (fleet.bus.bundles) on a router with acl.rigs: the rig host's identity ("rig",
    listed for heli1 and heli2) alone publishes @rig/state and receives @rig/cmd; the controllers
    alone command it; another rig identity can neither forge its bundle nor read its commands."""
    with rig_host_lab(lab, "router-hostkeys") as (ctl, host, other):
        states = Inbox(ctl, "helilab/lab/@rig/state")
        commands = Inbox(host, "helilab/lab/@rig/cmd")
        spied = Inbox(other, "helilab/lab/@rig/cmd")
        marks = Inbox(ctl, "helilab/lab/heli3/state"), Inbox(other, "helilab/lab/heli3/cmd"), \
            Inbox(host, marker_key("intruder"))
        settle(host, "helilab/lab/@rig/state")
        settle(ctl, "helilab/lab/@rig/cmd")
        host.put("helilab/lab/@rig/state", b"bundle-from-rig")
        other.put("helilab/lab/@rig/state", b"bundle-forged")
        ctl.put("helilab/lab/@rig/cmd", b"commands-from-controller")
        other.put("helilab/lab/@rig/cmd", b"commands-forged")
        states.wait_for(b"bundle-from-rig")
        commands.wait_for(b"commands-from-controller")
        # markers on the same sessions and to the same receivers after the forged bundle (other's heli3 state,
        # to the controller) and after the real commands (heli3's, to other)
        send_until_marked(lambda: (other.put("helilab/lab/@rig/state", b"bundle-forged"),
                                   other.put("helilab/lab/heli3/state", b"other-marker")),
                          lambda: b"other-marker" in marks[0].payloads())
        send_until_marked(lambda: (ctl.put("helilab/lab/@rig/cmd", b"commands-from-controller"),
                                   ctl.put("helilab/lab/heli3/cmd", b"ctl-marker")),
                          lambda: b"ctl-marker" in marks[1].payloads())
        send_until_marked(lambda: (other.put("helilab/lab/@rig/cmd", b"commands-forged"),
                                   other.put(marker_key("intruder"), b"other-marker")),  # to the host
                          lambda: b"other-marker" in marks[2].payloads())
        assert b"bundle-forged" not in states.payloads()
        assert b"commands-forged" not in commands.payloads()
        assert b"commands-from-controller" not in spied.payloads()  # (its own put it sees locally)


def test_acl_replay_key_space_reaches_monitors_and_controllers_never_rigs(lab):
    """A replay (any identity that is neither controller, rig nor monitor) publishes in the replay key
    space ``helilab/@replay/...`` alone: the dashboard (a monitor) and the controller receive it and see
    its tokens, a rig identity receives nothing of it, even subscribed to that space by name."""
    from fleet.bus.keys import REPLAY

    router_sec = security_file(lab, "router-replays", {"users_file": "secrets/users.txt", "acl": {
        "controllers": ["controller"], "fleets": ["lab"], "rigs": {"heli1": ["rig"]},
        "readers": {"monitors": ["dashboard"]}}})
    with router(router_sec) as port:
        sessions = {user: client(security_file(lab, user, {"identity": identity(user)}), port) for user in PASSWORDS}
        ctl, replay, rig, dash = (sessions[u] for u in ("controller", "intruder", "rig", "dashboard"))
        try:
            inboxes = {who: [Inbox(sessions[who], "**"), Inbox(sessions[who], f"{REPLAY}/**")]
                       for who in ("controller", "rig", "dashboard")}
            key = f"{REPLAY}/lab/heli1/cmd"
            settle(replay, key)  # the dashboard's subscription to the replay space, declared last, is known
            replay.put(key, b"replayed-cmd")
            inboxes["dashboard"][1].wait_for(b"replayed-cmd")
            inboxes["controller"][1].wait_for(b"replayed-cmd")
            with announce_rig(replay, "lab", "heli1", vehicle_type="tandem3dof", parameters={}, rate_hz=100.0,
                              driver="replay", replay=True):
                found = wait_until(lambda: (rigs := list_rigs(dash, "lab", timeout=0.5, space=REPLAY)) and rigs[0].meta
                                   and rigs, 10.0, "the replayed heli1 listed with its metadata", period=0)
                assert [(r.vehicle, r.meta["replay"]) for r in found] == [("heli1", True)]
                assert list_rigs(dash, "lab", timeout=0.5) == []  # never among the rigs
            mark = marker_key("intruder")  # which the rig receives, after everything the replay sent
            send_until_marked(lambda: (replay.put(key, b"replayed-cmd"), replay.put(mark, b"replay-marker")),
                              lambda: b"replay-marker" in inboxes["rig"][0].payloads())
            got = [[p for p in inbox.payloads() if p != b"replay-marker"] for inbox in inboxes["rig"]]
            assert got == [[], []], got
        finally:
            for s in sessions.values():
                s.close()

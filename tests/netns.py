"""Test hosts in network namespaces this test suite creates itself (Linux, root).

:class:`Lab` makes a hub namespace with a bridge and one namespace per host, each joined to
the bridge by a veth pair, with addresses 10.213.0.<k>/24 (k = 1, 2, ...) that exist only inside
those namespaces. Both ends of every veth pair are created directly inside the lab's namespaces, so the
host's own network namespace is never touched. Everything is removed on exit (also when the set-up
fails half-way); names carry the creating PID.
"""

from __future__ import annotations

import os
import shutil
import socket
import struct
import subprocess
from pathlib import Path


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


def available() -> str | None:
    """None when namespaces can be made here, else the reason they cannot."""
    if shutil.which("ip") is None:
        return "iproute2 ('ip') is not installed"
    if os.geteuid() != 0:
        return "creating network namespaces needs root"
    probe = f"hlprobe{os.getpid()}"
    try:
        _ip("netns", "add", probe)
        _ip("netns", "del", probe)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        return f"'ip netns add' is not permitted here: {(exc.stderr or b'').decode().strip()}"
    return None


class Lab:
    def __init__(self, hosts: list[str], subnet: int = 213):
        tag = os.getpid() % 100000
        self.hub = f"hlhub{tag}"
        self.ns = {h: f"hl{h[:6]}{tag}" for h in hosts}
        self.addr = {h: f"10.{subnet}.0.{k + 1}" for k, h in enumerate(hosts)}
        self.tag = tag

    def __enter__(self) -> "Lab":
        try:
            self._create()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _create(self) -> None:
        _ip("netns", "add", self.hub)
        _ip("-n", self.hub, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.hub, "link", "set", "br0", "up")
        for k, (host, ns) in enumerate(self.ns.items()):
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            outer, inner = f"hv{k}x{self.tag}"[:15], f"hv{k}y{self.tag}"[:15]
            _ip("link", "add", outer, "netns", self.hub, "type", "veth", "peer", "name", inner, "netns", ns)
            _ip("-n", self.hub, "link", "set", outer, "master", "br0")
            _ip("-n", self.hub, "link", "set", outer, "up")
            _ip("-n", ns, "addr", "add", f"{self.addr[host]}/24", "dev", inner)
            _ip("-n", ns, "link", "set", inner, "up")

    def command(self, host: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host], *argv]

    def names(self) -> list[str]:
        """Every namespace of this lab (the hub's too)."""
        return [*self.ns.values(), self.hub]

    def inode(self, host: str) -> int:
        """The inode of ``host``'s namespace (what ``/proc/PID/ns/net`` of a process in it links to)."""
        return os.stat(f"/run/netns/{self.ns[host]}").st_ino

    def __exit__(self, *exc) -> None:
        for ns in self.names():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10, check=False)


def namespace_inode(pid: int) -> int:
    """The inode of the network namespace process ``pid`` lives in."""
    return int(os.readlink(f"/proc/{pid}/ns/net").removeprefix("net:[").removesuffix("]"))


def established_peers(pid: int, port: int) -> set[str]:
    """The remote IPv4 addresses of the established TCP connections to local ``port`` in the network
    namespace of process ``pid`` (``/proc/PID/net/tcp`` shows that process's namespace)."""
    peers = set()
    for line in Path(f"/proc/{pid}/net/tcp").read_text().splitlines()[1:]:
        local, remote, state = line.split()[1:4]
        if state == "01" and int(local.split(":")[1], 16) == port:  # 01: TCP_ESTABLISHED
            # the kernel prints the address's 32 bits as a native integer: packed natively they are in order
            peers.add(socket.inet_ntoa(struct.pack("=I", int(remote.split(":")[0], 16))))
    return peers

"""A private network namespace holding only loopback, for python-can's udp_multicast.

udp_multicast (python-can) joins an IPv4 group (we use 239.74.163.2, its IPv4 default) on
the interface the kernel routes 224.0.0.0/4 to, and sends there with TTL 1. On a host that
is the LAN. Inside a fresh namespace there is only `lo`; with the multicast route on `lo`
the frames loop back to every socket in the namespace that joined the group, and there is
no interface they could leave by. Recipe (root, iproute2):

    ip netns add NS
    ip -n NS link set lo up
    ip -n NS route add 224.0.0.0/4 dev lo
    ip netns exec NS COMMAND...          # as many processes as needed
    ip netns del NS

`lo` needs no MULTICAST flag for this: group membership and loopback delivery work on it.
"""

from __future__ import annotations

import subprocess
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

MULTICAST_GROUP = "239.74.163.2"  # python-can UdpMulticastBus.DEFAULT_GROUP_IPv4


class NetnsUnavailable(RuntimeError):
    """This host does not let us create a network namespace (not root, no iproute2, ...)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run(["ip", *args], capture_output=True, text=True, check=check,
                              timeout=10)
    except FileNotFoundError as exc:
        raise NetnsUnavailable("iproute2's `ip` is not installed") from exc


@contextmanager
def private_netns(prefix: str = "crawlerd") -> Iterator[str]:
    """A fresh namespace with `lo` up and the multicast route on it; its name. Deleted on
    exit (processes still inside keep it alive until they end: stop them first)."""
    name = f"{prefix}-{uuid.uuid4().hex[:8]}"
    made = _ip("netns", "add", name, check=False)
    if made.returncode != 0:
        raise NetnsUnavailable(f"ip netns add {name}: {made.stderr.strip()}")
    try:
        _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "lo")
        yield name
    finally:
        _ip("netns", "del", name, check=False)


def in_netns(name: str, argv: Sequence[str]) -> list[str]:
    """The command line that runs `argv` inside namespace `name` (ip execs it: same PID)."""
    return ["ip", "netns", "exec", name, *argv]


def interfaces(name: str) -> list[str]:
    """Names of the links in the namespace."""
    out = _ip("-n", name, "-o", "link", "show").stdout
    return [line.split(":")[1].strip().split("@")[0] for line in out.splitlines() if line]


def routes(name: str) -> list[str]:
    """Every route in every table of the namespace, one per line."""
    out = _ip("-n", name, "route", "show", "table", "all").stdout
    out += _ip("-n", name, "-6", "route", "show", "table", "all").stdout
    return [line for line in out.splitlines() if line]

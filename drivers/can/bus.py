"""Open a python-can bus from settings, refusing a transport that could leave this machine.

python-can's `udp_multicast` sends CAN frames as UDP multicast; on a host with a LAN
interface they go onto the LAN (TTL 1 keeps them on the segment, not off it). The project
uses it only inside a private network namespace that holds nothing but loopback
(tests/netns.py builds one), so opening it anywhere else is refused.
"""

from __future__ import annotations

import socket

import can

CONFINED_INTERFACES = frozenset({"lo"})


class UnconfinedTransportError(RuntimeError):
    """A bus that would send beyond loopback was asked for."""


def network_interfaces() -> list[str]:
    """Names of the network interfaces in this process's network namespace."""
    return [name for _, name in socket.if_nameindex()]


def ensure_loopback_only(interface: str) -> None:
    """Raise unless this network namespace holds loopback only (for udp_multicast)."""
    others = sorted(set(network_interfaces()) - CONFINED_INTERFACES)
    if others:
        raise UnconfinedTransportError(
            f"python-can interface {interface!r} sends UDP multicast, and this network "
            f"namespace has interfaces besides loopback ({', '.join(others)}): run it inside "
            f"a private namespace holding only lo (see tests/netns.py)")


def open_can_bus(interface: str, channel: str, bitrate: int) -> can.BusABC:
    """can.Bus(interface, channel, bitrate), with udp_multicast confined to loopback."""
    if interface == "udp_multicast":
        ensure_loopback_only(interface)
    return can.Bus(interface=interface, channel=channel, bitrate=bitrate)

"""Views of one bus handle (sim/hardware/shared_bus.py): served in order, all see a frame in one
step."""

from __future__ import annotations

import uuid

import can
import pytest

from sim.hardware.shared_bus import split_bus


@pytest.fixture
def buses():
    channel = f"shared-{uuid.uuid4()}"
    daemon = can.Bus(interface="virtual", channel=channel)
    shared = can.Bus(interface="virtual", channel=channel)
    views = split_bus(shared, 2)
    yield daemon, views
    for bus in (*views, shared, daemon):
        bus.shutdown()


def frame(cob: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def drain(bus: can.BusABC) -> list[int]:
    ids = []
    while (msg := bus.recv(0.0)) is not None:
        ids.append(msg.arbitration_id)
    return ids


def test_every_view_gets_every_frame_in_order(buses):
    daemon, (left, right) = buses
    for cob in (0x080, 0x201, 0x202):
        daemon.send(frame(cob))
    assert drain(left) == [0x080, 0x201, 0x202]
    assert drain(right) == [0x080, 0x201, 0x202]


def test_a_frame_after_the_first_views_read_waits_for_the_next_step_for_both(buses):
    """The race of two handles: a SYNC between the left drive's read and the right drive's."""
    daemon, (left, right) = buses
    daemon.send(frame(0x201))
    assert drain(left) == [0x201]
    daemon.send(frame(0x080))  # arrives while the left drive is done for this step
    assert drain(right) == [0x201]
    assert drain(left) == [0x080]  # the next step: both see it
    assert drain(right) == [0x080]


def test_views_send_on_the_shared_handle(buses):
    daemon, (left, right) = buses
    left.send(frame(0x181, b"\x01"))
    right.send(frame(0x182, b"\x02"))
    assert [(m.arbitration_id, bytes(m.data)) for m in (daemon.recv(1.0), daemon.recv(1.0))] \
        == [(0x181, b"\x01"), (0x182, b"\x02")]


def test_needs_a_view():
    with can.Bus(interface="virtual", channel="unused") as bus, pytest.raises(ValueError):
        split_bus(bus, 0)

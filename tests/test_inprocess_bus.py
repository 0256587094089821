"""InProcessBus: python-can's `virtual` bus, on the same channels, without the deep copy."""

from __future__ import annotations

import threading
import time
import uuid

import can
import pytest
from can.interfaces.virtual import channels

from sim.hardware.inprocess_bus import InProcessBus


@pytest.fixture
def channel() -> str:
    return f"crawlerd-test-inprocess-{uuid.uuid4()}"


def test_frames_cross_between_it_and_plain_virtual_handles_both_ways(channel):
    with InProcessBus(channel) as fast, can.Bus(interface="virtual", channel=channel) as plain:
        fast.send(can.Message(arbitration_id=0x181, is_extended_id=False, data=b"\x01\x02"))
        plain.send(can.Message(arbitration_id=0x201, is_extended_id=False, data=b"\x03"))
        heard, got = plain.recv(1.0), fast.recv(1.0)
        assert (heard.arbitration_id, bytes(heard.data)) == (0x181, b"\x01\x02")
        assert (got.arbitration_id, bytes(got.data)) == (0x201, b"\x03")
        assert fast.recv(0.0) is None and plain.recv(0.0) is None  # no echo of its own


def test_every_receiver_gets_a_frame_of_its_own_with_every_field(channel):
    sender = InProcessBus(channel)
    receivers = [InProcessBus(channel), can.Bus(interface="virtual", channel=channel)]
    try:
        msg = can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, dlc=3,
                          data=bytearray(b"\xaa\xbb\xcc"), is_rx=False, timestamp=5.0)
        before = time.time()
        sender.send(msg)
        msg.data[0] = 0  # a sender that reuses its frame (drivers/canopen/drives.py does)
        got = [bus.recv(0.0) for bus in receivers]
        assert got[0] is not got[1] and got[0].data is not got[1].data
        got[0].data[1] = 0
        for frame in got:
            assert frame.arbitration_id == 0x1ABCDE and frame.is_extended_id
            assert frame.dlc == 3 and frame.is_rx and frame.channel == channel
            assert before <= frame.timestamp <= time.time()  # stamped on send, as VirtualBus
        assert bytes(got[1].data) == b"\xaa\xbb\xcc"
        remote = can.Message(arbitration_id=0x701, is_extended_id=False, is_remote_frame=True,
                             dlc=1)
        sender.send(remote)
        sender.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))
        assert all(bus.recv(0.0).is_remote_frame for bus in receivers)
        assert all(bus.recv(0.0).is_error_frame for bus in receivers)
    finally:
        for bus in (sender, *receivers):
            bus.shutdown()


def test_filters_and_blocking_receive_behave_as_busabc(channel):
    with InProcessBus(channel) as sender, InProcessBus(channel) as receiver:
        receiver.set_filters([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
        sender.send(can.Message(arbitration_id=0x182, is_extended_id=False))
        sender.send(can.Message(arbitration_id=0x181, is_extended_id=False))
        assert receiver.recv(0.1).arbitration_id == 0x181
        receiver.set_filters(None)
        threading.Timer(0.05, sender.send,
                        [can.Message(arbitration_id=0x7, is_extended_id=False)]).start()
        started = time.monotonic()
        assert receiver.recv(2.0).arbitration_id == 0x7
        assert time.monotonic() - started < 1.0
        started = time.monotonic()
        assert receiver.recv(0.05) is None
        assert time.monotonic() - started >= 0.04


def test_shut_down_it_leaves_the_channel_and_refuses_to_send(channel):
    bus = InProcessBus(channel)
    bus.shutdown()
    assert channel not in channels
    with pytest.raises(can.CanOperationError):
        bus.send(can.Message(arbitration_id=1))
    with pytest.raises(ValueError):
        InProcessBus(channel, rx_queue_size=4)

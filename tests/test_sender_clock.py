"""Sender-clock mapping: windowed minimum of (arrival − sender), and its rejections."""

from __future__ import annotations

import random

import pytest

from drivers.mavlink.sender_clock import Rejected, SenderClock

BOOT = 1234.5  # our clock read 1234.5 s when the sender booted: true offset


def test_mapped_time_tracks_the_least_delayed_message_and_never_exceeds_arrival():
    rng = random.Random(1)
    clock = SenderClock()
    for i in range(2000):  # 20 s of 100 Hz messages, 2 ms floor latency, up to 40 ms jitter
        sender = 0.01 * i
        arrival = BOOT + sender + 0.002 + rng.expovariate(1 / 0.01) * (rng.random() < 0.5)
        t = clock.to_local("imu", sender, min(arrival, BOOT + sender + 0.042))
        assert t <= arrival
        if i > 50:
            assert t - (BOOT + sender) == pytest.approx(0.002, abs=1e-9)


def test_a_late_stamped_stream_keeps_its_latency_when_another_stream_fixes_the_offset():
    clock = SenderClock()
    for i in range(100):
        clock.to_local("imu", 0.01 * i, BOOT + 0.01 * i + 0.001)
    # a GNSS fix valid at sender time 0.9 arrives 0.15 s later, at our 1235.55
    t = clock.to_local("gps", 0.9, BOOT + 1.05)
    assert t == pytest.approx(BOOT + 0.9 + 0.001)


def test_backwards_and_repeated_sender_times_are_rejected_per_stream():
    clock = SenderClock()
    clock.to_local("a", 5.0, BOOT + 5.0)
    with pytest.raises(Rejected, match="time_backwards"):
        clock.to_local("a", 4.0, BOOT + 5.1)
    with pytest.raises(Rejected, match="time_repeated"):
        clock.to_local("a", 5.0, BOOT + 5.1)
    assert clock.to_local("b", 4.99, BOOT + 5.1) <= BOOT + 5.1  # another stream may lag


def test_a_single_forward_glitch_is_rejected_and_does_not_poison_the_minimum():
    clock = SenderClock()
    for i in range(300):
        clock.to_local("imu", 0.01 * i, BOOT + 0.01 * i + 0.001)
    with pytest.raises(Rejected, match="time_jump"):
        clock.to_local("imu", 100.0, BOOT + 3.001)
    t = clock.to_local("imu", 3.0, BOOT + 3.002)
    assert t == pytest.approx(BOOT + 3.001)


def test_stale_messages_are_rejected_without_resetting_the_model():
    clock = SenderClock()
    for i in range(300):
        clock.to_local("imu", 0.01 * i, BOOT + 0.01 * i)
    for i in range(50):  # a 5 s backlog flushed after a stall
        with pytest.raises(Rejected, match="stale"):
            clock.to_local("gps", 0.1 * i, BOOT + 8.0)
    assert clock.resyncs == 0


def test_a_sender_reboot_ends_in_a_resync_onto_the_new_boot_time():
    clock = SenderClock(resync_after=5)
    for i in range(300):
        clock.to_local("imu", 0.01 * i, BOOT + 0.01 * i)
    reboot = BOOT + 10.0
    rejected = 0
    for i in range(10):
        try:
            t = clock.to_local("imu", 0.01 * i, reboot + 0.01 * i)
        except Rejected:
            rejected += 1
    assert rejected == 4
    assert clock.resyncs == 1
    assert t == pytest.approx(reboot + 0.09)


def test_warmup_accepts_a_backlog_that_lowers_the_minimum():
    """Queued messages read in one poll share one arrival time; none must be rejected."""
    clock = SenderClock()
    arrival = BOOT + 0.5
    times = [clock.to_local("imu", 0.01 * i, arrival) for i in range(50)]
    assert all(t <= arrival for t in times)
    assert clock.offset_s == pytest.approx(arrival - 0.49)

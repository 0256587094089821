"""The decoder's HIGHRES_IMU fast path (drivers/mavlink/decode.py decode_highres_imu) gives
what pymavlink's decode gives: the same samples, the same counters, the same refusals, for
frames as a flight controller sends them and for the same frames damaged."""

import math
import random
import struct

from drivers.mavlink.decode import HIGHRES_FAST_PATH, DecoderConfig, MavlinkDecoder
from drivers.mavlink.wire import mavlink

FLOATS = (0.0, -0.0, 1e-45, 3.4e38, -3.4e38, math.inf, -math.inf, math.nan)


def f32(rng: random.Random) -> float:
    """A float32 value: mostly plausible readings, sometimes an extreme or a NaN."""
    value = rng.choice(FLOATS) if rng.random() < 0.1 else rng.gauss(0.0, 5.0)
    return struct.unpack("<f", struct.pack("<f", value))[0]


def highres_frames(seed: int, n: int) -> list[bytes]:
    rng = random.Random(seed)
    packers = {(s, c): mavlink.MAVLink(None, srcSystem=s, srcComponent=c)
               for s in (1, 2) for c in (1, 200)}
    out = []
    t_us = 1_000_000
    for _ in range(n):
        t_us += rng.choice((5000, 5000, 5000, 0, -3000, 2_000_000))  # repeats, steps back, jumps
        mav = packers[rng.choice(list(packers))]
        if rng.random() < 0.05:
            mav.seq = rng.randrange(256)  # lost messages
        msg = mav.highres_imu_encode(
            max(t_us, 0), *(f32(rng) for _ in range(13)),
            rng.choice((0x3F, 0x3F, 0x3F, 0x1FFF, 0, 0x20, 0x01, 0x04)),
            rng.choice((0, 0, 0, 1)))  # a zero id is trimmed off the wire (MAVLink 2)
        frame = bytearray(msg.pack(mav))
        if rng.random() < 0.15:  # a flipped bit anywhere: a bad CRC, or a wrong length or id
            i = rng.randrange(len(frame))
            frame[i] ^= 1 << rng.randrange(8)
        out.append(bytes(frame))
    return out


def decode_all(frames: list[bytes], fast: bool, config: DecoderConfig) -> tuple:
    decoder = MavlinkDecoder(config=config)
    if not fast:
        decoder.fast_ids = frozenset()
    samples = [decoder.feed(frame, 10.0 + i * 0.005) for i, frame in enumerate(frames)]
    return repr(samples), decoder.stats


def test_the_fast_path_is_on_for_highres_imu():
    assert HIGHRES_FAST_PATH
    assert MavlinkDecoder().fast_ids == {mavlink.MAVLINK_MSG_ID_HIGHRES_IMU}


def test_fast_and_pymavlink_decode_agree_sample_for_sample_and_count_for_count():
    frames = highres_frames(1, 3000)
    for config in (DecoderConfig(), DecoderConfig(system_id=1, imu_id=1),
                   DecoderConfig(imu_message="scaled_imu")):
        assert decode_all(frames, True, config) == decode_all(frames, False, config)
    stats = decode_all(frames, True, DecoderConfig())[1]  # every kind of outcome was exercised
    assert stats["imu"] > 500 and stats["bad_data"] > 100 and stats["nonfinite"] > 50
    assert stats["seq_lost"] and stats["imu_not_updated"] and stats["time_jump"]

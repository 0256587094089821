"""CiA 402 pure layer: statusword states, enable walk, PDO payloads, units, limits."""

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.canopen import cia402
from drivers.canopen.cia402 import DriveUnits, State, Verdict

# The state table of reference/protocols.md, written out independently of the module.
PROTOCOL_STATES = [
    (State.SWITCH_ON_DISABLED, 0x004F, 0x0040),
    (State.READY_TO_SWITCH_ON, 0x006F, 0x0021),
    (State.SWITCHED_ON, 0x006F, 0x0023),
    (State.OPERATION_ENABLED, 0x006F, 0x0027),
    (State.QUICK_STOP_ACTIVE, 0x006F, 0x0007),
    (State.FAULT_REACTION_ACTIVE, 0x004F, 0x000F),
    (State.FAULT, 0x004F, 0x0008),
]

I32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
UNITS = DriveUnits(counts_per_rev=4096, gear_ratio=20, sprocket_radius_m=0.1)


@pytest.mark.parametrize(("state", "mask", "value"), PROTOCOL_STATES)
@given(noise=st.integers(min_value=0, max_value=0xFFFF))
def test_statusword_decodes_every_state_whatever_the_dont_care_bits(state, mask, value, noise):
    statusword = value | (noise & ~mask & 0xFFFF)
    assert cia402.decode_statusword(statusword) is state


@pytest.mark.parametrize(("statusword", "state"), [
    (0x0250, State.SWITCH_ON_DISABLED),  # as drives send them: remote, voltage bits set
    (0x0231, State.READY_TO_SWITCH_ON),
    (0x0233, State.SWITCHED_ON),
    (0x0637, State.OPERATION_ENABLED),
    (0x0217, State.QUICK_STOP_ACTIVE),
    (0x021F, State.FAULT_REACTION_ACTIVE),
    (0x0218, State.FAULT),
    (0x0200, State.NOT_READY_TO_SWITCH_ON),
    (0x0003, State.UNKNOWN),  # switched on without ready to switch on: no state
])
def test_statusword_examples(statusword, state):
    assert cia402.decode_statusword(statusword) is state


@pytest.mark.parametrize(("state", "last", "command"), [
    (State.SWITCH_ON_DISABLED, 0x00, cia402.CW_SHUTDOWN),
    (State.READY_TO_SWITCH_ON, 0x06, cia402.CW_SWITCH_ON),
    (State.SWITCHED_ON, 0x07, cia402.CW_ENABLE_OPERATION),
    (State.OPERATION_ENABLED, 0x0F, None),
    (State.QUICK_STOP_ACTIVE, 0x0F, cia402.CW_DISABLE_VOLTAGE),
    (State.FAULT, 0x00, cia402.CW_FAULT_RESET),
    (State.FAULT, 0x80, cia402.CW_DISABLE_VOLTAGE),  # re-arm the rising edge
    (State.FAULT_REACTION_ACTIVE, 0x0F, cia402.CW_DISABLE_VOLTAGE),
    (State.UNKNOWN, 0x0F, cia402.CW_DISABLE_VOLTAGE),
])
def test_enable_walk_commands(state, last, command):
    assert cia402.next_enable_command(state, last) == command


def test_controlword_constants_match_the_protocol():
    assert (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION) == (6, 7, 15)
    assert (cia402.CW_DISABLE_VOLTAGE, cia402.CW_QUICK_STOP, cia402.CW_FAULT_RESET) == (0, 2, 128)


def test_rpdo1_bytes_on_the_wire():
    # controlword 0x000F, target -52152 counts/s = 0xFFFF3448, little-endian.
    assert cia402.RPDO1.pack(0x000F, -52152) == bytes.fromhex("0f004834ffff")


def test_mappings_agree_with_the_payload_structs():
    assert cia402.RPDO1_MAPPING == (0x60400010, 0x60FF0020)
    assert cia402.TPDO1_MAPPING == (0x606C0020, 0x60640020)
    assert cia402.TPDO2_MAPPING == (0x60410010,)
    for mapping, layout in ((cia402.RPDO1_MAPPING, cia402.RPDO1),
                            (cia402.TPDO1_MAPPING, cia402.TPDO1),
                            (cia402.TPDO2_MAPPING, cia402.TPDO2)):
        assert sum(entry & 0xFF for entry in mapping) == 8 * layout.size


@given(velocity=I32, position=I32)
def test_tpdo1_round_trip(velocity, position):
    decoded = cia402.decode_tpdo1(struct.pack("<ii", velocity, position), 2**31)
    assert decoded == (velocity, position)


@given(data=st.binary(max_size=8), limit=st.floats(0, 2**31))
def test_tpdo1_any_bytes_decode_or_reject_never_raise(data, limit):
    decoded = cia402.decode_tpdo1(data, limit)
    if len(data) != 8:
        assert decoded is None
    else:
        velocity = struct.unpack("<i", data[:4])[0]
        assert (decoded is None) == (abs(velocity) > limit)


@given(data=st.binary(max_size=8))
def test_tpdo2_any_bytes_decode_or_reject_never_raise(data):
    decoded = cia402.decode_tpdo2(data)
    assert decoded == (struct.unpack("<H", data)[0] if len(data) == 2 else None)


def test_units_one_sprocket_turn():
    # 4096 counts/rev · 20:1 = 81920 counts per sprocket turn = 2π · 0.1 m of belt.
    turn_m = 2 * math.pi * 0.1
    assert cia402.speed_to_counts(turn_m, UNITS) == 81920
    assert cia402.counts_to_m(81920, UNITS) == pytest.approx(turn_m)
    assert cia402.accel_to_counts(turn_m, UNITS) == 81920


def test_inverted_drive_sends_negative_counts_for_forward_belt_speed():
    mirrored = DriveUnits(4096, 20, 0.1, invert=True)
    assert cia402.speed_to_counts(0.5, mirrored) == -cia402.speed_to_counts(0.5, UNITS) < 0
    assert cia402.counts_to_m(-81920, mirrored) == pytest.approx(2 * math.pi * 0.1)
    assert cia402.accel_to_counts(1.0, mirrored) == cia402.accel_to_counts(1.0, UNITS) > 0


@pytest.mark.parametrize("bad", [
    {"counts_per_rev": 0}, {"gear_ratio": -1}, {"sprocket_radius_m": math.nan},
    {"max_speed_mps": math.inf}, {"max_speed_mps": 1e5},
])
def test_units_reject_nonsense(bad):
    with pytest.raises(ValueError):
        DriveUnits(**{"counts_per_rev": 4096, "gear_ratio": 20, "sprocket_radius_m": 0.1, **bad})


@pytest.mark.parametrize(("speed", "expected"), [
    (1.5, (1.5, Verdict.OK)),
    (-2.0, (-2.0, Verdict.OK)),
    (3.0, (2.0, Verdict.CLAMPED)),
    (-1e300, (-2.0, Verdict.CLAMPED)),
    (math.nan, (0.0, Verdict.REJECTED)),
    (math.inf, (0.0, Verdict.REJECTED)),
    (-math.inf, (0.0, Verdict.REJECTED)),
])
def test_limit_speed(speed, expected):
    assert cia402.limit_speed(speed, 2.0) == expected


@given(old=I32, step=st.integers(-(2**30), 2**30))
def test_position_delta_across_the_int32_wrap(old, step):
    new = cia402.wrap_i32(old + step)
    assert -(2**31) <= new < 2**31
    assert cia402.delta_i32(new, old) == step

"""Bad input, property-based (issue 5, item 4): random CAN frames with every DLC on our
identifiers and others, garbage and mutated MAVLink, NaN/Inf/huge values in every numeric
field and sample, timestamps that go backwards or jump, mutated config files.

Nothing raises out of a decoder, a poll or a cycle; every setpoint that reaches the bus is
finite and within limits; every rejection is counted. The invariants live in
tests/bad_input.py (the fuzz runner, tests/fuzz.py, checks the same ones at volume).

Budget: these tests take well under a minute; CI (env CI set) derandomizes them, and
BAD_INPUT_EXAMPLES scales the number of examples for a longer local search.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import re
import threading
import time
from pathlib import Path

import can
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.config.yamlconf import ConfigError
from daemon.core.kinematics import ModelLimits
from daemon.estimation.ekf import VirtualModelFilter
from drivers.canopen.drives import CanopenTrackDrives
from drivers.mavlink.decode import DecoderConfig, MavlinkDecoder
from drivers.ports.drives import DriveError
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample, Pose, TrackSample
from tests import bad_input as bi
from tests import fuzz
from tests.manual_clock import ManualClock

SCALE = float(os.environ.get("BAD_INPUT_EXAMPLES", "1"))


def budget(examples: int) -> settings:
    return settings(max_examples=max(1, round(examples * SCALE)), deadline=None,
                    derandomize=bool(os.environ.get("CI")),
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


# ---- strategies -----------------------------------------------------------------------------

any_float = st.floats(allow_nan=True, allow_infinity=True)
huge_or_special = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-308, 0.0])
wild = st.one_of(any_float, huge_or_special, st.floats(-10.0, 10.0))


#: Sample fields the estimator does not read: a garbage value there is no reason to refuse
#: the sample (GnssFix.satellites goes to the ground station only).
UNREAD = frozenset({"satellites"})


def wild_sample(cls: type) -> st.SearchStrategy:
    """A port sample with every field, defaults included, drawn from `wild`."""
    return st.builds(cls, **{f.name: wild for f in dataclasses.fields(cls)})
float32 = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                    st.sampled_from(bi.FLOAT_EXTREMES))


def c_value(ctype: str) -> st.SearchStrategy:
    if ctype == "float":
        return float32
    lo, hi = bi.INT_RANGES[ctype]
    return st.one_of(st.sampled_from([lo, hi, 0, 1]), st.integers(lo, hi))


ANY_ID = st.one_of(st.sampled_from(bi.OUR_IDS), st.integers(0, 0x7FF))
OUR_ID = st.sampled_from(bi.OUR_IDS)


@st.composite
def can_frames(draw, ids=ANY_ID):
    """Any frame: our COB-IDs or any other, every DLC 0..8 (and FD lengths), remote, error
    and extended frames."""
    arbitration_id = draw(ids)
    extended = draw(st.booleans()) and draw(st.booleans())
    if extended:
        arbitration_id |= draw(st.integers(0, 0x1FFFFFFF)) & ~0x7FF
    dlc = draw(st.integers(0, 8))
    data = draw(st.one_of(st.binary(min_size=dlc, max_size=dlc),
                          st.binary(min_size=9, max_size=64)))
    kind = draw(st.sampled_from(["data"] * 6 + ["remote", "error"]))
    if kind == "remote":
        data = b""
    return bi.frame(arbitration_id, data, extended=extended, remote=kind == "remote",
                    error=kind == "error")


@st.composite
def sensor_message(draw):
    """A sensor message with every field drawn from its type's range and extremes."""
    msg = draw(st.sampled_from(bi.SENSOR_MESSAGES))
    return msg, {f: draw(c_value(t)) for f, t in bi.message_fields(msg)}


# ---- CAN -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def drives_on_a_bus():
    channel = f"crawlerd-bad-frames-{os.getpid()}"
    bus, sender = (can.Bus(interface="virtual", channel=channel) for _ in range(2))
    units = bi.drive_units()
    drives = CanopenTrackDrives(bus, bi.LEFT, bi.RIGHT, *units, ManualClock(),
                                **bi.drive_settings())
    yield drives, sender, units
    bus.shutdown()
    sender.shutdown()


@budget(300)
@given(frames=st.lists(can_frames(), max_size=40),
       setpoint=st.tuples(wild, wild))
def test_any_frame_off_the_bus_is_counted_once_and_never_raises(drives_on_a_bus, frames,
                                                                 setpoint):
    """Through the real virtual bus into poll(): each of our frames is counted exactly once,
    as accepted or as rejected by its DLC, remote bit or plausibility; foreign ones are not
    counted; and the setpoint sent after it is still finite and within the speed limit."""
    drives, sender, units = drives_on_a_bus
    before = drives.status()
    for msg in frames:
        sender.send(msg)
    for _ in range(len(frames) // 64 + 2):
        drives.poll()
    after = drives.status()
    for node, side in ((bi.LEFT, "left"), (bi.RIGHT, "right")):
        limit = units[bi.NODES.index(node)].feedback_limit_counts
        verdicts = [bi.expected_verdict(m, limit) for m in frames
                    if m.arbitration_id & 0x7F == node]
        was, now = getattr(before, side), getattr(after, side)
        assert now.rejected - was.rejected == verdicts.count("rejected")
        assert now.frames_rx - was.frames_rx == verdicts.count("accepted")
    left, right = setpoint
    drives.send(CrawlerSetpoint(left_mps=left, right_mps=right))
    wire = bi.WireCheck(units, step=math.inf)
    wire.drain(sender)
    assert wire.frames == 2 and wire.outside == []


@pytest.fixture(scope="module")
def loop_rig():
    rig = bi.make_loop_rig()
    yield rig
    rig.close()


@st.composite
def cycle_input(draw):
    """One cycle's worth of trouble: frames on the daemon's identifiers (garbage, or well
    formed with any velocity and position), statuswords, made-up samples, clock jumps."""
    frames = draw(st.lists(can_frames(ids=OUR_ID), max_size=3))
    for node in draw(st.lists(st.sampled_from(bi.NODES), max_size=2)):
        velocity = draw(st.integers(-(2**31), 2**31 - 1) | st.integers(-20000, 20000))
        position = draw(st.integers(-(2**31), 2**31 - 1))
        frames.append(bi.frame(bi.COB_TPDO1 + node, velocity.to_bytes(4, "little", signed=True)
                               + position.to_bytes(4, "little", signed=True)))
    samples = draw(st.lists(st.one_of(
        wild_sample(ImuSample),
        wild_sample(GnssFix)), max_size=2))
    dt = draw(st.sampled_from([bi.PERIOD_S] * 8 + [0.0, 0.05, 3.0]))
    track = draw(st.none() | st.none() | wild_sample(TrackSample))
    return frames, samples, dt, track


@budget(100)
@given(cycles=st.lists(cycle_input(), min_size=1, max_size=30))
def test_garbage_into_the_running_loop_never_puts_a_setpoint_outside_limits(loop_rig, cycles):
    """The brought-up loop against emulated drives, with garbage frames and made-up samples
    (IMU, GNSS and track samples with NaN, ±Inf, 1e308, any time of validity) each cycle: no
    cycle raises, every RPDO1 on the wire is within ±max_speed and max_accel·period of the
    last, and the drives and the estimator count what they refused. A garbage statusword
    quick-stops a drive for good, so the rig is brought up again when that happened."""
    rig = loop_rig
    if rig.latched():
        rig.bring_up()
    status = rig.drives.status()
    rejected = status.left.rejected + status.right.rejected
    limit = max(u.feedback_limit_counts for u in rig.wire.units)
    malformed = 0
    refused = rig.loop.estimator.inputs_rejected
    for frames, samples, dt, track in cycles:
        malformed += [bi.expected_verdict(m, limit) for m in frames].count("rejected")
        rig.sensors.queued.extend(samples)
        rig.cycle(frames, dt, track)
    for _ in range(20):  # and it keeps running afterwards
        rig.cycle()
    assert rig.wire.outside == []
    assert rig.setpoints_outside == 0
    status = rig.drives.status()
    assert status.left.rejected + status.right.rejected - rejected >= malformed
    nonfinite_tracks = sum(1 for *_, track in cycles if track is not None
                           and not all(map(math.isfinite, (getattr(track, f)
                                                           for f in track.__slots__))))
    assert rig.loop.estimator.inputs_rejected - refused >= nonfinite_tracks


# ---- MAVLink -------------------------------------------------------------------------------

T0 = 1000.0
CFG = DecoderConfig()


def feed_checked(dec: MavlinkDecoder, data: bytes, arrival_s: float, datagram: bool = True
                 ) -> list:
    out = dec.feed(data, arrival_s, datagram)
    for sample in out:
        bi.check_sample(sample, arrival_s, dec.config)
    return out


@st.composite
def mutated_stream(draw):
    """Valid frames with bytes flipped, cut, dropped, duplicated, or spliced into each other."""
    mav = bi.packer(draw(st.integers(1, 3)))
    frames = [bi.pack(mav, *draw(sensor_message())) for _ in range(draw(st.integers(1, 4)))]
    data = bytearray(b"".join(frames))
    for _ in range(draw(st.integers(0, 6))):
        op = draw(st.sampled_from(["flip", "cut", "drop", "dup", "splice", "insert"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[i] ^= draw(st.integers(1, 255))
        elif op == "cut":
            del data[i:]
        elif op == "drop":
            del data[i:i + draw(st.integers(1, 8))]
        elif op == "dup":
            data[i:i] = data[i:i + draw(st.integers(1, 16))]
        elif op == "splice":
            data[i:i] = draw(st.sampled_from(frames))[:draw(st.integers(0, 60))]
        else:
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
    return bytes(data)


@budget(200)
@given(pieces=st.lists(mutated_stream(), min_size=1, max_size=4), datagram=st.booleans(),
       source=st.sampled_from(["gps_raw_int", "global_position_int"]),
       imu=st.sampled_from(["highres_imu", "scaled_imu", "raw_imu"]))
def test_mutated_mavlink_never_raises_and_every_message_is_accounted_for(pieces, datagram,
                                                                         source, imu):
    dec = bi.decoder(source, imu)
    for i, data in enumerate(pieces):
        feed_checked(dec, data, T0 + 0.01 * i, datagram)
    bi.check_decoder_accounting(dec)


@budget(250)
@given(messages=st.lists(sensor_message(), min_size=1, max_size=6),
       source=st.sampled_from(["gps_raw_int", "global_position_int"]),
       imu=st.sampled_from(["highres_imu", "scaled_imu", "raw_imu"]))
def test_extreme_field_values_are_rejected_or_decode_to_finite_samples(messages, source, imu):
    """Every numeric field of every message we read at its type's limits, NaN, ±Inf or any
    float32: a sample that comes out is finite and in range, the rest is counted."""
    dec = bi.decoder(source, imu)
    mav = bi.packer()
    for i, (name, values) in enumerate(messages):
        feed_checked(dec, bi.pack(mav, name, values), T0 + 0.01 * i)
    bi.check_decoder_accounting(dec)
    assert dec.stats["messages"] == len(messages)


TIME_STEP_US = st.one_of(st.integers(1, 20_000), st.integers(-(10**7), 0),
                         st.integers(10**6, 10**13), st.sampled_from([0]))


@budget(300)
@given(steps=st.lists(st.tuples(TIME_STEP_US, st.floats(0.0, 2.0)), min_size=2, max_size=60),
       start_us=st.sampled_from([1, 10**9, 1_700_000_000 * 10**6, 2**64 - 10**8]),
       name=st.sampled_from(["HIGHRES_IMU", "GPS_RAW_INT", "ATTITUDE"]))
def test_sender_time_going_backwards_or_jumping_is_counted_and_never_reaches_a_sample(
        steps, start_us, name):
    """A sender clock that repeats, runs backwards, stops at zero or jumps (also past 2^32 ms
    or 2^64 µs): samples keep a time of validity that never decreases and never lies after
    their arrival; each refused timestamp is counted."""
    dec = bi.decoder()
    mav = bi.packer()
    fields = dict(bi.message_fields(name))
    time_field = "time_usec" if "time_usec" in fields else "time_boot_ms"
    lo, hi = bi.INT_RANGES[fields[time_field]]
    values = {"HIGHRES_IMU": {"xacc": 0.1, "yacc": 0.0, "zacc": -9.8, "zgyro": 0.1,
                              "fields_updated": 0x3F, "id": 0},
              "GPS_RAW_INT": {"fix_type": 3, "lat": 455_017_000, "lon": -735_673_000,
                              "alt": 1000, "eph": 100, "vel": 50, "cog": 9000, "h_acc": 500},
              "ATTITUDE": {}}[name]
    sender, arrival = start_us, T0
    last_t: float | None = None
    for step_us, gap_s in steps:
        sender = min(max(sender + step_us, lo), hi)
        arrival += gap_s
        base = dict.fromkeys(fields, 0) | values
        base[time_field] = sender if time_field == "time_usec" else sender % (hi + 1)
        for sample in feed_checked(dec, bi.pack(mav, name, base), arrival):
            if base[time_field] == 0:
                continue  # no sender time: stamped with its arrival, counted time_missing
            assert last_t is None or sample.t_s >= last_t - 1e-9  # float rounding
            last_t = sample.t_s
    bi.check_decoder_accounting(dec)


# ---- estimator --------------------------------------------------------------------------

def make_filter(t0: float = 0.0) -> VirtualModelFilter:
    c = bi.CONFIG
    return VirtualModelFilter(c.estimator.filter.resolve(),
                              ModelLimits(c.vehicle.tread_m, c.vehicle.track_length_m),
                              c.estimator.imu.resolve(), c.loop.period_s, t0,
                              Pose(x_m=0.0, y_m=0.0, theta_rad=0.0))


@budget(300)
@given(inputs=st.lists(st.tuples(
    st.one_of(st.floats(0.0, 0.01), st.sampled_from([0.0, 5.0, 3600.0, 1e9])),
    wild_sample(TrackSample),
    st.none() | wild_sample(ImuSample),
    st.none() | wild_sample(GnssFix)),
    min_size=1, max_size=40))
def test_estimator_steps_through_nonfinite_huge_and_out_of_order_samples(inputs):
    """NaN, ±Inf and 1e308 in every sample field, times of validity anywhere: step() returns
    a finite estimate every time, and what it refused is counted."""
    est = make_filter()
    t = 0.0
    for dt, track, imu, fix in inputs:
        t += dt
        estimate = est.step(t, track, imu, fix)
        pose = estimate.pose
        assert estimate.t_s == t
        assert all(map(math.isfinite, (pose.x_m, pose.y_m, pose.theta_rad))), estimate
    unusable = sum(1 for _, track, imu, fix in inputs for s in (track, imu, fix)
                   if s is not None and not all(map(math.isfinite, (getattr(s, f)
                                                                  for f in s.__slots__
                                                                  if f not in UNREAD))))
    assert est.inputs_rejected >= unusable


# ---- config ------------------------------------------------------------------------------

DEFAULT = config_dir() / "default.yaml"
DEFAULT_TEXT = DEFAULT.read_text()
WHERE = re.compile(r"^(?P<file>[^:\n]+\.yaml)(:(?P<line>\d+))?: ", re.MULTILINE)
YAML_CHARS = st.sampled_from([*":-[]{},&*!|>'\"%@`#?\t\n ~.0123456789eE+", "\x00", "\ufeff", "é",
                              "<<", "!!set", "!!binary", "*a", "&a"])


@pytest.fixture(scope="module")
def config_file(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cfg") / "crawlerd.yaml"


def assert_refused_cleanly(path: Path) -> None:
    """load_config either accepts the file or raises ConfigError naming the file (and the
    line and key where there is one), never any other exception; and what it accepts, the
    daemon can build its parts from (as Daemon and Daemon.run do)."""
    try:
        config = load_config(path)
    except ConfigError as exc:
        message = str(exc)
        assert WHERE.match(message) and message.startswith(str(path)), message
        return
    build_parts(config)


def build_parts(c) -> None:
    vmax = c.limits.max_speed_mps
    c.drives.units("left", vmax), c.drives.units("right", vmax)
    c.drives.heartbeat.resolve(), c.drives.ramps.resolve(), c.limits.resolve()
    c.estimator.filter.resolve(), c.estimator.imu.resolve(), c.estimator.direct.resolve()
    gains = c.controller.gains.resolve()
    assert all(map(math.isfinite, (gains.kx, gains.ky, gains.ktheta))), gains
    c.controller.pure_pursuit.resolve(), c.controller.fixed_icr.resolve()


@st.composite
def text_mutation(draw):
    text = DEFAULT_TEXT
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        op = draw(st.sampled_from(["insert", "delete", "replace", "swap_lines"]))
        if op == "insert":
            text = text[:i] + "".join(draw(st.lists(YAML_CHARS, min_size=1, max_size=4))) \
                + text[i:]
        elif op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 20)):]
        elif op == "replace":
            text = text[:i] + draw(st.text(max_size=6)) + text[i + draw(st.integers(1, 6)):]
        else:
            lines = text.splitlines(keepends=True)
            j, k = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            lines[j], lines[k] = lines[k], lines[j]
            text = "".join(lines)
    return text


@budget(300)
@given(text=text_mutation())
def test_mutated_config_text_is_loaded_or_refused_with_a_config_error(config_file, text):
    path = config_file
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    assert_refused_cleanly(path)


def leaves(data: object, loc: tuple = ()) -> list[tuple]:
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in leaves(v, (*loc, k))] or [loc]
    return [loc]


DEFAULT_DATA = yaml.safe_load(DEFAULT_TEXT)
LEAVES = leaves(DEFAULT_DATA)
yaml_value = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), any_float, st.text(max_size=10),
              st.sampled_from([10**400, -(10**30), 1e-320, "1e999", "nan", "", "0x10", 2**24,
                               1e12, 1e200, 1e-200])),
    lambda children: st.lists(children, max_size=3)
    | st.dictionaries(st.text(max_size=5), children, max_size=3),
    max_leaves=6)


@budget(250)
@given(changes=st.lists(st.tuples(st.sampled_from(LEAVES), yaml_value), min_size=1,
                        max_size=3))
def test_mutated_config_values_are_loaded_or_refused_naming_the_key(config_file, changes):
    data = yaml.safe_load(DEFAULT_TEXT)
    for loc, value in changes:
        node = data
        for key in loc[:-1]:
            node = node[key]
        node[loc[-1]] = value
    path = config_file
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    assert_refused_cleanly(path)


# ---- the fuzz run (make fuzz), whole ---------------------------------------------------------

@pytest.mark.slow
def test_a_million_random_frames_and_messages_crash_nothing_and_leave_no_setpoint_unchecked():
    """tests/fuzz.py at its default size (about 20 s here); CRAWLERD_FUZZ_FRAMES changes it."""
    frames = int(os.environ.get("CRAWLERD_FUZZ_FRAMES", "1000000"))
    fig = fuzz.run(frames, mavlink_share=0.3, loop_cycles=20_000, seed=1, bus_every=20)
    assert (fig.crashes, fig.setpoints_outside, fig.bad_samples, fig.miscounted) == (0, 0, 0, 0), \
        fig.problems
    assert fig.can_frames + fig.mavlink_messages >= frames
    assert fig.can_rejected_counted == fig.can_rejected_expected > 0
    assert fig.mavlink_rejected_counted > 0 and fig.mavlink_samples > 0
    assert fig.loop_setpoints_checked >= 2 * 20_000 and fig.loop_rejected_counted > 0


# ---- regressions: what the properties above found ------------------------------------------

@pytest.mark.parametrize(("text", "says"), [
    ("loop:\n  rate_hz:\n", ":2: loop.rate_hz = None"),  # an empty value raised ParserError
    ("loop:\n  rate_hz: 2001-99-99\n", ":2: loop.rate_hz: cannot read '2001-99-99'"),
    ("loop:\n  rate_hz: 1" + "0" * 5000 + "\n", ":2: loop.rate_hz: cannot read"),
    ("? [a, b]\n: 1\n", ":1: a key must be a name, not a sequence"),
    ("{a: 1}: 2\n", ":1: a key must be a name, not a mapping"),
    ("loop:\n  <<: {rate_hz: 100}\n", ":2: loop: cannot read '<<'"),
    ("loop: !!python/object:os.system x\n", ":1: loop: cannot read 'x'"),
    # libyaml's composer stops at its own depth limit; the Python one at the recursion limit
    ("a: " + "[" * 1000 + "]" * 1000 + "\n",
     ": not valid YAML: while increasing flow level" if yaml.__with_libyaml__
     else ": nested too deep"),
    ("a: &a [*a]\n", ": nested too deep (or a recursive alias)"),
])
def test_config_that_crashed_the_loader_is_refused_naming_the_line(tmp_path, text, says):
    path = tmp_path / "crawlerd.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as refused:
        load_config(path)
    assert str(refused.value).startswith(f"{path}{says}")


def test_drive_units_that_overflow_int32_are_refused_by_the_loader(tmp_path):
    """A config the loader took made DriveUnits raise ValueError when `crawlerd run` built
    the drives (found with counts_per_rev 8095823)."""
    path = tmp_path / "crawlerd.yaml"
    path.write_text(DEFAULT_TEXT.replace("counts_per_rev: 4096 ", "counts_per_rev: 8095823 "))
    with pytest.raises(ConfigError, match=r"crawlerd.yaml:\d+: drives = .*too fine"):
        load_config(path)


def test_config_that_is_not_utf8_is_refused(tmp_path):
    path = tmp_path / "crawlerd.yaml"
    path.write_bytes(b"loop:\n  rate_hz: \xff\n")
    with pytest.raises(ConfigError, match="not UTF-8 text"):
        load_config(path)


GOOD_TRACK = TrackSample(t_s=0.0, left_speed_mps=0.1, right_speed_mps=0.1, left_position_m=0.0,
                         right_position_m=0.0)


@pytest.mark.parametrize(("track", "imu", "fix"), [
    # belt travel of 6e307 m: an infinite heading, and math.cos raised
    (TrackSample(t_s=0.0, left_speed_mps=0.0, right_speed_mps=0.0, left_position_m=0.0,
                 right_position_m=6e307), None, None),
    # a NaN or far-future time of validity broke the history lookup (int() of NaN, inf)
    (GOOD_TRACK, None, GnssFix(t_s=math.nan, east_m=0.0, north_m=0.0, vel_east_mps=0.0,
                               vel_north_mps=0.0, sigma_m=1.0)),
    (GOOD_TRACK, None, GnssFix(t_s=1.8e305, east_m=0.0, north_m=0.0, vel_east_mps=0.0,
                               vel_north_mps=0.0, sigma_m=1.0)),
    # an IMU sample before any usable track sample indexed an empty history
    (TrackSample(t_s=0.0, left_speed_mps=math.nan, right_speed_mps=0.0),
     ImuSample(t_s=0.0, gyro_z_radps=0.0, accel_x_mps2=0.0, accel_y_mps2=0.0), None),
])
def test_samples_that_crashed_the_estimator_are_refused_and_counted(track, imu, fix):
    est = make_filter()
    est.step(0.0, GOOD_TRACK if fix is not None else track, None, None)
    estimate = est.step(0.001, track, imu, fix)
    assert math.isfinite(estimate.pose.theta_rad) and math.isfinite(estimate.pose.x_m)
    assert est.inputs_rejected + est.gnss_stale >= 1
    track = TrackSample(t_s=0.002, left_speed_mps=0.1, right_speed_mps=0.1,
                        left_position_m=0.0002, right_position_m=0.0002)
    good = est.step(0.002, track, None, None)
    assert math.isfinite(good.pose.x_m)


def test_a_stream_of_emcy_frames_keeps_the_drive_status_bounded(drives_on_a_bus):
    """canopen kept every EMCY since the last error reset in `active`: random EMCY frames
    grew it (and each status()) without bound."""
    drives, sender, _ = drives_on_a_bus
    for code in range(0x1000, 0x1000 + 300):
        sender.send(bi.frame(bi.COB_EMCY + bi.LEFT, code.to_bytes(2, "little") + bytes(6)))
        if code % 64 == 0:
            drives.poll()
    drives.poll()
    left = drives.status().left
    assert left.last_emcy_code == 0x1000 + 299
    assert len(left.active_emcy_codes) <= 16
    assert left.active_emcy_codes[-1] == 0x1000 + 299


def test_a_heartbeat_with_an_unknown_nmt_state_is_refused_and_bring_up_still_works():
    """Found by the fuzz run: a garbage heartbeat (state 0x4F) became canopen's NMT state of
    the node, and the next bring_up raised KeyError from canopen's NMT command logging."""
    rig = bi.make_loop_rig()
    try:
        before = rig.drives.status().left.rejected
        rig.cycle([bi.frame(bi.COB_HEARTBEAT + bi.LEFT, bytes([0x4F]))])
        assert rig.drives.status().left.rejected == before + 1
        rig.bring_up()
        assert rig.drives.status().left.state == "operation enabled"
    finally:
        rig.close()


def test_garbage_during_bring_up_ends_in_success_or_a_drive_error():
    """Random frames on the daemon's identifiers, half of them SDO responses nobody asked
    for, while bring_up blocks on SDO: it enables the drives or raises DriveError naming
    one, never anything else, and a clean bring-up afterwards works."""
    rig = bi.make_loop_rig()
    limit = max(u.feedback_limit_counts for u in rig.wire.units)
    stop = threading.Event()

    def inject(rng: random.Random) -> None:
        while not stop.is_set():
            msg = fuzz.random_frame(rng, bi.OUR_IDS, limit)
            if rng.random() < 0.5:
                msg = bi.frame(bi.COB_SDO_TX + rng.choice(bi.NODES), rng.randbytes(8))
            if msg.arbitration_id not in bi.EMULATOR_IDS:
                rig.inject.send(msg)
            time.sleep(0.0005)

    try:
        for seed in range(3):
            stop.clear()
            thread = threading.Thread(target=inject, args=(random.Random(seed),))
            thread.start()
            try:
                rig.bring_up()
            except DriveError:
                pass
            finally:
                stop.set()
                thread.join()
        rig.bring_up()
        assert rig.drives.status().left.state == "operation enabled"
    finally:
        rig.close()

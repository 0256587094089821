"""Fuzz run (issue 5, item 4): random CAN frames and MAVLink messages over the decoders, then
the closed loop under random input; prints its figures and exits 1 on any crash, any
setpoint outside limits, any bad sample or any miscounted rejection.

    python -m tests.fuzz --frames 1000000 [--seed 1] [--loop-cycles 20000] [--json FILE]

`--frames` counts CAN frames plus MAVLink messages; `--mavlink-share` of them are MAVLink.
- CAN: frames on our COB-IDs (TPDO1/TPDO2/EMCY/heartbeat/SDO response, both nodes) and
  random ones, every DLC 0..8, some remote, error, extended and FD frames, into a real
  CanopenTrackDrives: most straight into its receive path (`_on_message`, what poll() calls
  per frame), one in `--bus-every` over a python-can virtual bus and poll(). Every frame's
  verdict is predicted (tests/bad_input.expected_verdict), and the drives' `rejected` and
  `frames_rx` counters must match. Setpoints of any value (NaN, ±Inf, huge) are sent between
  bursts and the RPDO1 frames checked on the wire.
- MAVLink: a pool of valid frames (every numeric field sometimes at its type's extreme, NaN
  or ±Inf; sender times 5 ms apart that now and then repeat, step back, stop at 0 or jump),
  fed in order through fresh decoders, as datagrams and as a stream, with bytes flipped, cut,
  dropped, duplicated or spliced, and datagrams of random bytes. Each sample out is checked
  (finite, in range, not after its arrival), and each decoder's counters must account for
  every message it framed.
- Closed loop: the daemon's ControlLoop over real drives and two emulated ones
  (tests/bad_input.LoopRig), with garbage frames, wild but well-formed feedback, made-up
  IMU, GNSS and track samples (NaN, ±Inf, 1e308, any time), decoded mutated MAVLink and
  clock jumps; every RPDO1 the daemon sends is checked against ±max_speed and
  max_accel·period.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
import traceback
import uuid
from dataclasses import asdict, dataclass, field

import can

from drivers.canopen.drives import CanopenTrackDrives
from drivers.mavlink.decode import MavlinkDecoder
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample, TrackSample
from tests import bad_input as bi
from tests.manual_clock import ManualClock

DECODERS = (("gps_raw_int", "highres_imu"), ("global_position_int", "scaled_imu"),
            ("gps_raw_int", "raw_imu"))
REJECTIONS = tuple(k for k in bi.OUTCOMES if k not in ("gnss", "imu", "attitude", "heartbeat"))
SPECIAL = (math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0)
POOL_SIZE = 4000
POOL_STEP_S = 0.005  # sender time between two pool frames


@dataclass
class Figures:
    can_frames: int = 0
    can_frames_over_bus: int = 0
    can_rejected_counted: int = 0
    can_rejected_expected: int = 0
    can_setpoints_checked: int = 0
    mavlink_messages: int = 0  # pool frames and random datagrams fed (before mutation)
    mavlink_framed: int = 0  # what the parser made of them: messages, bad data, unknown ids
    mavlink_datagrams: int = 0
    mavlink_rejected_counted: int = 0
    mavlink_samples: int = 0
    loop_cycles: int = 0
    loop_frames: int = 0
    loop_samples: int = 0
    loop_bring_ups: int = 0
    loop_setpoints_checked: int = 0
    loop_rejected_counted: int = 0  # by the drives
    loop_estimator_rejected: int = 0  # samples the estimator refused
    crashes: int = 0
    setpoints_outside: int = 0
    bad_samples: int = 0
    miscounted: int = 0
    elapsed_s: float = 0.0
    problems: list[str] = field(default_factory=list)

    def problem(self, kind: str, what: str) -> None:
        setattr(self, kind, getattr(self, kind) + 1)
        if len(self.problems) < 20:
            self.problems.append(f"{kind}: {what}")

    @property
    def failed(self) -> bool:
        return bool(self.crashes or self.setpoints_outside or self.bad_samples
                    or self.miscounted)


def _crash(fig: Figures, where: str) -> None:
    """One line: what was fed, where it raised, and the exception."""
    lines = traceback.format_exc(limit=-1).strip().splitlines()
    fig.problem("crashes", f"{where[:300]}: {' | '.join(line.strip() for line in lines[1:])}")


def wild_float(rng: random.Random, scale: float = 10.0) -> float:
    return rng.choice(SPECIAL) if rng.random() < 0.2 else rng.uniform(-scale, scale)


# ---- CAN ------------------------------------------------------------------------------------

def random_frame(rng: random.Random, ids: tuple[int, ...], limit_counts: float) -> can.Message:
    r = rng.random()
    arbitration_id = rng.choice(ids) if r < 0.85 else rng.randrange(0x800)
    extended = rng.random() < 0.02
    if extended:
        arbitration_id |= rng.randrange(1 << 29) & ~0x7FF
    kind = rng.random()
    if kind < 0.03:
        return bi.frame(arbitration_id, b"", extended=extended, remote=True)
    if kind < 0.04:
        return bi.frame(arbitration_id, rng.randbytes(rng.randint(0, 8)), error=True)
    size = rng.randint(9, 64) if kind < 0.05 else rng.randint(0, 8)
    if arbitration_id & ~0x7F == bi.COB_TPDO1 and size == 8 and rng.random() < 0.7:
        velocity = rng.randint(-int(limit_counts * 1.2), int(limit_counts * 1.2))
        data = velocity.to_bytes(4, "little", signed=True) + rng.randbytes(4)
    else:
        data = rng.randbytes(size)
    return bi.frame(arbitration_id, data, extended=extended)


def fuzz_can(n: int, rng: random.Random, fig: Figures, bus_every: int) -> None:
    channel = f"crawlerd-fuzz-{uuid.uuid4()}"
    bus, sender = (can.Bus(interface="virtual", channel=channel) for _ in range(2))
    units = bi.drive_units()
    limit = max(u.feedback_limit_counts for u in units)
    drives = CanopenTrackDrives(bus, bi.LEFT, bi.RIGHT, *units, ManualClock(),
                                **bi.drive_settings())
    wire = bi.WireCheck(units, step=math.inf)
    expected = {node: {"rejected": 0, "accepted": 0} for node in bi.NODES}
    ids = bi.OUR_IDS
    pending = 0
    try:
        for i in range(n):
            msg = random_frame(rng, ids, limit)
            verdict = bi.expected_verdict(msg, limit)
            if verdict is not None:
                expected[msg.arbitration_id & 0x7F][verdict] += 1
            try:
                if i % bus_every == 0:
                    sender.send(msg)
                    fig.can_frames_over_bus += 1
                    pending += 1
                    if pending >= 32:
                        drives.poll()
                        pending = 0
                else:
                    drives._on_message(msg)
            except Exception:
                _crash(fig, f"CAN frame {msg}")
            if i % 1000 == 999:
                _send_and_check(drives, sender, wire, rng, fig, expected)
        drives.poll()
        _send_and_check(drives, sender, wire, rng, fig, expected)
        fig.can_frames += n
        status = drives.status()
        for side in (status.left, status.right):
            want = expected[side.node_id]
            fig.can_rejected_counted += side.rejected
            fig.can_rejected_expected += want["rejected"]
            if (side.rejected, side.frames_rx) != (want["rejected"], want["accepted"]):
                fig.problem("miscounted", f"node {side.node_id}: rejected {side.rejected}, "
                            f"rx {side.frames_rx}; expected {want}")
    finally:
        bus.shutdown()
        sender.shutdown()


def _send_and_check(drives: CanopenTrackDrives, sender: can.BusABC, wire: bi.WireCheck,
                    rng: random.Random, fig: Figures, expected: dict) -> None:
    """A setpoint of any value; a non-finite one is a counted rejection of its drive."""
    setpoint = CrawlerSetpoint(right_mps=wild_float(rng, 5.0), left_mps=wild_float(rng, 5.0))
    for node, value in ((bi.RIGHT, setpoint.right_mps), (bi.LEFT, setpoint.left_mps)):
        expected[node]["rejected"] += not math.isfinite(value)
    try:
        drives.send(setpoint)
    except Exception:
        _crash(fig, "drives.send")
    # The sender also sees what it injected: WireCheck looks at RPDO1 (0x200+id) only.
    before = len(wire.outside)
    checked = wire.frames
    wire.drain(sender)
    fig.can_setpoints_checked += wire.frames - checked
    for what in wire.outside[before:]:
        fig.problem("setpoints_outside", what)


# ---- MAVLink --------------------------------------------------------------------------------

ORIGIN_E7 = (455_017_000, -735_673_000)  # config/default.yaml's origin


def plausible(rng: random.Random, name: str) -> dict[str, float | int]:
    """Values a sensor could send (most fields; the rest stay random)."""
    u = rng.uniform
    lat, lon = (c + rng.randint(-20_000, 20_000) for c in ORIGIN_E7)
    return {
        "HEARTBEAT": {},
        "GPS_RAW_INT": {"fix_type": 3, "lat": lat, "lon": lon, "alt": 30_000, "eph": 100,
                        "vel": rng.randint(0, 300), "cog": rng.randint(0, 35999),
                        "alt_ellipsoid": 0, "h_acc": 500, "vel_acc": 100},
        "GLOBAL_POSITION_INT": {"lat": lat, "lon": lon, "vx": rng.randint(-300, 300),
                                "vy": rng.randint(-300, 300)},
        "SCALED_IMU": {"xacc": rng.randint(-2000, 2000), "yacc": rng.randint(-2000, 2000),
                       "zgyro": rng.randint(-3000, 3000)},
        "RAW_IMU": {"xacc": rng.randint(-2000, 2000), "yacc": rng.randint(-2000, 2000),
                    "zgyro": rng.randint(-3000, 3000), "id": 0},
        "HIGHRES_IMU": {"xacc": u(-5, 5), "yacc": u(-5, 5), "zgyro": u(-3, 3),
                        "fields_updated": 0x3F | rng.randrange(1 << 16), "id": 0},
        "ATTITUDE": {"roll": u(-3, 3), "pitch": u(-1.5, 1.5), "yaw": u(-3, 3),
                     "rollspeed": u(-2, 2), "pitchspeed": u(-2, 2), "yawspeed": u(-2, 2)},
    }[name]


def field_value(rng: random.Random, ctype: str) -> float | int:
    """Any value of the type, its extremes (and NaN, ±Inf for floats) one time in five."""
    if ctype == "float":
        return rng.choice(bi.FLOAT_EXTREMES) if rng.random() < 0.2 else rng.uniform(-20, 20)
    lo, hi = bi.INT_RANGES[ctype]
    return rng.choice((lo, hi, 0)) if rng.random() < 0.2 else rng.randint(lo, hi)


def make_pool(rng: random.Random, size: int) -> list[bytes]:
    """Valid frames (CRC correct) from three systems, one every POOL_STEP_S of sender time:
    most values plausible and a few fields at their type's extreme, NaN or ±Inf, or all of
    them random; the sender time now and then repeats, steps back, stops at 0 or jumps."""
    packers = [bi.packer(system) for system in (1, 1, 1, 1, 2, 3)]
    fields = {name: bi.message_fields(name) for name in bi.SENSOR_MESSAGES}
    boot_us = 10**9 + rng.randrange(10**9)
    pool = []
    for k in range(size):
        name = rng.choice(bi.SENSOR_MESSAGES)
        values = {f: field_value(rng, t) for f, t in fields[name]}
        if rng.random() < 0.8:
            good = plausible(rng, name)
            values.update((f, v) for f, v in good.items() if rng.random() < 0.97)
        sender_us = boot_us + round(k * POOL_STEP_S * 1e6)
        sender_us = rng.choices((sender_us, 0, sender_us - rng.randint(1, 10**6),
                                 sender_us + rng.randint(10**5, 10**10)),
                                weights=(94, 1, 3, 2))[0]
        if "time_usec" in values:
            values["time_usec"] = sender_us
        elif "time_boot_ms" in values:
            values["time_boot_ms"] = (sender_us // 1000) % 2**32
        pool.append(bi.pack(rng.choice(packers), name, values))
    return pool


def mutate(rng: random.Random, data: bytes, pool: list[bytes]) -> bytes:
    out = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(6)
        i = rng.randrange(len(out) + 1)
        if op == 0 and out:
            out[min(i, len(out) - 1)] ^= rng.randint(1, 255)
        elif op == 1:
            del out[i:]
        elif op == 2:
            del out[i:i + rng.randint(1, 8)]
        elif op == 3:
            out[i:i] = out[i:i + rng.randint(1, 16)]
        elif op == 4:
            out[i:i] = rng.choice(pool)[:rng.randint(0, 60)]
        else:
            out[i:i] = rng.randbytes(rng.randint(1, 8))
    return bytes(out)


def mavlink_datagram(rng: random.Random, pool: list[bytes], cursor: int) -> tuple[bytes, int]:
    """The next datagram and how many messages it carries (frames or random bytes)."""
    r = rng.random()
    if r < 0.05:
        return rng.randbytes(rng.randint(1, 120)), 1
    count = rng.randint(1, 3)
    data = b"".join(pool[(cursor + k) % len(pool)] for k in range(count))
    if r < 0.4:
        data = mutate(rng, data, pool)
    return data, count


def fuzz_mavlink(n: int, rng: random.Random, fig: Figures, pool: list[bytes]) -> None:
    done = 0
    while done < n:
        source, imu = DECODERS[rng.randrange(len(DECODERS))]
        dec = bi.decoder(source, imu)
        datagram = rng.random() < 0.8
        base = 1000.0 + rng.uniform(0, 10)
        cursor = 0
        while cursor < len(pool) and done < n:
            if rng.random() < 0.01:  # the link pauses: what was sent meanwhile is lost
                cursor += rng.randint(10, 400)
            data, count = mavlink_datagram(rng, pool, cursor)
            cursor += count
            done += count
            fig.mavlink_messages += count
            arrival = base + cursor * POOL_STEP_S + rng.uniform(0.0, 0.002)
            if not datagram:  # a serial stream: pieces of any size
                pieces = [data[:k] for k in (rng.randint(0, len(data)),)]
                pieces.append(data[len(pieces[0]):])
            else:
                pieces = [data]
            for piece in pieces:
                _feed(dec, piece, arrival, datagram, fig)
        _account(dec, fig)


def _feed(dec: MavlinkDecoder, data: bytes, arrival: float, datagram: bool,
          fig: Figures) -> list:
    fig.mavlink_datagrams += 1
    try:
        out = dec.feed(data, arrival, datagram)
    except Exception:
        _crash(fig, f"MavlinkDecoder.feed({data.hex()})")
        return []
    for sample in out:
        try:
            bi.check_sample(sample, arrival, dec.config)
        except AssertionError:
            fig.problem("bad_samples", f"{sample} (arrival {arrival})")
    fig.mavlink_samples += len(out)
    return out


def _account(dec: MavlinkDecoder, fig: Figures) -> None:
    s = dec.stats
    fig.mavlink_framed += s["messages"] + s["bad_data"] + s["unknown_msg"]
    fig.mavlink_rejected_counted += sum(s[k] for k in REJECTIONS) + s["bad_data"] \
        + s["unknown_msg"]
    try:
        bi.check_decoder_accounting(dec)
    except AssertionError:
        fig.problem("miscounted", f"decoder counters {s}")


# ---- closed loop -------------------------------------------------------------------------

def loop_frames(rng: random.Random, limit: float) -> list[can.Message]:
    """Garbage for the loop: on our identifiers and foreign ones the emulated drives do not
    listen to. Statuswords mostly keep "operation enabled" in their low bits (a changed state
    stops the drive until the next bring-up, which this run then does)."""
    frames = []
    for _ in range(rng.randint(1, 3)):
        msg = random_frame(rng, bi.OUR_IDS, limit)
        if msg.arbitration_id in bi.EMULATOR_IDS and not msg.is_extended_id:
            continue
        if msg.arbitration_id & ~0x7F == bi.COB_TPDO2 and len(msg.data) == 2 \
                and rng.random() < 0.97:
            word = bi.SW_OPERATION_ENABLED | rng.randrange(1 << 16) & 0xFF80
            msg = bi.frame(msg.arbitration_id, word.to_bytes(2, "little"))
        frames.append(msg)
    return frames


def made_up_sample(rng: random.Random, now: float) -> ImuSample | GnssFix:
    t = now + wild_float(rng, 1.0)
    if rng.random() < 0.5:
        return ImuSample(t_s=t, gyro_z_radps=wild_float(rng, 1.0), accel_x_mps2=wild_float(rng),
                         accel_y_mps2=wild_float(rng))
    east, north, vel_east, vel_north = (wild_float(rng, 50.0) for _ in range(4))
    return GnssFix(t_s=t, east_m=east, north_m=north, vel_east_mps=vel_east,
                   vel_north_mps=vel_north, sigma_m=abs(wild_float(rng, 3.0)),
                   sigma_vel_mps=abs(wild_float(rng, 1.0)))


def fuzz_loop(cycles: int, rng: random.Random, fig: Figures, pool: list[bytes]) -> None:
    rig = bi.make_loop_rig()
    limit = max(u.feedback_limit_counts for u in rig.wire.units)
    dec = bi.decoder()
    cursor = 0
    try:
        for i in range(cycles):
            if i % 50 == 0 and rig.latched():
                try:
                    rig.bring_up()
                except Exception:
                    _crash(fig, "bring_up after garbage")
                    fig.loop_bring_ups += rig.bring_ups
                    rig.close()
                    rig = bi.make_loop_rig()
            frames = loop_frames(rng, limit) if rng.random() < 0.3 else []
            if rng.random() < 0.05:
                node = rng.choice(bi.NODES)
                frames.append(bi.frame(bi.COB_TPDO1 + node,
                                       rng.randint(-int(limit), int(limit)).to_bytes(
                                           4, "little", signed=True) + rng.randbytes(4)))
            now = rig.clock()
            if rng.random() < 0.1:
                rig.sensors.queued.append(made_up_sample(rng, now))
            if i % 5 == 0:
                data, count = mavlink_datagram(rng, pool, cursor)
                cursor = (cursor + count) % len(pool)
                rig.sensors.queued.extend(_feed(dec, data, now, True, fig))
            fig.loop_samples += len(rig.sensors.queued)
            track = None
            if rng.random() < 0.02:  # what no decoder sends, in place of the drives' sample
                t_s = now + wild_float(rng, 1.0)
                left, right, left_m, right_m = (wild_float(rng, 3.0) for _ in range(4))
                track = TrackSample(t_s=t_s, left_speed_mps=left, right_speed_mps=right,
                                    left_position_m=left_m, right_position_m=right_m)
            r = rng.random()
            dt = bi.PERIOD_S if r < 0.98 else 0.0 if r < 0.99 else rng.uniform(0.01, 2.0)
            try:
                rig.cycle(frames, dt, track)
            except Exception:
                _crash(fig, f"ControlLoop.cycle with {frames}")
            fig.loop_frames += len(frames)
        fig.loop_cycles += cycles
        fig.loop_bring_ups += rig.bring_ups
        fig.loop_setpoints_checked += rig.wire.frames
        status = rig.drives.status()
        fig.loop_rejected_counted += status.left.rejected + status.right.rejected
        fig.loop_estimator_rejected += getattr(rig.loop.estimator, "inputs_rejected", 0)
        for what in rig.wire.outside:
            fig.problem("setpoints_outside", what)
        for _ in range(rig.setpoints_outside):
            fig.problem("setpoints_outside", "limiter output beyond its bounds")
    finally:
        rig.close()


# ---- the run --------------------------------------------------------------------------------

def run(frames: int, mavlink_share: float, loop_cycles: int, seed: int, bus_every: int
        ) -> Figures:
    rng = random.Random(seed)
    fig = Figures()
    start = time.perf_counter()
    pool = make_pool(rng, POOL_SIZE)
    n_mav = round(frames * mavlink_share)
    fuzz_can(frames - n_mav, rng, fig, bus_every)
    fuzz_mavlink(n_mav, rng, fig, pool)
    if loop_cycles:
        fuzz_loop(loop_cycles, rng, fig, pool)
    fig.elapsed_s = round(time.perf_counter() - start, 1)
    return fig


def report(fig: Figures) -> str:
    rows = [(k, v) for k, v in asdict(fig).items() if k != "problems"]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v:,}" if isinstance(v, int) else f"{k:<{width}}  {v}"
             for k, v in rows]
    lines.append(f"{'frames_and_messages':<{width}}  {fig.can_frames + fig.mavlink_messages:,}")
    lines += fig.problems
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.fuzz", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=1_000_000,
                        help="CAN frames + MAVLink messages over the decoders")
    parser.add_argument("--mavlink-share", type=float, default=0.3)
    parser.add_argument("--loop-cycles", type=int, default=20_000)
    parser.add_argument("--bus-every", type=int, default=20,
                        help="one CAN frame in this many goes over the virtual bus")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", type=argparse.FileType("w"), metavar="FILE")
    args = parser.parse_args(argv)
    fig = run(args.frames, args.mavlink_share, args.loop_cycles, args.seed, args.bus_every)
    print(report(fig))
    if args.json is not None:
        json.dump(asdict(fig), args.json, indent=2)
    print("FAIL" if fig.failed else "OK")
    return 1 if fig.failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Bad input on the GCS link (issue 14 target): random MAVLink messages of every type the
vehicle side handles, with random field values (NaN, ±inf, extremes, random), from random
senders, framed by a pymavlink sender and parsed by the link's codec as on the wire, into the
real core (daemon/gcs/vehicle.py with its parameter server); and random bytes into the codec.
Counts crashes (an exception out of the core, or an answer that does not encode) and breaks
of what the loop may read: a speed outside (0, limits.max_speed_mps], a GUIDED target or
mission step that is not finite, a mode crawlerd does not fly.

    .venv/bin/python -m tests.fuzz_gcs --messages 1000000
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from dataclasses import replace
from typing import Any

from daemon.config.schema import load_config
from daemon.core.path import PathLimits
from daemon.gcs.mission_items import WaypointStep
from daemon.gcs.modes import FLOWN
from daemon.gcs.observe import LoopView
from daemon.gcs.params import PARAMETERS, ParameterServer
from daemon.gcs.pilot import Pilot
from daemon.gcs.vehicle import GcsSettings, GcsVehicle
from daemon.runtime.loop import ZERO, CycleRecord
from daemon.runtime.orders import Order
from drivers.mavlink.codec import MavlinkCodec
from drivers.mavlink.wire import mavlink
from tests.gcs_bench import FRAME, READY

M = mavlink
KINDS = ("heartbeat", "command_long", "command_int", "set_mode", "mission_count",
         "mission_item_int", "mission_item", "mission_request_int", "mission_request",
         "mission_request_list", "mission_clear_all", "mission_set_current", "mission_ack",
         "param_request_list", "param_request_read", "param_set", "request_data_stream",
         "set_position_target_global_int", "set_position_target_local_ned")
CLASSES = [getattr(M, f"MAVLink_{k}_message") for k in KINDS]
COMMANDS = (400, 176, 300, 20, 178, 410, 192, 512, 511, 520, 22, 0, 65535)
FLOATS = (math.nan, math.inf, -math.inf, 0.0, 1.0, -1.0, 2.0, 10.0, 15.0, 1e38, -1e38, 21196.0,
          0.5, 148.0, 242.0, 100000.0, -2.0)
INT_RANGE = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
             "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
             "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
             "int64_t": (-2**63, 2**63 - 1)}
NAMES = [n.encode() for n in PARAMETERS]


def value(rng: random.Random, name: str, kind: str, length: int) -> Any:
    if kind == "char":
        return rng.choice(NAMES) if rng.random() < 0.5 else bytes(
            rng.randrange(32, 127) for _ in range(rng.randrange(length + 1)))
    if length:
        return [value(rng, name, kind, 0) for _ in range(length)]
    if kind in ("float", "double"):
        return rng.choice(FLOATS) if rng.random() < 0.6 else rng.uniform(-1e6, 1e6)
    lo, hi = INT_RANGE[kind]
    if name == "target_system":
        return 1 if rng.random() < 0.9 else rng.randint(lo, hi)
    if name == "command":
        return rng.choice(COMMANDS)
    if name in ("seq", "count", "mission_type", "base_mode", "custom_mode", "frame",
                "req_stream_id", "type"):
        return rng.choice((0, 1, 2, 3, 4, 5, 6, 10, 15, 16, 20, 93, 178, 255)) \
            if rng.random() < 0.8 else rng.randint(lo, hi)
    if name in ("x", "y", "lat_int", "lon_int"):
        return rng.choice((lo, hi, 0, 481370000, 115750000)) if rng.random() < 0.3 else \
            rng.randint(lo, hi)
    return rng.randint(lo, hi) if rng.random() < 0.7 else rng.choice((lo, hi, 0))


def random_message(rng: random.Random) -> Any:
    cls = rng.choice(CLASSES)
    args = [value(rng, n, t, a) for n, t, a in zip(cls.fieldnames, cls.fieldtypes,
                                                   cls.array_lengths, strict=True)]
    return cls(*args)


def broken_order(order: Order, max_speed_mps: float) -> str | None:
    """A path the pilot handed the loop that is not finite or drives faster than the
    limit, at its ends and 20 points between (the limiter bounds the setpoints anyway)."""
    traj = order.trajectory
    if traj is None:
        return None
    span = traj.end_s - traj.start_s
    if not (math.isfinite(span) and span >= 0):
        return f"order span {span}"
    for k in range(22):
        d = traj.at(traj.start_s + span * k / 21)
        if not all(math.isfinite(v) for v in (d.x_m, d.y_m, d.theta_rad, d.speed_mps,
                                              d.omega_radps)):
            return f"order desired {d}"
        if not 0.0 <= d.speed_mps <= max_speed_mps + 1e-9:
            return f"order speed {d.speed_mps}"
    return None


def broken(vehicle: GcsVehicle, max_speed_mps: float) -> str | None:
    if not (math.isfinite(vehicle.speed_mps) and 0 < vehicle.speed_mps <= max_speed_mps):
        return f"speed {vehicle.speed_mps}"
    g = vehicle.guided
    if g is not None and not all(v is None or math.isfinite(v)
                                 for v in (g.x_m, g.y_m, g.heading_rad, g.speed_mps)):
        return f"guided {g}"
    if vehicle.mode not in FLOWN:
        return f"mode {vehicle.mode}"
    for step in vehicle.steps():
        if isinstance(step, WaypointStep) and not (math.isfinite(step.x_m + step.y_m)
                                                   and (step.speed_mps is None
                                                        or 0 < step.speed_mps <= max_speed_mps)):
            return f"step {step}"
    return None


def run(messages: int, seed: int = 1, garbage_every: int = 10, tick_every: int = 20
        ) -> dict[str, int]:
    """Until `messages` decoded messages went into the core; ticks (streams, timeouts, the
    failsafe) every `tick_every` of them, the clock jumping now and then."""
    rng = random.Random(seed)
    config = load_config()
    settings = GcsSettings(max_speed_mps=config.limits.max_speed_mps)
    vehicle = GcsVehicle(settings)
    vehicle.params = ParameterServer(config, vehicle.outbox.append, vehicle.say,
                                     lambda plan, new: None)
    orders: list[Order] = []  # what the pilot would hand the loop (gcs.autostart false)
    pilot = Pilot(vehicle, orders.append, PathLimits())
    link_codec = MavlinkCodec(1, 1)
    senders = [MavlinkCodec(s, c) for s, c in ((245, 190), (255, 230), (1, 1), (7, 0))]
    out = {"messages": 0, "garbage_datagrams": 0, "crashes": 0, "unencodable": 0,
           "outside_limits": 0, "replies": 0, "orders": 0}
    snap, first = READY, None
    i = 0
    while out["messages"] < messages:
        i += 1
        step = 2.0 if rng.random() < 0.01 else rng.choice((0.0, 0.001, 0.01, 0.05))
        snap = replace(snap, t_s=snap.t_s + step)
        if i % garbage_every == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            if rng.random() < 0.5:  # a real frame start to lure the parser
                data = b"\xfd" + data
            link_codec.decode(data)
            out["garbage_datagrams"] += 1
        try:
            frame = rng.choice(senders).encode(random_message(rng))
        except Exception:  # pymavlink refused to pack what we made up: not an input
            continue
        for msg in link_codec.decode(frame):
            out["messages"] += 1
            try:
                replies = vehicle.handle(msg, snap)
                if out["messages"] % tick_every == 0:
                    replies += vehicle.tick(snap)
                view = LoopView(CycleRecord(snap.t_s, None, None, ZERO, None), None, FRAME,
                                True, None, orders[-1] if orders else None, snap.t_s)
                pilot.step(view, snap)
            except Exception as exc:
                out["crashes"] += 1
                first = first or repr(exc)
                vehicle.outbox.clear()
                continue
            for reply in replies:
                out["replies"] += 1
                try:
                    link_codec.encode(reply)
                except Exception as exc:
                    out["unencodable"] += 1
                    first = first or f"{reply.get_type()}: {exc!r}"
            why = broken(vehicle, settings.max_speed_mps)
            for order in orders[out["orders"]:]:
                why = why or broken_order(order, settings.max_speed_mps)
            out["orders"] = len(orders)
            if why is not None:
                out["outside_limits"] += 1
                first = first or why
    if first:
        print("first problem:", first, file=sys.stderr)
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--messages", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    start = time.perf_counter()
    result = run(args.messages, args.seed)
    result["wall_s"] = round(time.perf_counter() - start, 1)
    print(result)
    sys.exit(1 if result["crashes"] or result["unencodable"] or result["outside_limits"] else 0)


if __name__ == "__main__":
    main()

"""The daemon's cycle replayed in lockstep, for checking a change to the 1 kHz path is exact.

ControlLoop with its safety monitor, over the real CanopenTrackDrives and two emulated drives
on in-process CAN handles, and the real MavlinkSensors fed by a MavlinkEmitter over UDP
loopback (HIGHRES_IMU at 200 Hz, GPS_RAW_INT at 10 Hz, HEARTBEAT at 1 Hz, one datagram of
garbage), on a manual clock: after the drives' bring-up (real time) nothing depends on the
machine. Prints a SHA-256 over every cycle's record (setpoint, state, estimate with its
covariances, desired state, track sample), every frame the daemon put on the bus, and the
end counters; two code trees that print the same hash did the same, bit for bit. Also the
CPU time of loop.cycle per cycle, its mean, median and 99th percentile: the daemon's own work,
without a simulated vehicle or a second thread in the process (noisy on a busy machine;
compare two trees run one after the other, more than once).

Run: PYTHONPATH=<tree> .venv/bin/python -m tests.cycle_replay [CYCLES] [SCENARIO]
"""

from __future__ import annotations

import hashlib
import math
import random
import statistics
import sys
import time
import uuid

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.runtime.loop import ControlLoop
from daemon.runtime.stats import LoopStats
from daemon.service import assembly
from drivers.ports.samples import Pose
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.drive_emulator import DriveEmulator, EmulatorPump
from sim.hardware.inprocess_bus import InProcessBus
from sim.scenario.files import load_scenario
from tests.manual_clock import ManualClock

START_S = 1000.0  # the manual clock's time once the drives are up
SLIP_TREAD = 1.3  # the simulated vehicle turns as if its tread were 1.3 × the configured one


def replay(cycles: int, scenario_name: str) -> tuple[str, list[float], dict[str, int]]:
    """(hash, each loop.cycle's CPU in µs, cycles per state)."""
    config = load_config(config_dir() / "default.yaml")
    traj = load_scenario(config_dir() / "scenarios" / f"{scenario_name}.yaml").trajectory
    channel = f"cycle-replay-{uuid.uuid4()}"
    buses = [InProcessBus(channel) for _ in range(4)]
    clock = ManualClock(500.0)
    d, vmax = config.drives, config.limits.max_speed_mps
    emulators = (DriveEmulator(buses[0], d.left_node_id, d.units("left", vmax)),
                 DriveEmulator(buses[1], d.right_node_id, d.units("right", vmax)))
    drives = assembly.build_drives(config, buses[2], clock)
    with clock.real_time(), EmulatorPump(emulators, clock):
        drives.bring_up(5.0)
    clock.now_s = start = START_S
    drives.heartbeat(start)
    watch = buses[3]
    while watch.recv(0.0) is not None:  # the bring-up's frames depend on real time
        pass
    up = drives.status()
    mavlink = config.mavlink.model_copy(update={"connection": "udpin:127.0.0.1:0"})
    sensors = assembly.build_sensors(config.model_copy(update={"mavlink": mavlink}), clock)
    emitter = MavlinkEmitter(f"udpout:127.0.0.1:{sensors.local_address[1]}",
                             origin=config.mavlink.origin(), boot_time_s=900.0)
    safety = assembly.build_safety(config, drives, lambda: max(
        (b.t_s for b in sensors.heartbeats.values()), default=None), start)
    safety.supervisor.ready(start)
    d0 = traj.at(traj.start_s)
    stats = LoopStats(config.loop.period_s)
    loop = ControlLoop(drives, sensors, assembly.build_estimator(
        config, start, Pose(x_m=d0.x_m, y_m=d0.y_m, theta_rad=d0.theta_rad)),
        assembly.build_control(config, traj), traj, assembly.build_limiter(config), stats,
        start, safety)
    safety.supervisor.start(start)
    rng = random.Random(7)
    x, y, th = d0.x_m, d0.y_m, d0.theta_rad
    belt = [0.0, 0.0]
    tread = config.vehicle.tread_m * SLIP_TREAD
    period = config.loop.period_s
    digest = hashlib.sha256()
    history: list[tuple[float, ...]] = []
    states: dict[str, int] = {}
    cpu_us: list[float] = []
    emitter.heartbeat(start)
    for k in range(1, cycles + 1):
        now = round(start + k * period, 9)
        clock.now_s = now
        emitter.heartbeat(now)
        if k % 5 == 0:  # IMU valid 2 ms ago
            w = history[-2][3] if len(history) > 2 else 0.0
            emitter.send_imu(now - 0.002, w + rng.gauss(0, 0.003), rng.gauss(0, 0.05),
                             rng.gauss(0, 0.05))
        if k % 100 == 0 and len(history) > 60:  # a fix valid 50 ms ago
            _, px, py, _, ve, vn = history[-50]
            emitter.send_gnss(now - 0.05, px + rng.gauss(0, 0.02), py + rng.gauss(0, 0.02),
                              ve, vn, 0.02)
        if k == 4000:  # garbage with a false start: the general parser's path
            emitter.mav.file.write(b"\xfd\x05\x00garbage" + bytes(range(40)))
        cpu = time.thread_time()
        record = loop.cycle(now)
        cpu_us.append((time.thread_time() - cpu) * 1e6)
        stats.record_cycle(0.0, 0.0, 0)
        if loop.finished(now):
            loop.stopping = True
        sp, e = record.setpoint, record.estimate
        digest.update(repr((record.t_s, sp, record.state, record.desired, record.track, None
                            if e is None else (e.pose, e.body, e.model,
                                               e.pose_covariance.tobytes(),
                                               e.model_covariance.tobytes()))).encode())
        states[record.state] = states.get(record.state, 0) + 1
        speeds = []
        for i, emulator in enumerate(emulators):
            emulator.process(now)
            speed = emulator.target_speed_mps  # the belts follow their drive exactly
            belt[i] += speed * period
            emulator.report(speed, belt[i])
            speeds.append(speed)
        while (msg := watch.recv(0.0)) is not None:
            digest.update(msg.arbitration_id.to_bytes(2, "little") + bytes(msg.data))
        v, w = 0.5 * (speeds[0] + speeds[1]), (speeds[1] - speeds[0]) / tread
        x += v * math.cos(th) * period
        y += v * math.sin(th) * period
        th += w * period
        history.append((now, x, y, w, v * math.cos(th), v * math.sin(th)))
        if loop.stopping and sp.left_mps == 0.0 and sp.right_mps == 0.0:
            break
    end = drives.status()
    est = loop.estimator
    digest.update(repr((
        [(a.state, a.fault, a.last_emcy_code, a.active_emcy_codes, a.link_state,
          a.frames_rx - b.frames_rx, a.frames_tx - b.frames_tx, a.rejected, a.clamped,
          a.position_jumps, a.last_feedback_s)
         for a, b in ((end.left, up.left), (end.right, up.right))],
        sensors.stats, est.gnss_accepted, est.gnss_rejected, est.gyro_inflations,
        est.gyro_repeats, est.inputs_rejected, stats.counters,
        [(ev.t_s, str(ev.target), ev.cause) for ev in safety.supervisor.events])).encode())
    emitter.close()
    sensors.close()
    for bus in buses:
        bus.shutdown()
    return digest.hexdigest(), cpu_us, states


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 12000
    name = sys.argv[2] if len(sys.argv) > 2 else "s_curve"
    h, cpu_us, states = replay(n, name)
    p50, p99 = statistics.quantiles(cpu_us, n=100)[49::49]
    print(f"{h} {name} {n} cycles, loop.cycle CPU per cycle: mean "
          f"{statistics.fmean(cpu_us):.1f} µs, p50 {p50:.1f}, p99 {p99:.1f}, states {states}")

"""The supervisor's state machine and fault detectors on synthetic observations (injected time).

Each detector is driven at its deadline: quiet one cycle before, firing in the cycle after.
The demo-level figures (detection in a running daemon, the vehicle stopped by truth) are
tests/test_fault_matrix.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from daemon.config.schema import SafetySection
from daemon.core.kinematics import VirtualModel
from daemon.estimation.interface import Estimate
from daemon.safety.detectors import (
    Detection,
    Fault,
    FaultDetectors,
    Observation,
    position_sigma,
)
from daemon.safety.monitor import ramp_down
from daemon.safety.states import State, Supervisor
from drivers.ports.drives import BusHealth, DriveHealth
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint, ImuSample, Pose

S = SafetySection().resolve()  # the shipped defaults
PERIOD = 0.001


def healthy(t: float, position: int = 0) -> DriveHealth:
    return DriveHealth(True, False, 0, None, t, t, position)


def obs(t: float, **changes) -> Observation:
    base = Observation(
        t_s=t, left=healthy(t, round(t * 1e5)), right=healthy(t, round(t * 1e5)),
        bus=BusHealth(0, 0, None, t), setpoint=CrawlerSetpoint(left_mps=0.4, right_mps=0.4),
        last_fix_s=t,
        last_imu_s=t, imu=None, gnss_accepted=0, gnss_rejected=0, gnss_rejected_offset_m=3.0,
        mavlink_heartbeat_s=t,
        position_sigma_m=0.02, tracking_error_m=0.01, deadline_misses=0)
    return replace(base, **changes)


def faults(found: list[Detection]) -> set[Fault]:
    return {d.fault for d in found}


def test_a_healthy_cycle_has_no_fault():
    d = FaultDetectors(S, 0.0)
    for k in range(1, 200):
        assert d.check(obs(k * PERIOD), engaged=True) == []


def test_drive_feedback_loss_is_detected_in_the_first_cycle_past_its_timeout():
    d = FaultDetectors(S, 0.0)
    last = 1.0
    seen = []
    for k in range(1, 40):
        t = last + k * PERIOD
        left = replace(healthy(t, 5), last_feedback_s=last)
        seen.append((t - last, Fault.DRIVE_FEEDBACK_LOST in faults(
            d.check(obs(t, left=left), engaged=True))))
    first = next(age for age, hit in seen if hit)
    assert S.feedback_timeout_s < first <= S.feedback_timeout_s + PERIOD + 1e-9
    assert first * 1e3 <= 20  # the target: drive feedback loss ≤ 20 ms


def test_frozen_feedback_is_caught_only_while_the_track_is_commanded_to_move():
    d = FaultDetectors(S, 0.0)
    n = round(S.feedback_frozen_s / PERIOD)
    hits = []
    for k in range(1, n + 5):
        t = 1.0 + k * PERIOD
        right = replace(healthy(t), position=1234)  # TPDO1 keeps coming, position stuck
        hits.append(Fault.DRIVE_FEEDBACK_FROZEN in faults(d.check(obs(t, right=right), True)))
    assert not any(hits[:n - 1]) and all(hits[n + 1:])
    d = FaultDetectors(S, 0.0)
    for k in range(1, n + 5):  # standing still: an unchanged position is right
        t = 1.0 + k * PERIOD
        still = replace(healthy(t), position=1234)
        stop = CrawlerSetpoint(left_mps=0, right_mps=0)
        assert not d.check(obs(t, right=still, left=still, setpoint=stop), True)


def test_a_drive_fault_or_emergency_is_detected_in_the_cycle_that_received_it():
    d = FaultDetectors(S, 0.0)
    assert not d.check(obs(1.0), True)
    emcy = replace(healthy(1.001, 100), emcy_count=1, emcy_code=0x2310)
    found = d.check(obs(1.001, left=emcy), True)
    assert faults(found) == {Fault.DRIVE_FAULT} and "0x2310" in found[0].detail
    fault_bit = replace(healthy(1.002, 200), fault=True, enabled=False)
    assert Fault.DRIVE_FAULT in faults(d.check(obs(1.002, right=fault_bit), True))


def test_a_drive_that_left_operation_enabled_is_a_fault_only_while_engaged():
    d = FaultDetectors(S, 0.0)
    off = replace(healthy(1.0, 5), enabled=False)
    assert faults(d.check(obs(1.0, left=off), True)) == {Fault.DRIVE_DISABLED}
    assert d.check(obs(1.001, left=off, setpoint=CrawlerSetpoint(left_mps=0, right_mps=0)),
                   False) == []


def test_heartbeat_gnss_imu_and_mavlink_timeouts():
    d = FaultDetectors(S, 0.0)
    t = 10.0
    for k in range(200):  # cycles up to t, none a loop stall
        d.check(obs(k * t / 200), True)
    late = {
        Fault.DRIVE_HEARTBEAT_LOST: dict(left=replace(
            healthy(t, 7), last_heartbeat_s=t - S.drive_heartbeat_timeout_s - PERIOD)),
        Fault.GNSS_LOST: dict(last_fix_s=t - S.gnss_timeout_s - PERIOD),
        Fault.IMU_LOST: dict(last_imu_s=t - S.imu_timeout_s - PERIOD),
        Fault.MAVLINK_LOST: dict(mavlink_heartbeat_s=t - S.mavlink_timeout_s - PERIOD),
    }
    for fault, change in late.items():
        assert faults(d.check(obs(t, **change), True)) == {fault}
        t += PERIOD
    on_time = dict(last_fix_s=t - S.gnss_timeout_s + PERIOD)
    assert d.check(obs(t, **on_time), True) == []
    assert S.gnss_timeout_s <= 1.5 * 0.2  # 1.5 × the 5 Hz GNSS period


def test_gnss_jump_is_a_run_of_gate_rejections():
    d = FaultDetectors(S, 1.0)
    accepted, rejected = 7, 0
    hits = []
    for k in range(1, 1000):  # a fix every 200 cycles, each rejected
        t = 1.0 + k * PERIOD
        if k % 200 == 0:
            rejected += 1
        hits.append(Fault.GNSS_JUMP in faults(d.check(
            obs(t, gnss_accepted=accepted, gnss_rejected=rejected), True)))
    assert hits.index(True) == 200 * S.gnss_jump_rejections - 1
    # a fused fix ends the run
    assert d.check(obs(2.0, gnss_accepted=accepted + 1, gnss_rejected=rejected), True) == []


def test_a_stuck_gyro_is_detected_while_the_accelerometer_lives():
    d = FaultDetectors(S, 0.0)
    rng = np.random.default_rng(1)
    hits, messages = [], []
    for k in range(S.imu_frozen_samples + 2):
        t = 1.0 + k * 0.005
        ax, ay = rng.normal(0.0, 0.05, 2)
        imu = ImuSample(t_s=t, gyro_z_radps=0.3, accel_x_mps2=float(ax),
                        accel_y_mps2=float(ay))
        found = d.check(obs(t, imu=imu), True)
        hits.append(Fault.IMU_FROZEN in faults(found))
        messages += [f.detail for f in found if f.fault is Fault.IMU_FROZEN]
    assert hits.index(True) == S.imu_frozen_samples
    assert "gyro" in messages[0]


def test_a_live_gyro_quantised_to_scaled_imu_is_not_stuck():
    """SCALED_IMU carries mrad/s integers: a gyro at rest with the consumer part's noise
    (3.4 mrad/s per sample at 200 Hz) repeats a value now and then, never ten times."""
    d = FaultDetectors(S, 0.0)
    rng = np.random.default_rng(2)
    for k in range(20_000):  # 100 s at 200 Hz
        t = 1.0 + k * 0.005
        gyro = round(rng.normal(0.0, 3.4e-3) * 1e3) / 1e3
        imu = ImuSample(t_s=t, gyro_z_radps=gyro, accel_x_mps2=0.01 * k, accel_y_mps2=0.0)
        found = d.check(obs(t, imu=imu), True)
        assert Fault.IMU_FROZEN not in faults(found), k


def test_a_frozen_imu_repeats_its_sample():
    d = FaultDetectors(S, 0.0)
    hits = []
    for k in range(S.imu_frozen_samples + 2):
        t = 1.0 + k * 0.005
        hits.append(Fault.IMU_FROZEN in faults(
            d.check(obs(t, imu=ImuSample(t_s=t, gyro_z_radps=0.01, accel_x_mps2=0.2,
                                         accel_y_mps2=-0.1)), True)))
    assert hits.index(True) == S.imu_frozen_samples


def test_can_send_failures_and_error_frame_bursts():
    d = FaultDetectors(S, 0.0)
    t = 1.0
    failing = BusHealth(0, 7, t, t - S.can_send_fail_s - PERIOD)
    assert faults(d.check(obs(t, bus=failing), True)) == {Fault.CAN_SEND_FAILED}
    back = BusHealth(0, 7, t, t + PERIOD)  # a send went through again
    assert d.check(obs(t + PERIOD, bus=back), True) == []
    burst = BusHealth(S.can_error_frames_max, 7, t, t + 2 * PERIOD)
    assert faults(d.check(obs(t + 2 * PERIOD, bus=burst), True)) == {Fault.CAN_ERROR_FRAMES}
    later = t + 2 * PERIOD + S.can_error_window_s + PERIOD
    assert d.check(obs(later, bus=replace(burst, last_send_ok_s=later)), True) == []


def test_estimator_divergence_tracking_error_and_overruns():
    d = FaultDetectors(S, 0.0)
    assert faults(d.check(obs(1.0, position_sigma_m=math.nan), True)) == {
        Fault.ESTIMATOR_DIVERGED}
    assert faults(d.check(obs(1.001, position_sigma_m=S.max_position_sigma_m * 1.1), True)) \
        == {Fault.ESTIMATOR_DIVERGED}
    assert faults(d.check(obs(1.002, tracking_error_m=S.max_tracking_error_m + 0.01), True)) \
        == {Fault.TRACKING_ERROR}
    # late cycles, not skipped deadlines, count: one long stall is one overrun
    assert d.check(obs(1.003, deadline_misses=500), True) == []
    hits = [Fault.LOOP_OVERRUN in faults(d.check(obs(1.004 + k * 0.002,
                                                     deadline_misses=501 + k), True))
            for k in range(S.overruns_max)]
    assert hits.index(True) == S.overruns_max - 2


def test_position_sigma_from_the_pose_covariance():
    assert position_sigma(np.diag([0.09, 0.16, 0.01])) == pytest.approx(0.5)
    assert math.isnan(position_sigma(np.full((3, 3), math.nan)))


# ---- state machine ---------------------------------------------------------------------------

def D(fault: Fault) -> Detection:
    return Detection(fault, "test")


def tracking() -> Supervisor:
    sup = Supervisor(S)
    sup.ready(0.0)
    sup.start(0.0)
    assert sup.state is State.TRACKING
    return sup


def run(sup: Supervisor, t0: float, t1: float, found=(), at_zero=True, enabled=False):
    t = t0
    while t < t1:
        sup.update(t, list(found), at_zero, enabled)
        t += PERIOD
    return sup.state


def test_stop_fault_stops_then_faults_then_recovers_after_the_hold_time():
    sup = tracking()
    assert sup.update(1.0, [D(Fault.DRIVE_FEEDBACK_LOST)], False, True) is State.STOPPING
    assert sup.update(1.1, [D(Fault.DRIVE_FEEDBACK_LOST)], False, True) is State.STOPPING
    assert sup.update(1.2, [], True, False) is State.FAULT
    assert run(sup, 1.2, 1.2 + S.recovery_hold_s - 0.01) is State.FAULT
    assert run(sup, 1.7, 1.72) is State.READY
    assert sup.update(1.75, [D(Fault.DRIVE_DISABLED)], True, False) is State.READY
    assert sup.update(1.76, [], True, True) is State.TRACKING
    assert [e.target for e in sup.events if e.source is not e.target] == [
        State.READY, State.TRACKING, State.STOPPING, State.FAULT, State.READY, State.TRACKING]
    assert sup.events[2].faults == (Fault.DRIVE_FEEDBACK_LOST,)
    assert "drive_feedback_lost" in sup.events[2].cause


def test_a_fault_first_seen_while_stopped_is_recorded_once():
    sup = tracking()
    sup.update(1.0, [D(Fault.DRIVE_FEEDBACK_LOST)], False, True)
    sup.update(1.1, [], True, False)
    for k in range(5):
        sup.update(1.2 + k * PERIOD, [D(Fault.DRIVE_HEARTBEAT_LOST)], True, False)
    also = [e for e in sup.events if e.source is e.target]
    assert len(also) == 1 and also[0].faults == (Fault.DRIVE_HEARTBEAT_LOST,)
    assert also[0].target is State.FAULT and also[0].cause.startswith("also: ")


def test_a_fault_that_comes_back_restarts_the_hold_time():
    sup = tracking()
    sup.update(1.0, [D(Fault.CAN_SEND_FAILED)], False, True)
    sup.update(1.1, [], True, False)
    run(sup, 1.1, 1.5)
    sup.update(1.5, [D(Fault.CAN_SEND_FAILED)], True, False)
    assert run(sup, 1.501, 1.95) is State.FAULT
    assert run(sup, 1.95, 2.1) is State.READY


def test_gnss_loss_degrades_then_stops_after_the_dead_reckoning_time():
    sup = tracking()
    lost = [D(Fault.GNSS_LOST)]
    assert sup.update(1.0, lost, False, True) is State.DEGRADED
    assert run(sup, 1.0, 1.0 + S.degraded_max_s - 0.01, lost, False) is State.DEGRADED
    assert run(sup, 1.0 + S.degraded_max_s, 1.0 + S.degraded_max_s + 0.01, lost, False) \
        is State.STOPPING


def test_degraded_returns_to_tracking_when_the_sensor_is_back():
    sup = tracking()
    sup.update(1.0, [D(Fault.IMU_LOST)], False, True)
    assert sup.update(1.5, [], False, True) is State.TRACKING
    assert sup.update(1.6, [D(Fault.TRACKING_ERROR)], False, True) is State.STOPPING


@pytest.mark.parametrize("fault", [Fault.GNSS_JUMP, Fault.TRACKING_ERROR,
                                   Fault.ESTIMATOR_DIVERGED])
def test_no_recovery_where_the_vehicle_may_not_be_where_it_thinks(fault):
    sup = tracking()
    sup.update(1.0, [D(fault)], False, True)
    sup.update(1.2, [], True, False)
    assert run(sup, 1.2, 5.0) is State.FAULT
    assert not sup.recoverable


def test_drive_fault_reset_may_be_forbidden_by_config():
    sup = Supervisor(replace(S, reset_drive_faults=False))
    sup.ready(0.0)
    sup.start(0.0)
    sup.update(1.0, [D(Fault.DRIVE_FAULT)], False, True)
    sup.update(1.2, [], True, False)
    assert run(sup, 1.2, 3.0) is State.FAULT


def test_re_enable_that_does_not_finish_falls_back_to_fault():
    sup = tracking()
    sup.update(1.0, [D(Fault.DRIVE_FAULT)], False, True)
    sup.update(1.1, [], True, False)
    run(sup, 1.1, 1.7)
    assert sup.state is State.READY
    assert run(sup, 1.7, 1.7 + S.recovery_timeout_s + 0.01, [D(Fault.DRIVE_FAULT)]) \
        is State.FAULT


def test_a_stop_request_ends_in_stopping_and_never_recovers():
    sup = tracking()
    sup.request_stop(1.0, "SIGTERM")
    assert sup.state is State.STOPPING
    assert run(sup, 1.0, 3.0) is State.STOPPING


def test_the_event_list_is_bounded():
    sup = Supervisor(S, max_events=8)
    sup.ready(0.0)
    sup.start(0.0)
    for k in range(50):
        sup.update(1.0 + k, [D(Fault.IMU_LOST)], False, True)
        sup.update(1.5 + k, [], False, True)
    assert len(sup.events) == 8


# ---- the stop ramp -------------------------------------------------------------------------

def test_ramp_down_keeps_the_curvature_and_reaches_zero_at_the_configured_deceleration():
    step = S.stop_decel_mps2 * PERIOD
    sp = CrawlerSetpoint(left_mps=0.4, right_mps=0.8)
    n = 0
    while sp.right_mps or sp.left_mps:
        nxt = ramp_down(sp, step)
        assert nxt.right_mps * 0.4 == pytest.approx(nxt.left_mps * 0.8)
        assert abs(sp.right_mps) - abs(nxt.right_mps) <= step + 1e-12
        sp, n = nxt, n + 1
    assert n == math.ceil(0.8 / step)


def test_estimate_fields_used_by_the_monitor_exist():
    e = Estimate(0.0, Pose(x_m=0, y_m=0, theta_rad=0),
                 BodyVelocity(vx_mps=0, vy_mps=0, omega_radps=0), VirtualModel(0, 0, 0.3),
                 np.eye(3) * 1e-4)
    assert position_sigma(e.pose_covariance) == pytest.approx(math.sqrt(2e-4))


def test_rejections_of_fixes_close_to_the_estimate_are_no_gnss_jump():
    """A run of fixes a few cm off (the RTK gate is tight: the estimator's own transient
    after a stall or a fault) is not the receiver jumping; it must be gnss_jump_min_m off."""
    d = FaultDetectors(S, 1.0)
    seen = []
    for k in range(1, 1000):  # a fix every 200 cycles, each rejected
        t = 1.0 + k * PERIOD
        rejected = k // 200
        seen.append(Fault.GNSS_JUMP in faults(d.check(obs(
            t, gnss_rejected=rejected, gnss_rejected_offset_m=0.5 * S.gnss_jump_min_m), True)))
    assert not any(seen)
    hits = [Fault.GNSS_JUMP in faults(d.check(obs(
        2.0 + k * PERIOD, gnss_rejected=4 + k, gnss_rejected_offset_m=S.gnss_jump_min_m), True))
        for k in range(1, 4)]
    assert hits == [False, False, True]


def test_gate_rejections_right_after_a_loop_stall_are_not_a_gnss_jump():
    from daemon.safety.detectors import STALL_SETTLE_S

    d = FaultDetectors(S, 0.0)
    assert d.check(obs(1.0), True) == []
    t0 = 2.0  # the loop stalled for a second; then cycles every 1 ms, fixes rejected
    n = round(STALL_SETTLE_S / PERIOD)
    rejected = 0
    for k in range(n):
        if k % 100 == 0:
            rejected += 1
        assert d.check(obs(t0 + k * PERIOD, gnss_rejected=rejected), True) == []
    later = []
    for k in range(S.gnss_jump_rejections):
        rejected += 1
        later.append(Fault.GNSS_JUMP in faults(d.check(
            obs(t0 + (n + 1 + k) * PERIOD, gnss_rejected=rejected), True)))
    assert later == [False] * (S.gnss_jump_rejections - 1) + [True]


def test_gate_rejections_while_a_drive_s_feedback_is_lost_are_not_a_gnss_jump():
    """The odometry missed motion, not the receiver: the fixes disagree with the pose until
    the EKF re-anchors. A GNSS jump (not recoverable) would stop the vehicle for good."""
    from daemon.safety.detectors import STALL_SETTLE_S

    d = FaultDetectors(S, 0.0)
    rejected, lost_from, seen = 0, 1.0, set()
    for k in range(1, round((0.5 + STALL_SETTLE_S) / PERIOD)):
        t = lost_from + k * PERIOD  # feedback lost for 0.5 s, a fix rejected every 50 ms
        rejected += k % 50 == 0
        left = replace(healthy(t, 5), last_feedback_s=lost_from) if k < 500 else healthy(t)
        seen |= faults(d.check(obs(t, left=left, gnss_rejected=rejected), True))
    assert Fault.DRIVE_FEEDBACK_LOST in seen and Fault.GNSS_JUMP not in seen
    n = round(STALL_SETTLE_S / PERIOD)
    for k in range(1, n + 4):  # settled: a run of rejections is a jump again
        hit = Fault.GNSS_JUMP in faults(d.check(
            obs(t + k * PERIOD, gnss_rejected=rejected + max(0, k - n)), True))
        assert hit == (k - n >= S.gnss_jump_rejections)


def test_inputs_the_loop_did_not_read_while_it_stalled_are_judged_from_its_end():
    """A host that did not schedule the loop for 150 ms: the first cycle after it sees every
    input 150 ms old. No fault for that; a drive still silent is caught its deadline later."""
    d = FaultDetectors(S, 0.0)
    for k in range(1, 100):
        assert d.check(obs(k * PERIOD), True) == []
    before = 99 * PERIOD
    stale = {"left": replace(healthy(before, 99), last_heartbeat_s=before),
             "right": replace(healthy(before, 99), last_heartbeat_s=before),
             "last_fix_s": before, "last_imu_s": before, "mavlink_heartbeat_s": before}
    resumed = before + 0.15
    assert d.check(obs(resumed, **stale), True) == []
    silent = []
    for k in range(1, 60):
        t = resumed + k * PERIOD
        left = replace(healthy(t, 99), last_feedback_s=before)  # position frozen, too
        silent.append((t - resumed, faults(d.check(obs(t, left=left), True))))
    lost = next(age for age, found in silent if Fault.DRIVE_FEEDBACK_LOST in found)
    frozen = next(age for age, found in silent if Fault.DRIVE_FEEDBACK_FROZEN in found)
    assert S.feedback_timeout_s < lost <= S.feedback_timeout_s + PERIOD + 1e-9
    assert S.feedback_frozen_s < frozen <= S.feedback_frozen_s + PERIOD + 1e-9


@pytest.mark.parametrize("fault, failed", [(Fault.DRIVE_FEEDBACK_LOST, False),
                                           (Fault.GNSS_JUMP, True)])
def test_a_stop_request_while_a_fault_is_waited_out_is_a_failure_only_if_it_was_final(
        fault, failed):
    """`crawlerd run`'s exit code (README "Safety supervisor"): SIGTERM while a recoverable
    fault is waited out is a clean stop (exit 0); after a fault that allows no recovery the
    run failed (exit 1, the unit shows failed)."""
    from types import SimpleNamespace

    from daemon.service.daemon import Daemon

    sup = tracking()
    sup.update(1.0, [D(fault)], False, True)
    sup.update(1.1, [], True, False)
    assert sup.state is State.FAULT
    sup.request_stop(1.2, "SIGTERM")
    assert not sup.recoverable
    cause = Daemon.unrecovered_fault(SimpleNamespace(safety=SimpleNamespace(supervisor=sup)))
    assert (cause is not None) is failed
    if failed:
        assert fault.value in cause


def test_a_requested_stop_is_info_and_a_fault_stop_a_warning_in_the_journal(caplog):
    """`journalctl -p warning` shows the faults, not every systemctl stop."""
    import logging

    caplog.set_level(logging.INFO, logger="crawlerd.supervisor")
    sup = tracking()
    sup.request_stop(1.0, "SIGTERM")
    faulted = tracking()
    faulted.update(1.0, [D(Fault.DRIVE_FEEDBACK_LOST)], False, True)
    levels = {r.getMessage().split(": ", 1)[1]: r.levelname for r in caplog.records
              if "-> stopping" in r.getMessage()}
    assert levels == {"SIGTERM": "INFO", "drive_feedback_lost (test)": "WARNING"}

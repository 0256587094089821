"""Fault detectors: what the loop saw this cycle → the faults active now, each with a cause.

Pure: no I/O, no clock of its own. The loop builds one `Observation` per cycle from what the
drives, the sensor link and the estimator already hold (DriveHealth and BusHealth are cheap
snapshots), and `FaultDetectors.check` compares it with the configured deadlines. A detector
that needs history (a frozen encoder, a run of GNSS rejections, overruns in a window) keeps
it here, bounded.

Each fault has a reaction (DEGRADE: go on at reduced speed for a while; STOP: controlled stop)
and a recovery rule (RECOVERABLE or NOT_ALLOWED); the state machine (daemon/safety/states.py)
acts on them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

from drivers.ports.drives import BusHealth, DriveHealth
from drivers.ports.samples import CrawlerSetpoint, ImuSample


class Reaction(Enum):
    DEGRADE = "degrade"
    STOP = "stop"


class Fault(Enum):
    """Every fault the supervisor knows; the value is the name used in logs and the matrix."""

    DRIVE_FEEDBACK_LOST = "drive_feedback_lost"
    DRIVE_FEEDBACK_FROZEN = "drive_feedback_frozen"
    DRIVE_HEARTBEAT_LOST = "drive_heartbeat_lost"
    DRIVE_FAULT = "drive_fault"
    DRIVE_DISABLED = "drive_disabled"
    CAN_SEND_FAILED = "can_send_failed"
    CAN_ERROR_FRAMES = "can_error_frames"
    GNSS_LOST = "gnss_lost"
    GNSS_JUMP = "gnss_jump"
    IMU_LOST = "imu_lost"
    IMU_FROZEN = "imu_frozen"
    MAVLINK_LOST = "mavlink_lost"
    ESTIMATOR_DIVERGED = "estimator_diverged"
    TRACKING_ERROR = "tracking_error"
    LOOP_OVERRUN = "loop_overrun"


DEGRADING = frozenset({Fault.GNSS_LOST, Fault.IMU_LOST, Fault.IMU_FROZEN})
"""Faults the vehicle rides out at reduced speed (odometry + the remaining sensor); all the
others stop it."""

NOT_RECOVERABLE = frozenset({Fault.GNSS_JUMP, Fault.ESTIMATOR_DIVERGED, Fault.TRACKING_ERROR})
"""After these the vehicle is not where the daemon thinks (or cannot tell): driving on would
steer by a wrong pose, so it stays stopped until an operator restarts it."""

DRIVE_STATE = frozenset({Fault.DRIVE_FAULT, Fault.DRIVE_DISABLED})
"""Cleared by the recovery itself (fault reset + re-enable), so not waited out before it."""


LOOP_STALL_S = 0.1
"""A gap this long between two cycles is a stall of the loop. The inputs' deadlines are not
judged across it (their ages count from the first cycle after it, as from the start): what
the loop did not read while it stood still, in a process or a machine that was not scheduled,
is no drive or sensor gone quiet, and stopping on it stopped the systemd test's vehicle on a
loaded host. Any fault still there is detected its deadline after the stall ends. And at
0.4 m/s the pose moves 4 cm in a stall, twice an RTK fix's σ, without a history row ..."""
STALL_SETTLE_S = 0.6
"""... after which the estimator's gate rejections do not count as a GNSS jump for this long
(the estimator's GNSS history, history_s):
the fixes whose time of validity fell in the stall have no history rows to be compared with
(the EKF compares them with the pose before the stall), so a few in a row are rejected
although the receiver is right. The same holds while a drive's feedback is lost or frozen,
and this long after: the odometry missed motion, so the fixes disagree with it (the EKF
re-anchors on them after its own run of rejections); counted, that run stopped the 30-minute
soak's vehicle for good after an injected TPDO loss."""
ODOMETRY_FAULTS = frozenset({Fault.DRIVE_FEEDBACK_LOST, Fault.DRIVE_FEEDBACK_FROZEN})


def reaction(fault: Fault) -> Reaction:
    return Reaction.DEGRADE if fault in DEGRADING else Reaction.STOP


@dataclass(frozen=True, slots=True)
class SafetySettings:
    """Detection deadlines and reactions: config `safety` (daemon/config/schema.py
    SafetySection, where each is defined; README "Safety supervisor")."""

    feedback_timeout_s: float
    feedback_frozen_s: float
    frozen_min_speed_mps: float
    drive_heartbeat_timeout_s: float
    can_send_fail_s: float
    can_error_frames_max: int
    can_error_window_s: float
    gnss_timeout_s: float
    gnss_jump_rejections: int
    gnss_jump_min_m: float
    imu_timeout_s: float
    imu_frozen_samples: int
    mavlink_timeout_s: float
    max_position_sigma_m: float
    max_tracking_error_m: float
    overruns_max: int
    overrun_window_s: float
    degraded_speed_ratio: float
    degraded_max_s: float
    stop_decel_mps2: float
    recovery_hold_s: float
    recovery_timeout_s: float
    reset_drive_faults: bool
    max_recoveries: int

    def recoverable(self, fault: Fault) -> bool:
        if fault is Fault.DRIVE_FAULT:
            return self.reset_drive_faults
        return fault not in NOT_RECOVERABLE


@dataclass(slots=True)
class Observation:
    """One cycle's inputs to the detectors; times on the loop's injected clock, None = never.
    Not frozen: one is built every cycle, and a frozen dataclass's 15 object.__setattr__
    calls cost 4 times plain stores; nothing changes one after it is built."""

    t_s: float
    left: DriveHealth
    right: DriveHealth
    bus: BusHealth
    setpoint: CrawlerSetpoint  # last sent (frozen feedback is judged while commanding motion)
    last_fix_s: float | None
    last_imu_s: float | None
    imu: ImuSample | None  # arrived this cycle
    gnss_accepted: int  # fixes the estimator fused so far
    gnss_rejected: int  # fixes its gate rejected so far
    gnss_rejected_offset_m: float  # the last rejected fix's distance from the estimate
    mavlink_heartbeat_s: float | None
    position_sigma_m: float | None  # √(σx² + σy²) of the estimate; nan if not finite
    tracking_error_m: float | None
    deadline_misses: int


@dataclass(frozen=True, slots=True)
class Detection:
    fault: Fault
    detail: str


class _Frozen:
    """A feedback position that has not changed while the track is commanded to move."""

    __slots__ = ("position", "since_s")

    def __init__(self) -> None:
        self.position: int | None = None
        self.since_s = 0.0

    def stuck_for(self, t: float, position: int | None, moving: bool) -> float:
        if position != self.position or not moving:
            self.position = position
            self.since_s = t
        return t - self.since_s


class FaultDetectors:
    """`check(obs, engaged)` → the faults active now. `engaged`: the drives are meant to be
    enabled and following setpoints (TRACKING, DEGRADED, STOPPING); drive-state faults and
    frozen feedback are only judged then."""

    def __init__(self, settings: SafetySettings, start_s: float) -> None:
        self.s = settings
        self.start_s = start_s
        self._frozen = {"left": _Frozen(), "right": _Frozen()}
        self._emcy = {"left": 0, "right": 0}
        self._error_frames: deque[float] = deque(maxlen=max(settings.can_error_frames_max, 1))
        self._error_frames_seen = 0
        self._overruns: deque[float] = deque(maxlen=max(settings.overruns_max, 1))
        self._misses_seen = 0
        self._accepted_seen = self._rejected_seen = 0
        self._rejection_run = 0
        self._last_t = start_s
        self._judged_from_s = start_s  # the start, or the first cycle after a loop stall
        self._settle_until = -math.inf
        self._imu_last: tuple[float, float, float] | None = None
        self._imu_repeats = 0
        self._gyro_repeats = 0

    def rearm(self, obs: Observation) -> None:
        """Forget past EMCYs and rejection runs (after a recovery); keep counters aligned."""
        self._emcy = {"left": obs.left.emcy_count, "right": obs.right.emcy_count}
        self._rejection_run = 0

    def _age(self, t: float, last: float | None) -> float:
        """Time since `last`, counted at the earliest from the start (what came before it,
        during bring-up, was polled at another rate) or from the end of a loop stall."""
        since = self._judged_from_s
        return t - (since if last is None else max(last, since))

    def check(self, obs: Observation, engaged: bool) -> list[Detection]:
        found: list[Detection] = []
        if obs.t_s - self._last_t > LOOP_STALL_S:
            self._judged_from_s = obs.t_s
            self._settle_until = obs.t_s + STALL_SETTLE_S
        self._last_t = obs.t_s
        self._drives(obs, engaged, found)
        if found and any(d.fault in ODOMETRY_FAULTS for d in found):
            self._settle_until = obs.t_s + STALL_SETTLE_S
        self._bus(obs, found)
        self._sensors(obs, found)
        self._estimate(obs, engaged, found)
        self._loop(obs, found)
        return found

    def _drives(self, obs: Observation, engaged: bool, found: list[Detection]) -> None:
        s, t = self.s, obs.t_s
        for side, d, speed in (("left", obs.left, obs.setpoint.left_mps),
                               ("right", obs.right, obs.setpoint.right_mps)):
            if self._age(t, d.last_feedback_s) > s.feedback_timeout_s:
                found.append(Detection(Fault.DRIVE_FEEDBACK_LOST,
                                       f"{side} drive: no TPDO1 for "
                                       f"{self._age(t, d.last_feedback_s) * 1e3:.0f} ms"))
            stuck = min(self._frozen[side].stuck_for(
                t, d.position, engaged and abs(speed) >= s.frozen_min_speed_mps),
                t - self._judged_from_s)
            if stuck > s.feedback_frozen_s:
                found.append(Detection(Fault.DRIVE_FEEDBACK_FROZEN,
                                       f"{side} drive: position frozen {stuck * 1e3:.0f} ms "
                                       f"at {speed:.2f} m/s commanded"))
            if self._age(t, d.last_heartbeat_s) > s.drive_heartbeat_timeout_s:
                found.append(Detection(Fault.DRIVE_HEARTBEAT_LOST,
                                       f"{side} drive: no heartbeat for "
                                       f"{self._age(t, d.last_heartbeat_s):.2f} s"))
            new_emcy = d.emcy_count > self._emcy[side]
            self._emcy[side] = d.emcy_count
            if engaged and (d.fault or new_emcy):
                code = "" if d.emcy_code is None else f", EMCY 0x{d.emcy_code:04X}"
                found.append(Detection(Fault.DRIVE_FAULT, f"{side} drive: "
                                       f"{'fault' if d.fault else 'emergency'}{code}"))
            elif engaged and not d.enabled:
                found.append(Detection(Fault.DRIVE_DISABLED,
                                       f"{side} drive left operation enabled"))

    def _bus(self, obs: Observation, found: list[Detection]) -> None:
        s, t, b = self.s, obs.t_s, obs.bus
        if b.last_send_error_s is not None and (
                b.last_send_ok_s is None or b.last_send_ok_s < b.last_send_error_s):
            failing = t - b.last_send_error_s
            ok_s = self.start_s if b.last_send_ok_s is None else b.last_send_ok_s
            if t - ok_s > s.can_send_fail_s:
                found.append(Detection(Fault.CAN_SEND_FAILED,
                                       f"CAN sends failing for {(t - ok_s) * 1e3:.0f} ms "
                                       f"({b.send_errors} refused, last {failing * 1e3:.0f} ms "
                                       "ago)"))
        for _ in range(min(b.error_frames - self._error_frames_seen, s.can_error_frames_max)):
            self._error_frames.append(t)
        self._error_frames_seen = b.error_frames
        window = self._error_frames
        if (len(window) >= s.can_error_frames_max
                and t - window[0] <= s.can_error_window_s):
            found.append(Detection(Fault.CAN_ERROR_FRAMES,
                                   f"{len(window)} CAN error frames within "
                                   f"{s.can_error_window_s * 1e3:.0f} ms"))

    def _sensors(self, obs: Observation, found: list[Detection]) -> None:
        s, t = self.s, obs.t_s
        if self._age(t, obs.last_fix_s) > s.gnss_timeout_s:
            found.append(Detection(Fault.GNSS_LOST, f"no GNSS fix for "
                                   f"{self._age(t, obs.last_fix_s):.2f} s"))
        if obs.gnss_accepted > self._accepted_seen or t < self._settle_until:
            self._rejection_run = 0  # a fix fused again, or the odometry settling: no run
        if obs.gnss_rejected_offset_m >= s.gnss_jump_min_m:  # nan: not a jump either
            self._rejection_run += obs.gnss_rejected - self._rejected_seen
        self._accepted_seen, self._rejected_seen = obs.gnss_accepted, obs.gnss_rejected
        if self._rejection_run >= s.gnss_jump_rejections:
            found.append(Detection(Fault.GNSS_JUMP, f"{self._rejection_run} GNSS fixes in a "
                                   "row rejected by the estimator's gate, the last "
                                   f"{obs.gnss_rejected_offset_m:.2f} m off"))
        if self._age(t, obs.last_imu_s) > s.imu_timeout_s:
            found.append(Detection(Fault.IMU_LOST, f"no IMU sample for "
                                   f"{self._age(t, obs.last_imu_s) * 1e3:.0f} ms"))
        if obs.imu is not None:
            values = (obs.imu.gyro_z_radps, obs.imu.accel_x_mps2, obs.imu.accel_y_mps2)
            last = self._imu_last
            self._imu_repeats = self._imu_repeats + 1 if values == last else 0
            # a gyro stuck while the accelerometer lives (a hung rate channel): its noise
            # all but never repeats a value, even quantised to SCALED_IMU's 1 mrad/s (for a
            # gyro of σ ≥ 3 mrad/s per sample; a quieter one needs HIGHRES_IMU's floats)
            same_gyro = last is not None and values[0] == last[0]
            self._gyro_repeats = self._gyro_repeats + 1 if same_gyro else 0
            self._imu_last = values
        if self._imu_repeats >= s.imu_frozen_samples:
            found.append(Detection(Fault.IMU_FROZEN, f"IMU repeated the same sample "
                                   f"{self._imu_repeats} times"))
        elif self._gyro_repeats >= s.imu_frozen_samples:
            found.append(Detection(Fault.IMU_FROZEN, f"gyro repeated the same rate "
                                   f"{self._gyro_repeats} times while the accelerometer "
                                   "changed"))
        if self._age(t, obs.mavlink_heartbeat_s) > s.mavlink_timeout_s:
            found.append(Detection(Fault.MAVLINK_LOST, f"no MAVLink HEARTBEAT for "
                                   f"{self._age(t, obs.mavlink_heartbeat_s):.1f} s"))

    def _estimate(self, obs: Observation, engaged: bool, found: list[Detection]) -> None:
        sigma = obs.position_sigma_m
        if sigma is not None and not sigma <= self.s.max_position_sigma_m:
            found.append(Detection(Fault.ESTIMATOR_DIVERGED,
                                   f"position σ {sigma:.2f} m beyond "
                                   f"{self.s.max_position_sigma_m} m"))
        e = obs.tracking_error_m
        if engaged and e is not None and not e <= self.s.max_tracking_error_m:
            found.append(Detection(Fault.TRACKING_ERROR, f"tracking error {e:.2f} m beyond "
                                   f"{self.s.max_tracking_error_m} m"))

    def _loop(self, obs: Observation, found: list[Detection]) -> None:
        s, t = self.s, obs.t_s
        if obs.deadline_misses > self._misses_seen:  # one late cycle, however late
            self._overruns.append(t)
            self._misses_seen = obs.deadline_misses
        w = self._overruns
        if len(w) >= s.overruns_max and t - w[0] <= s.overrun_window_s:
            found.append(Detection(Fault.LOOP_OVERRUN, f"{len(w)} cycles overran their "
                                   f"period within {s.overrun_window_s:.1f} s"))


def position_sigma(covariance: object) -> float | None:
    """√(σx² + σy²) from a pose covariance over (x, y, θ); nan when not finite."""
    if covariance is None:
        return None
    value = float(covariance[0, 0] + covariance[1, 1])  # type: ignore[index]
    return math.sqrt(value) if value >= 0 else math.nan

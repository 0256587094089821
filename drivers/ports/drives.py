"""What the real-time loop needs from the two track drives, whatever protocol they speak.

The loop calls, once per cycle: poll() → (control) → send() → sync(), and heartbeat(now)
every cycle (the implementation decides when a frame is due). bring_up() is the one blocking
call, made before the loop starts or to recover a drive that stopped. A CANopen CiA 402 pair
(drivers/canopen/drives.py) implements it; an ODrive "CAN Simple" pair can implement it too
(sync and heartbeat may be no-ops there).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from drivers.ports.samples import CrawlerSetpoint, TrackSample


class DriveError(Exception):
    """A drive could not be brought to, or kept in, the state the loop needs."""

    def __init__(self, node: int, state: str, detail: str) -> None:
        super().__init__(f"drive node {node} (state {state!r}): {detail}")
        self.node = node
        self.state = state
        self.detail = detail


class DriveConfigError(DriveError):
    """The drive did not answer its configuration, refused it, or is not the expected kind."""


class DriveEnableError(DriveError):
    """The drive answered but did not walk to operation enabled: stuck in `state`."""


@dataclass(frozen=True, slots=True)
class DriveStatus:
    """One drive as the daemon last saw it (for the supervisor and the log)."""

    node_id: int
    state: str  # CiA 402 state name, "unknown" before the first statusword
    fault: bool
    last_emcy_code: int | None  # last emergency code received; 0x0000 = error reset
    active_emcy_codes: tuple[int, ...]
    link_state: str  # CANopen: NMT state from the drive's heartbeat
    frames_rx: int
    frames_tx: int
    rejected: int  # frames or setpoints refused (bad DLC, out of range, non-finite)
    clamped: int  # setpoints limited to the configured speed range
    position_jumps: int  # feedback positions no belt could reach in the time: re-anchored
    last_feedback_s: float | None  # injected clock at the last accepted speed/position
    last_heartbeat_s: float | None  # injected clock at the drive's last heartbeat


@dataclass(slots=True)
class DriveHealth:
    """What the safety supervisor reads every cycle: cheap to build, no copies of logs.
    Not frozen, as BusHealth: built twice per cycle, a frozen dataclass's __init__ (one
    object.__setattr__ per field) cost 4 times a plain one's, and no reader keeps or
    changes one past the cycle it was built for.

    `emcy_count` counts emergencies received (a repeated code is a new one); `position` is
    the raw feedback position (a frozen encoder repeats it); times are the injected clock.
    """

    enabled: bool  # reported operation enabled
    fault: bool  # statusword fault or fault reaction active
    emcy_count: int
    emcy_code: int | None
    last_feedback_s: float | None
    last_heartbeat_s: float | None
    position: int | None


@dataclass(slots=True)
class BusHealth:
    """Bus-level trouble since start: error frames received and sends python-can refused."""

    error_frames: int
    send_errors: int
    last_send_error_s: float | None
    last_send_ok_s: float | None


@dataclass(frozen=True, slots=True)
class TrackDrivesStatus:
    left: DriveStatus
    right: DriveStatus


class TrackDrives(ABC):
    """A left and a right track drive on one bus, in SI units (belt m/s, m)."""

    @abstractmethod
    def bring_up(self, timeout_s: float) -> None:
        """Configure both drives and enable them with a zero target, blocking.

        Raises a DriveError subclass naming the node and the state it got stuck in; on failure
        both drives are left disabled. The implementation keeps the daemon's liveness signal
        going while it blocks; the loop must call heartbeat(now) again as soon as it returns.
        """

    @abstractmethod
    def poll(self) -> TrackSample | None:
        """Drain received frames without blocking; a sample once both drives reported anew."""

    @abstractmethod
    def send(self, setpoint: CrawlerSetpoint) -> None:
        """One speed command per drive. Zero unless the drive is enabled and was brought up."""

    @abstractmethod
    def sync(self) -> None:
        """Mark the sampling instant of this cycle (CANopen: the SYNC frame)."""

    @abstractmethod
    def heartbeat(self, now_s: float) -> None:
        """Produce the daemon's liveness signal if one is due at `now_s`."""

    @abstractmethod
    def quick_stop(self) -> None:
        """Brake both tracks on the drives' quick-stop ramp; stays stopped until bring_up."""

    @abstractmethod
    def disable(self) -> None:
        """Remove power from both motors; stays disabled until bring_up."""

    @abstractmethod
    def release(self, timeout_s: float) -> list[str]:
        """After disable(), before the daemon exits: stop each drive at rest from watching
        the daemon's liveness signal, so that a clean exit is no fault on the drives
        (bring_up arms it again). A drive that does not confirm it is at rest stays watched.
        Blocks at most about `timeout_s`; returns what stayed watched and why (empty: all
        released)."""

    @abstractmethod
    def status(self) -> TrackDrivesStatus:
        """Per-drive state, fault, emergency and frame counters."""

    @abstractmethod
    def health(self) -> tuple[DriveHealth, DriveHealth, BusHealth]:
        """(left, right, bus) for the per-cycle fault detectors; cheap, never raises."""

    @abstractmethod
    def recover_step(self) -> bool:
        """One non-blocking step of re-enabling both drives (fault reset, then the CiA 402
        walk), for use from the loop after a stop; True once both are operation enabled
        and streaming setpoints again."""

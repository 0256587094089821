"""The controllers crawlerd can run, all on one interface:
`command(t, desired, pose, model) → setpoint`, where desired = trajectory.at(t), evaluated
once per cycle by the caller (which also needs it for errors and telemetry).

- `proposed`: the virtual-robot law with the observed (or estimated) virtual model.
- `proposed-ff`: the same with α̇ fed forward, gains by design and a bounded approach for
  large errors (daemon/core/law_ff.py).
- `conventional`: the same law on the vehicle centre with the ideal model (the paper's baseline).
- `fixed-icr`: the virtual-robot law with a constant model identified offline (Martinez 2005).
- `pure-pursuit`: geometric path following with a time-based carrot, ideal kinematics
  (what ArduPilot Rover and Nav2 users run).
- `rover-pivot`: ArduPilot Rover's skid-steer waypoint behaviour, pivot turns included
  (daemon/core/rover_pivot.py).

On a path's rest segments (V_od = 0: stops, holds, pivots) the virtual-robot controllers
run eq. 15r (daemon/core/law.py) with their own model: `proposed` with the observed T̄ and
Ō, `conventional` with T and O, `fixed-icr` with its identified model. `pure-pursuit` has
no carrot at rest: it turns to θ_od by the same eq. 15r with the ideal model and holds the
along-track position, and its carrot never runs past the end of the current run (it would
cut through a pivot's corner).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from daemon.core.kinematics import VirtualModel, crawler_speeds
from daemon.core.law import Gains, RestSettings, TrackingErrors, VirtualRobotLaw
from daemon.core.law_ff import FeedForwardLaw, FeedForwardSettings
from daemon.core.path import PathTrajectory
from daemon.core.pursuit import PurePursuitSettings, carrot_curvature
from daemon.core.rover_pivot import RoverPivotController, RoverPivotSettings
from daemon.core.trajectory import DesiredState, SplineTrajectory
from drivers.ports.geometry import to_body, wrap_angle
from drivers.ports.samples import CrawlerSetpoint, Pose

CONTROLLER_NAMES = ("proposed", "proposed-ff", "conventional", "fixed-icr", "pure-pursuit",
                    "rover-pivot")
Trajectory = SplineTrajectory | PathTrajectory


class VirtualRobotController:
    """Eqs. 10–15 each cycle; `fixed_model` replaces the observed model when given."""

    def __init__(self, gains: Gains, fixed_model: VirtualModel | None = None,
                 rest: RestSettings | None = None,
                 law: VirtualRobotLaw | FeedForwardLaw | None = None) -> None:
        self.law = law or VirtualRobotLaw(gains, rest)
        self.fixed_model = fixed_model
        self.errors: TrackingErrors | None = None

    def command(self, t: float, desired: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint:
        setpoint, self.errors = self.law.command(pose, self.fixed_model or model, desired)
        return setpoint

    def retune(self, tuning: ControllerTuning) -> None:
        """A live reload: eq. 15's gains (15a/b's design) and eq. 15r's from the next cycle
        on."""
        self.law.retune(tuning.gains, tuning.rest, tuning.feed_forward)


@dataclass(frozen=True, slots=True)
class ControllerTuning:
    """A live reload's controller settings: each controller takes what it uses."""

    gains: Gains
    pure_pursuit: PurePursuitSettings
    rest: RestSettings
    feed_forward: FeedForwardSettings | None = None


class Controller(Protocol):
    """What the loop runs: a setpoint from the desired state, the pose and the model."""

    fixed_model: VirtualModel | None

    def command(self, t: float, desired: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint: ...

    def retune(self, tuning: ControllerTuning) -> None:
        """A live reload: take what this controller uses of `tuning`."""
        ...


def build_controller(name: str, gains: Gains, tread_m: float, trajectory: Trajectory,
                     pure_pursuit: PurePursuitSettings,
                     fixed_model: VirtualModel | None = None,
                     rest: RestSettings | None = None,
                     rover_pivot: RoverPivotSettings | None = None,
                     feed_forward: FeedForwardSettings | None = None
                     ) -> VirtualRobotController | PurePursuitController | RoverPivotController:
    """The named controller; `fixed-icr` needs its identified model, `proposed-ff` takes
    its designed gains (`feed_forward`, else `gains`)."""
    if name == "proposed":
        return VirtualRobotController(gains, None, rest)
    if name == "proposed-ff":
        law = FeedForwardLaw(feed_forward or FeedForwardSettings(gains), rest)
        return VirtualRobotController(gains, None, rest, law)
    if name == "conventional":
        return VirtualRobotController(gains, VirtualModel.ideal(tread_m), rest)
    if name == "fixed-icr":
        if fixed_model is None:
            raise ValueError("fixed-icr needs an identified model (controller.fixed_icr.model)")
        return VirtualRobotController(gains, fixed_model, rest)
    if name == "pure-pursuit":
        return PurePursuitController(trajectory, tread_m, pure_pursuit, rest)
    if name == "rover-pivot":
        return RoverPivotController(trajectory, tread_m, pure_pursuit,
                                    rover_pivot or RoverPivotSettings())
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")


class PurePursuitController:
    """Steers onto the arc through a carrot on the path; speed keeps to the path's timing."""

    def __init__(self, trajectory: Trajectory, tread_m: float,
                 settings: PurePursuitSettings, rest: RestSettings | None = None) -> None:
        self.trajectory = trajectory
        self.fixed_model = VirtualModel.ideal(tread_m)
        self.settings = settings
        self.rest = rest or RestSettings()
        self.errors: TrackingErrors | None = None

    def retune(self, tuning: ControllerTuning) -> None:
        """A live reload: the lookahead, along-track gain and eq. 15r from the next cycle on."""
        self.settings = tuning.pure_pursuit
        self.rest = tuning.rest

    def command(self, t: float, now: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint:
        if now.speed_mps <= 0.0:
            return self._at_rest(now, pose)
        s = self.settings
        curvature = carrot_curvature(self.trajectory, t, now, pose, s)
        x_e, y_e = to_body(now.x_m - pose.x_m, now.y_m - pose.y_m, pose.theta_rad)
        speed = now.speed_mps + s.along_track_gain_per_s * x_e
        theta_e = wrap_angle(now.theta_rad - pose.theta_rad)
        self.errors = TrackingErrors(x_e, y_e, theta_e, speed, speed * curvature)
        return crawler_speeds(speed, speed * curvature, self.fixed_model)

    def _at_rest(self, now: DesiredState, pose: Pose) -> CrawlerSetpoint:
        """Eq. 15r with the ideal model: turn to θ_od, hold the along-track position."""
        x_e, y_e = to_body(now.x_m - pose.x_m, now.y_m - pose.y_m, pose.theta_rad)
        theta_e = wrap_angle(now.theta_rad - pose.theta_rad)
        speed = self.settings.along_track_gain_per_s * x_e
        omega = self.rest.omega(now, theta_e)
        self.errors = TrackingErrors(x_e, y_e, theta_e, speed, omega)
        return crawler_speeds(speed, omega, self.fixed_model)

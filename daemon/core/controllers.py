"""The controllers crawlerd can run, all on one interface:
`command(t, desired, pose, model) → setpoint`, where desired = trajectory.at(t), evaluated
once per cycle by the caller (which also needs it for errors and telemetry).

- `proposed`: the virtual-robot law with the observed (or estimated) virtual model.
- `conventional`: the same law on the vehicle centre with the ideal model (the paper's baseline).
- `fixed-icr`: the virtual-robot law with a constant model identified offline (Martinez 2005).
- `pure-pursuit`: geometric path following with a time-based carrot, ideal kinematics
  (what ArduPilot Rover and Nav2 users run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from daemon.core.kinematics import VirtualModel, crawler_speeds
from daemon.core.law import Gains, TrackingErrors, VirtualRobotLaw
from daemon.core.trajectory import DesiredState, SplineTrajectory
from drivers.ports.samples import CrawlerSetpoint, Pose

CONTROLLER_NAMES = ("proposed", "conventional", "fixed-icr", "pure-pursuit")


class VirtualRobotController:
    """Eqs. 10–15 each cycle; `fixed_model` replaces the observed model when given."""

    def __init__(self, gains: Gains, fixed_model: VirtualModel | None = None) -> None:
        self.law = VirtualRobotLaw(gains)
        self.fixed_model = fixed_model
        self.errors: TrackingErrors | None = None

    def command(self, t: float, desired: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint:
        setpoint, self.errors = self.law.command(pose, self.fixed_model or model, desired)
        return setpoint

    def retune(self, tuning: ControllerTuning) -> None:
        """A live reload: eq. 15's gains from the next cycle on."""
        self.law.gains = tuning.gains


@dataclass(frozen=True, slots=True)
class PurePursuitSettings:
    """Lookahead = speed × lookahead_time_s within [min, max]_lookahead_m, and the speed's
    along-track correction: config `controller.pure_pursuit` (Nav2's defaults there)."""

    lookahead_time_s: float
    min_lookahead_m: float
    max_lookahead_m: float
    along_track_gain_per_s: float


@dataclass(frozen=True, slots=True)
class ControllerTuning:
    """A live reload's controller settings: each controller takes what it uses."""

    gains: Gains
    pure_pursuit: PurePursuitSettings


class Controller(Protocol):
    """What the loop runs: a setpoint from the desired state, the pose and the model."""

    fixed_model: VirtualModel | None

    def command(self, t: float, desired: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint: ...

    def retune(self, tuning: ControllerTuning) -> None:
        """A live reload: take what this controller uses of `tuning`."""
        ...


def build_controller(name: str, gains: Gains, tread_m: float, trajectory: SplineTrajectory,
                     pure_pursuit: PurePursuitSettings,
                     fixed_model: VirtualModel | None = None
                     ) -> VirtualRobotController | PurePursuitController:
    """The named controller; `fixed-icr` needs its identified model."""
    if name == "proposed":
        return VirtualRobotController(gains)
    if name == "conventional":
        return VirtualRobotController(gains, VirtualModel.ideal(tread_m))
    if name == "fixed-icr":
        if fixed_model is None:
            raise ValueError("fixed-icr needs an identified model (controller.fixed_icr.model)")
        return VirtualRobotController(gains, fixed_model)
    if name == "pure-pursuit":
        return PurePursuitController(trajectory, tread_m, pure_pursuit)
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")


class PurePursuitController:
    """Steers onto the arc through a carrot on the path; speed keeps to the path's timing."""

    def __init__(self, trajectory: SplineTrajectory, tread_m: float,
                 settings: PurePursuitSettings) -> None:
        self.trajectory = trajectory
        self.fixed_model = VirtualModel.ideal(tread_m)
        self.settings = settings
        self.errors: TrackingErrors | None = None

    def retune(self, tuning: ControllerTuning) -> None:
        """A live reload: the lookahead and along-track gain from the next cycle on."""
        self.settings = tuning.pure_pursuit

    def command(self, t: float, now: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint:
        s = self.settings
        lookahead = min(max(now.speed_mps * s.lookahead_time_s, s.min_lookahead_m),
                        s.max_lookahead_m)
        t_carrot = min(t + lookahead / now.speed_mps, self.trajectory.end_s)
        carrot = self.trajectory.at(t_carrot)
        c, sn = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        dx, dy = carrot.x_m - pose.x_m, carrot.y_m - pose.y_m
        x_l, y_l = c * dx + sn * dy, -sn * dx + c * dy
        curvature = 2.0 * y_l / max(x_l * x_l + y_l * y_l, 1e-6)
        x_e = c * (now.x_m - pose.x_m) + sn * (now.y_m - pose.y_m)
        speed = now.speed_mps + s.along_track_gain_per_s * x_e
        y_e = -sn * (now.x_m - pose.x_m) + c * (now.y_m - pose.y_m)
        theta_e = math.remainder(now.theta_rad - pose.theta_rad, math.tau)
        self.errors = TrackingErrors(x_e, y_e, theta_e, speed, speed * curvature)
        return crawler_speeds(speed, speed * curvature, self.fixed_model)

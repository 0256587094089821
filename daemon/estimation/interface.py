"""What a state estimator hands the controller each cycle, and the interface both estimators
(the filter and the paper's direct method) implement, so the loop can run either."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from daemon.core.kinematics import VirtualModel
from daemon.estimation.tuning import EstimatorTuning
from drivers.ports.samples import BodyVelocity, GnssFix, ImuSample, Pose, TrackSample

ESTIMATORS = ("filter", "direct")


@dataclass(frozen=True, slots=True)
class Estimate:
    """Pose, body velocity and virtual model at t_s; covariances where the estimator has them.

    pose_covariance is over (x, y, θ); model_covariance over (x_ō, y_ō, T̄), before the §4.3
    limits are applied to `model`. Both are as of the last covariance propagation (at most
    one IMU interval old).
    """

    t_s: float
    pose: Pose
    body: BodyVelocity
    model: VirtualModel
    pose_covariance: np.ndarray | None = None
    model_covariance: np.ndarray | None = None


class StateEstimator(Protocol):
    gnss_accepted: int
    gnss_rejected: int
    gnss_rejected_offset_m: float
    """How far the last rejected fix lay from the estimate of its time (nan: not a distance,
    e.g. a fix refused for a non-finite value)."""

    def step(self, t: float, track: TrackSample, imu: ImuSample | None,
             fix: GnssFix | None) -> Estimate:
        """One loop cycle: the encoders' sample, and an IMU sample or GNSS fix when one came."""
        ...

    def retune(self, tuning: EstimatorTuning) -> None:
        """A live reload, between two cycles: take this kind's part of `tuning`, keep the
        state."""
        ...

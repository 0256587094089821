"""Pure pursuit's geometry (Coulter 1992), shared by `pure-pursuit` and the steering of
`rover-pivot` between its pivots: the arc from the vehicle centre through a carrot on the
path, a lookahead ahead of the desired point."""

from __future__ import annotations

from dataclasses import dataclass

from daemon.core.trajectory import DesiredState
from drivers.ports.geometry import to_body
from drivers.ports.samples import Pose


@dataclass(frozen=True, slots=True)
class PurePursuitSettings:
    """Lookahead = speed × lookahead_time_s within [min, max]_lookahead_m, and the speed's
    along-track correction: config `controller.pure_pursuit` (Nav2's defaults there)."""

    lookahead_time_s: float
    min_lookahead_m: float
    max_lookahead_m: float
    along_track_gain_per_s: float


def carrot_curvature(trajectory, t: float, now: DesiredState, pose: Pose,
                     settings: PurePursuitSettings) -> float:
    """κ = 2 y_l / l² to the carrot at the lookahead (speed × lookahead_time_s, clamped)
    ahead of `now`, not past the end of the current run; (x_l, y_l) the carrot in the
    vehicle frame. `now.speed_mps` > 0."""
    s = settings
    lookahead = min(max(now.speed_mps * s.lookahead_time_s, s.min_lookahead_m),
                    s.max_lookahead_m)
    t_carrot = min(t + lookahead / now.speed_mps, trajectory.segment_span(t)[1])
    carrot = trajectory.at(t_carrot)
    x_l, y_l = to_body(carrot.x_m - pose.x_m, carrot.y_m - pose.y_m, pose.theta_rad)
    return 2.0 * y_l / max(x_l * x_l + y_l * y_l, 1e-6)

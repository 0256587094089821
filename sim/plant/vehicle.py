"""The simulated vehicle: parameters and the track–soil plant that moves it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from daemon.core.kinematics import VirtualModel, virtual_model_from_motion
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint, Pose
from sim.plant import terramechanics as tm
from sim.plant.params import VehicleParams
from sim.plant.soil import Soil


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackPair:
    """One quantity of both tracks, by name: a pair that cannot be unpacked in the wrong
    order."""

    left: float
    right: float


@dataclass(frozen=True, slots=True)
class ContactGrid:
    """Elements per track along its length and across its width."""

    along: int = 40
    across: int = 3
    min_belt_speed_mps: float = 0.05
    slip_velocity_epsilon_mps: float = 1e-4


class TrackedVehicle:
    """Planar rigid body on two tracks, moved by the soil's shear forces (never by eq. 5)."""

    def __init__(self, vehicle: VehicleParams, soil: Soil, grid: ContactGrid | None = None,
                 pose: Pose | None = None) -> None:
        self.vehicle = vehicle
        self.soil = soil
        grid = grid or ContactGrid()
        self._elements(vehicle, grid)
        self.params = self._pack(vehicle, soil, grid)
        self.state = np.zeros(tm.STATE_SIZE)
        self.state[[tm.FMAX_L, tm.FMAX_R]] = vehicle.drive_force_max_n
        if pose is not None:
            self.state[[tm.X, tm.Y, tm.THETA]] = pose.x_m, pose.y_m, pose.theta_rad

    def _elements(self, vehicle: VehicleParams, grid: ContactGrid) -> None:
        dx = vehicle.track_length_m / grid.along
        dy = vehicle.track_width_m / grid.across
        xs = -vehicle.track_length_m / 2 + dx * (np.arange(grid.along) + 0.5)
        ys = -vehicle.track_width_m / 2 + dy * (np.arange(grid.across) + 0.5)
        ex, ey, left = [], [], []
        for side in (1.0, -1.0):
            for y in ys:
                ex.extend(xs)
                ey.extend(np.full(grid.along, side * vehicle.tread_m / 2 + y))
                left.extend([side > 0] * grid.along)
        ex = np.asarray(ex)
        half_c2 = (vehicle.track_length_m ** 2 / 4 - ex ** 2) / 2
        self.geometry = np.ascontiguousarray(
            np.vstack([ex, ey, half_c2, np.asarray(left, dtype=float)]))
        self.element_area_m2 = dx * dy

    def _pack(self, vehicle: VehicleParams, soil: Soil, grid: ContactGrid) -> np.ndarray:
        p = np.zeros(tm.PARAM_SIZE)
        pressure = vehicle.ground_pressure_pa
        p[tm.P_MASS] = vehicle.mass_kg
        p[tm.P_INERTIA] = vehicle.yaw_inertia_kgm2
        p[tm.P_TAU_MAX] = soil.shear_strength_pa(pressure)
        p[tm.P_K] = soil.shear_modulus_m
        p[tm.P_AREA] = self.element_area_m2
        p[tm.P_VMIN] = grid.min_belt_speed_mps
        p[tm.P_EPS] = grid.slip_velocity_epsilon_mps
        p[tm.P_ROLL] = 2.0 * soil.compaction_resistance_n(pressure, vehicle.track_width_m)
        p[tm.P_ROLL_V] = 0.02
        p[tm.P_DRIVE_TAU] = vehicle.drive_time_constant_s
        p[tm.P_BELT_MASS] = vehicle.belt_mass_kg
        p[tm.P_HALF_L] = vehicle.track_length_m / 2
        return p

    def set_power_stages(self, left_on: bool, right_on: bool) -> None:
        """A drive whose power stage is off exerts no force: its belt coasts, moved by the
        soil alone, instead of following the setpoint."""
        force = self.vehicle.drive_force_max_n
        self.state[tm.FMAX_L] = force if left_on else 0.0
        self.state[tm.FMAX_R] = force if right_on else 0.0

    def step(self, dt: float, setpoint: CrawlerSetpoint) -> None:
        """Advance by dt [s] with the drives following these belt speed setpoints."""
        tm.step(self.state, setpoint.left_mps, setpoint.right_mps, dt, self.geometry,
                self.params)

    @property
    def pose(self) -> Pose:
        s = self.state
        return Pose(x_m=float(s[tm.X]), y_m=float(s[tm.Y]), theta_rad=float(s[tm.THETA]))

    @property
    def body_velocity(self) -> BodyVelocity:
        s = self.state
        return BodyVelocity(vx_mps=float(s[tm.U]), vy_mps=float(s[tm.V]),
                            omega_radps=float(s[tm.W]))

    @property
    def track_speeds(self) -> TrackPair:
        """Belt speeds [m/s]."""
        return TrackPair(left=float(self.state[tm.VL]), right=float(self.state[tm.VR]))

    @property
    def track_positions(self) -> TrackPair:
        """Belt travel [m]."""
        return TrackPair(left=float(self.state[tm.SL]), right=float(self.state[tm.SR]))

    @property
    def specific_force(self) -> tuple[float, float]:
        """Body-frame specific force (x, y) [m/s²] an accelerometer at O would read."""
        return float(self.state[tm.AX]), float(self.state[tm.AY])

    @property
    def contact_evaluations(self) -> int:
        """How many times the contact forces were evaluated (Newton iterations included)."""
        return int(self.state[tm.EVALS])

    def true_virtual_model(self) -> VirtualModel | None:
        """Eq. 6 on the true motion; None while the vehicle is not turning."""
        body = self.body_velocity
        if abs(body.omega_radps) < 1e-3:
            return None
        speeds = self.track_speeds
        return virtual_model_from_motion(body, left_mps=speeds.left, right_mps=speeds.right)

    @property
    def unconverged_steps(self) -> int:
        """Steps whose Newton iterations hit the cap with the residual above tolerance."""
        return int(self.state[tm.CAPPED])

    @property
    def worst_residual(self) -> float:
        """The largest backward-Euler residual a step was accepted with [m/s, rad/s]."""
        return float(self.state[tm.WORST])

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.state[: tm.AY + 1])))

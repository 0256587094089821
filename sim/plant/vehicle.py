"""The simulated vehicle: parameters and the track–soil plant that moves it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from daemon.core.kinematics import VirtualModel, virtual_model_from_motion
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint, Pose
from sim.plant import terramechanics as tm
from sim.plant.params import VehicleParams
from sim.plant.soil import Soil, SoilRegion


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
    """Planar rigid body on two tracks, moved by the soil's shear forces (never by eq. 5).

    `regions` lay other soils on the ground (later ones over earlier ones, `soil` elsewhere):
    each contact element then takes the soil under it, every step.
    """

    def __init__(self, vehicle: VehicleParams, soil: Soil, grid: ContactGrid | None = None,
                 pose: Pose | None = None, speed_mps: float = 0.0,
                 regions: tuple[SoilRegion, ...] = ()) -> None:
        self.vehicle = vehicle
        self.soil = soil
        self.regions = regions
        grid = grid or ContactGrid()
        self._elements(vehicle, grid)
        self.params = self._pack(vehicle, soil, grid)
        self.state = np.zeros(tm.STATE_SIZE)
        self.state[[tm.FMAX_L, tm.FMAX_R]] = vehicle.drive_force_max_n
        if pose is not None:
            self.state[[tm.X, tm.Y, tm.THETA]] = pose.x_m, pose.y_m, pose.theta_rad
        if speed_mps:  # already driving straight: body and belts at this speed
            self.state[[tm.U, tm.VL, tm.VR]] = speed_mps
        self._region = 0
        self._terrain = self._lay_out(vehicle, regions) if regions else None
        self._lay_soil()

    def _soil_row(self, soil: Soil) -> tuple[float, float, float]:
        """τ_max, K and one element's share of the compaction resistance on `soil`."""
        v = self.vehicle
        pressure = v.ground_pressure_pa
        n = self.geometry.shape[1]
        return (soil.shear_strength_pa(pressure), soil.shear_modulus_m,
                2.0 * soil.compaction_resistance_n(pressure, v.track_width_m) / n)

    def _lay_out(self, vehicle: VehicleParams, regions: tuple[SoilRegion, ...]):
        """The regions as kernel arrays: vertices, offsets, soil table, each element's row."""
        verts = np.ascontiguousarray(
            np.vstack([np.asarray(r.polygon, dtype=float) for r in regions]))
        offsets = np.cumsum([0, *(len(r.polygon) for r in regions)]).astype(np.int64)
        soils = np.asarray([self._soil_row(s) for s in (self.soil, *(r.soil for r in regions))])
        rows = np.zeros(self.geometry.shape[1], dtype=np.int64)
        return verts, offsets, soils, rows

    def _lay_soil(self) -> None:
        if self._terrain is not None:
            self._region = int(tm.lay_soil(self.state, self.geometry, self.params,
                                           *self._terrain))

    @property
    def soil_region(self) -> int:
        """Under the vehicle centre: 0 the default soil, r + 1 the scenario's region r."""
        return self._region

    def displace(self, dx_m: float, dy_m: float, dtheta_rad: float = 0.0,
                 domega_radps: float = 0.0) -> None:
        """A push: move the vehicle on the ground, or change its yaw rate, at once."""
        s = self.state
        s[tm.X] += dx_m
        s[tm.Y] += dy_m
        s[tm.THETA] += dtheta_rad
        if domega_radps:
            s[tm.W] += domega_radps
            s[tm.CACHE_OK] = 0.0
        self._lay_soil()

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
        pressure = vehicle.ground_pressure_pa
        n = ex.shape[0]
        self.geometry = np.ascontiguousarray(
            np.vstack([ex, ey, half_c2, np.asarray(left, dtype=float),
                       np.full(n, self.soil.shear_strength_pa(pressure)),
                       np.full(n, self.soil.shear_modulus_m)]))
        self.element_area_m2 = dx * dy

    def _pack(self, vehicle: VehicleParams, soil: Soil, grid: ContactGrid) -> np.ndarray:
        p = np.zeros(tm.PARAM_SIZE)
        pressure = vehicle.ground_pressure_pa
        p[tm.P_MASS] = vehicle.mass_kg
        p[tm.P_INERTIA] = vehicle.yaw_inertia_kgm2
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
        self._lay_soil()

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

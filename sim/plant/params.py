"""The simulated vehicle's parameters, apart from the plant that uses them, so that reading a
scenario (which the daemon does for its trajectory) does not load the compiled simulator."""

from __future__ import annotations

from dataclasses import dataclass

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Geometry, mass and drives; defaults are the paper's Table 1 vehicle."""

    mass_kg: float = 40.0
    yaw_inertia_kgm2: float = 0.55
    tread_m: float = 0.34
    track_length_m: float = 0.55
    track_width_m: float = 0.08
    drive_time_constant_s: float = 0.02
    drive_force_max_n: float = 300.0
    belt_mass_kg: float = 5.0

    @property
    def ground_pressure_pa(self) -> float:
        """Uniform contact pressure p = m g / (2 L b)."""
        return self.mass_kg * GRAVITY_MPS2 / (2.0 * self.track_length_m * self.track_width_m)

"""Soil parameters (Bekker–Wong) and the compaction resistance they imply.

Units inside are SI (Pa, rad, m); the YAML keys carry the table's units (kPa, deg, kN/m^…).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Soil:
    """Shear strength (c, φ), shear deformation modulus K, and pressure–sinkage (n, k_c, k_φ).

    Without pressure–sinkage parameters the soil has no compaction resistance.
    """

    name: str
    cohesion_pa: float
    friction_angle_rad: float
    shear_modulus_m: float
    sinkage_exponent: float | None = None
    k_c: float | None = None  # N/m^(n+1)
    k_phi: float | None = None  # N/m^(n+2)

    def shear_strength_pa(self, pressure_pa: float) -> float:
        """Mohr–Coulomb: τ_max = c + p tan φ."""
        return self.cohesion_pa + pressure_pa * math.tan(self.friction_angle_rad)

    def compaction_resistance_n(self, pressure_pa: float, track_width_m: float) -> float:
        """Bekker's motion resistance of one track: R = b (k_c/b + k_φ) z^(n+1)/(n+1),
        with the sinkage z = (p/(k_c/b + k_φ))^(1/n)."""
        if self.sinkage_exponent is None or self.k_c is None or self.k_phi is None:
            return 0.0
        n = self.sinkage_exponent
        k = self.k_c / track_width_m + self.k_phi
        z = (pressure_pa / k) ** (1.0 / n)
        return track_width_m * k * z ** (n + 1.0) / (n + 1.0)


@dataclass(frozen=True, slots=True)
class SoilRegion:
    """Another soil over a polygon of the ground (world frame, vertices [m] in order)."""

    name: str
    soil: Soil
    polygon: tuple[tuple[float, float], ...]

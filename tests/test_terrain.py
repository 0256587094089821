"""Soil regions (issue 15): each contact element takes the soil under it; the scenario keys
that lay them, start the vehicle off the path and push it are strict."""

import re
import textwrap

import numpy as np
import pytest

from daemon.config.paths import config_dir
from daemon.config.yamlconf import ConfigError
from drivers.ports.samples import CrawlerSetpoint, Pose
from sim.plant import terramechanics as tm
from sim.plant.params import VehicleParams
from sim.plant.soil import SoilRegion
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import load_scenario, load_soils

SOILS = load_soils()
PAPER = VehicleParams()
# the ground behind x = 0 (and far around): loose sand
REAR = SoilRegion("rear", SOILS["loose_sand"], ((-50.0, -50.0), (0.0, -50.0), (0.0, 50.0),
                                                (-50.0, 50.0)))


def forces(plant: TrackedVehicle, q: np.ndarray, mask: np.ndarray) -> np.ndarray:
    f, jac = np.zeros(5), np.zeros((5, 5))
    tm._contact(q, np.ascontiguousarray(plant.geometry[:, mask]), plant.params, f, jac)
    return np.concatenate([f, jac.ravel()])


@pytest.mark.parametrize("theta", [0.0, 0.7])
def test_a_track_half_on_each_soil_gets_each_elements_own_soils_forces(theta):
    pose = Pose(x_m=0.0, y_m=0.0, theta_rad=theta)
    split = TrackedVehicle(PAPER, SOILS["dry_clay"], pose=pose, regions=(REAR,))
    front = TrackedVehicle(PAPER, SOILS["dry_clay"], pose=pose)
    rear = TrackedVehicle(PAPER, SOILS["loose_sand"], pose=pose)
    geom = split.geometry
    c, s = np.cos(theta), np.sin(theta)
    behind = c * geom[tm.G_X] - s * geom[tm.G_Y] < 0.0  # world x of each element
    assert 0 < behind.sum() < behind.size
    everything = np.ones(behind.size, dtype=bool)
    q = np.array([0.4, 0.01, 0.3, 0.3, 0.5])  # turning left, slipping sideways
    whole = forces(split, q, everything)
    expected = forces(front, q, ~behind) + forces(rear, q, behind)
    np.testing.assert_allclose(whole, expected, rtol=1e-12, atol=1e-9)
    assert not np.allclose(whole, forces(front, q, everything), rtol=1e-3)
    # compaction resistance: each element's share of its own soil's
    n = behind.size
    share = [2 * soil.compaction_resistance_n(PAPER.ground_pressure_pa, PAPER.track_width_m) / n
             for soil in (SOILS["dry_clay"], SOILS["loose_sand"])]
    assert split.params[tm.P_ROLL] == pytest.approx(
        share[0] * (~behind).sum() + share[1] * behind.sum(), rel=1e-12)


def test_uniform_ground_keeps_the_kernels_numbers():
    """Regions that lie elsewhere change nothing but the bookkeeping."""
    far = SoilRegion("far", SOILS["loose_sand"], ((100.0, 100.0), (101.0, 100.0),
                                                  (101.0, 101.0)))
    a = TrackedVehicle(PAPER, SOILS["dry_clay"])
    b = TrackedVehicle(PAPER, SOILS["dry_clay"], regions=(far,))
    for _ in range(300):
        for p in (a, b):
            p.step(0.001, CrawlerSetpoint(left_mps=0.3, right_mps=0.45))
    np.testing.assert_allclose(a.state[:tm.SR + 1], b.state[:tm.SR + 1], rtol=1e-9, atol=1e-12)
    assert b.soil_region == 0


def test_a_vehicle_that_drives_onto_the_strip_knows_it():
    strip = SoilRegion("strip", SOILS["loose_sand"], ((0.2, -5.0), (0.6, -5.0), (0.6, 5.0),
                                                      (0.2, 5.0)))
    plant = TrackedVehicle(PAPER, SOILS["dry_clay"], regions=(strip,))
    seen = []
    for _ in range(2000):
        plant.step(0.001, CrawlerSetpoint(left_mps=0.4, right_mps=0.4))
        seen.append(plant.soil_region)
    assert seen[0] == 0 and 1 in seen and seen[-1] == 0


SCENARIO = """\
name: t
soil: dry_sand
vehicle: {}
soil_regions:
  - name: clay
    soil: dry_clay
    strip: {point_m: [3, 0], heading_deg: 90, width_m: 2}
  - soil: {cohesion_kpa: 2, friction_angle_deg: 30, shear_modulus_m: 0.03}
    polygon: [[5, -1], [7, -1], [7, 1]]
start: {lateral_m: 0.3, heading_deg: 30, speed_mps: 0.5}
pushes:
  - {t_s: 5, lateral_m: -0.2}
  - {t_s: 2, yaw_impulse_nms: 0.5}
trajectory:
  waypoints: [[0, 0, 0], [4, 2, 0], [8, 4, 1], [12, 5, 3]]
"""


def test_regions_start_and_pushes_load(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO)
    s = load_scenario(path)
    clay, inline = s.regions
    assert clay.soil.name == "dry_clay" and len(clay.polygon) == 4
    assert inline.soil.cohesion_pa == 2000 and len(inline.polygon) == 3
    assert [p.t_s for p in s.pushes] == [2, 5]
    (x, y, theta), speed = s.start_state()
    d = s.trajectory.at(0.0)
    assert np.hypot(x - d.x_m, y - d.y_m) == pytest.approx(0.3)
    assert theta - d.theta_rad == pytest.approx(np.radians(30)) and speed == 0.5


@pytest.mark.parametrize(("old", "new", "expected"), [
    ("    strip: {point_m: [3, 0], heading_deg: 90, width_m: 2}\n", "",
     r"soil_regions.0 = .*give either strip: or polygon:"),
    ("soil: dry_clay\n", "soil: mud\n", r":6: soil_regions\[0\].soil = 'mud': not in the soil"),
    ("width_m: 2", "width_m: -2", r"soil_regions.0.strip.width_m = -2"),
    ("[7, 1]]", "]", r"soil_regions.1.polygon"),
    ("speed_mps: 0.5", "speed: 0.5", r"unknown key 'start.speed'"),
    ("{t_s: 5, lateral_m: -0.2}", "{t_s: 5, shove_m: 1}", r"unknown key 'pushes.0.shove_m'"),
])
def test_bad_terrain_keys_are_explained(tmp_path, old, new, expected):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent(SCENARIO.replace(old, new, 1)))
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert re.search(expected, str(info.value)), str(info.value)


def test_fixed_icr_is_identified_on_the_soil_the_vehicle_starts_on_when_asked():
    """`identified_on: start` (issue 15: the fixed model identified on the first soil):
    the soil under the start, whether the default or a region; a soil that is not in
    config/soils.yaml is an error naming the key."""
    from sim.lockstep.results import identification_soil

    soils = load_soils()
    turn = load_scenario(config_dir() / "scenarios" / "firm_to_soft_turn_fast.yaml")
    assert identification_soil(turn, "start") == soils["dry_clay"]
    assert identification_soil(turn, "loose_sand") == soils["loose_sand"]
    square = ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0))
    on_strip = turn._copy(regions=(SoilRegion("under", soils["loose_sand"], square),))
    assert identification_soil(on_strip, "start") == soils["loose_sand"]
    with pytest.raises(ConfigError, match="identified_on: 'moon_dust'"):
        identification_soil(turn, "moon_dust")

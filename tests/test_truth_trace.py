"""The simulated vehicle's truth trace (crawlerd sim --truth): what scores a run from outside."""

from __future__ import annotations

import io
import uuid

import can
import pytest

from daemon.config.paths import config_dir
from sim.commands.sim_process import make_vehicle
from sim.hardware.simulated import MAX_CATCH_UP_S
from sim.hardware.truth_trace import COLUMNS, TruthTrace, read_truth
from sim.scenario.files import load_scenario

T0 = 100.0


@pytest.fixture
def vehicle():
    channel = f"truth-{uuid.uuid4()}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    scenario = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")
    yield make_vehicle(scenario, scenario.sensors, buses[0], buses[1], T0)
    for bus in buses:
        bus.shutdown()


def test_one_row_per_period_slot_with_pose_speeds_states_and_frozen_time(vehicle, tmp_path):
    out = io.StringIO()
    trace = TruthTrace(vehicle, out, period_s=0.01)
    for k in range(1, 46):  # 45 ms of 1 ms steps: slots of 100.00, .01, .02, .03, .04 s
        trace.step(T0 + 0.001 * k)
    trace.step(T0 + 2.0)  # a step far too late: the world freezes the excess
    path = tmp_path / "truth.csv"
    path.write_text(out.getvalue())
    assert out.getvalue().splitlines()[0] == ",".join(COLUMNS)
    rows = read_truth(path)
    assert [round(r.t_s, 3) for r in rows] == [100.001, 100.01, 100.02, 100.03, 100.04, 102.0]
    assert rows[0].left_state == rows[0].right_state == "switch on disabled"
    assert (rows[0].x_m, rows[0].y_m, rows[0].left_mps) == (0.0, 0.0, 0.0)  # nothing commands
    assert rows[-2].frozen_s == 0.0
    assert rows[-1].frozen_s == pytest.approx(2.0 - 0.045 - MAX_CATCH_UP_S, abs=1e-3)


def test_the_real_time_vehicle_drives_on_the_scenario_s_soil_regions():
    """`crawlerd sim` and `demo` build their vehicle here: a terrain scenario's regions
    (sand, a clay strip, sand) are under it, not the default soil alone."""
    channel = f"truth-{uuid.uuid4()}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    scenario = load_scenario(config_dir() / "scenarios" / "sand_clay_sand_slow.yaml")
    try:
        vehicle = make_vehicle(scenario, scenario.sensors, buses[0], buses[1], T0)
        assert scenario.regions and vehicle.plant.regions == scenario.regions
    finally:
        for bus in buses:
            bus.shutdown()

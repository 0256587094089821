"""The daemon against the simulated vehicle in one process, in real time: CANopen over a
python-can virtual bus, MAVLink over UDP on 127.0.0.1."""

import csv
import json
import math

import pytest

from daemon import exit_codes
from daemon.cli import main
from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.service.daemon import Daemon, StartError
from drivers.ports.samples import GnssFix
from sim.commands.demo import demo_config, start_vehicle
from sim.scenario.files import load_scenario

CONFIG_PATH = config_dir() / "default.yaml"
SCENARIO = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")


@pytest.mark.parametrize("vehicle", ["thread", "process"])
def test_demo_tracks_the_scenario_and_stops(tmp_path, vehicle):
    out = tmp_path / "summary.json"
    assert main(["demo", "--duration", "6", "--json", str(out), "--out", str(tmp_path),
                 "--quiet", "--vehicle", vehicle]) == 0
    s = json.loads(out.read_text())
    assert s["failure"] is None and s["vehicle"] == vehicle
    assert s["rms_position_error_m"] < 0.03
    # The summary's loop figures are the loop's: every telemetry row is one of its cycles, and
    # between the first and the last, every 1 ms deadline was run or counted as missed, to
    # the microsecond on the rows' own clock (t_s − lateness is the deadline served). Exact
    # however loaded the machine is: only the count of misses depends on that.
    rows = telemetry_rows(tmp_path / "telemetry.csv")
    assert len(rows) == s["cycles"] and s["telemetry_dropped"] == 0
    assert [int(r["cycle"]) for r in rows] == list(range(1, len(rows) + 1))
    first, last = rows[0], rows[-1]
    served_s = (float(last["t_s"]) - float(last["lateness_us"]) * 1e-6) - \
        (float(first["t_s"]) - float(first["lateness_us"]) * 1e-6)
    deadlines = sum(1 + int(r["deadlines_missed"]) for r in rows[:-1])
    assert deadlines == pytest.approx(served_s / 0.001, abs=0.5)
    assert s["deadline_misses"] == sum(int(r["deadlines_missed"]) for r in rows)
    assert deadlines >= 5900  # the 6 s tracked, then the stop ramp
    assert s["rejected_frames"] == 0
    assert s["newton_unconverged_steps"] == 0  # the plant solved every step it took
    if vehicle == "process":  # the child's own account: it stepped through the whole run
        assert s["sim_steps"] >= 6000
    # a clean run refuses nothing: every rejection counter is in the summary, and at zero
    assert s["setpoints_rejected"] == s["estimator_inputs_rejected"] == 0
    assert not {k: v for k, v in s.items() if k.startswith("mavlink_") and v}
    assert s["can_frames_rx"] > 1.5 * s["cycles"]  # a TPDO1 per drive per cycle
    assert (tmp_path / "demo-s_curve.png").exists()
    # the machine's floor, from the demo's own pre-run, beside the loop's figures
    assert s["loop_floor_jitter_p99_us"] > 0
    assert s["loop_jitter_ratio"] == round(
        s["period_jitter_p99_us"] / s["loop_floor_jitter_p99_us"], 3)


def telemetry_rows(path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def rig():
    config = demo_config(load_config(CONFIG_PATH))
    daemon = Daemon(config, SCENARIO.trajectory)
    vehicle = start_vehicle(config, SCENARIO, daemon.sensors.local_address[1])
    yield daemon, vehicle.recorder
    vehicle.close_with(daemon)


def test_a_drive_that_refuses_to_enable_stops_the_start_and_nothing_moves(rig):
    daemon, recorder = rig
    recorder.vehicle.refuse_enable("right")
    with pytest.raises(StartError, match=r"drive node 2 .*"):
        daemon.bring_up()
    truth = recorder.vehicle.truth()
    assert math.hypot(truth.pose.x_m, truth.pose.y_m) < 1e-6
    assert recorder.vehicle.drive("left").peak_target_counts == 0
    assert recorder.vehicle.drive("right").peak_target_counts == 0


def test_silent_sensors_stop_the_start_with_the_link_named():
    config = demo_config(load_config(CONFIG_PATH))
    config = config.model_copy(update={
        "mavlink": config.mavlink.model_copy(update={"sensor_timeout_s": 0.5})})
    daemon = Daemon(config, SCENARIO.trajectory)
    # the vehicle's MAVLink goes to a port nobody listens on
    vehicle = start_vehicle(config, SCENARIO, 9)
    try:
        daemon.bring_up()
        with pytest.raises(StartError, match=r"no GNSS fix on udpin:127.0.0.1:0 within 0.5 s"):
            daemon.wait_for_sensors()
    finally:
        vehicle.close_with(daemon)


def test_run_exits_69_when_no_drive_answers(tmp_path, capsys):
    config = tmp_path / "c.yaml"
    config.write_text(CONFIG_PATH.read_text().replace(
        "sensor_timeout_s: 10.0", "sensor_timeout_s: 0.2").replace(
        "bring_up_timeout_s: 5.0", "bring_up_timeout_s: 0.3").replace(
        "scenario: scenarios/s_curve.yaml", f"scenario: {config_dir()}/scenarios/s_curve.yaml"))
    # nobody on the bus: the drives do not answer
    assert main(["run", "--config", str(config)]) == exit_codes.UNAVAILABLE
    assert "drives did not enable" in capsys.readouterr().err


def _fix(x_m: float, y_m: float) -> GnssFix:
    return GnssFix(t_s=0.0, east_m=x_m, north_m=y_m, vel_east_mps=0.0, vel_north_mps=0.0,
                   sigma_m=0.02)


def test_a_vehicle_found_partway_along_the_path_resumes_there_and_one_off_it_does_not_start():
    """After a restart mid-run (the watchdog's) the vehicle is not at the trajectory's start:
    the daemon resumes the trajectory where the vehicle is, with the estimator there, instead
    of chasing the start (its gate then refused the fixes as a 'GNSS jump'). A vehicle off
    the path by more than safety.max_tracking_error_m is not started."""
    daemon = Daemon(demo_config(load_config(CONFIG_PATH)), SCENARIO.trajectory)
    try:
        traj = SCENARIO.trajectory
        start = traj.at(traj.start_s)
        t, pose = daemon.start_point(_fix(start.x_m + 0.01, start.y_m))
        assert t == traj.start_s and (pose.x_m, pose.y_m) == (start.x_m, start.y_m)

        later = traj.at(traj.start_s + 6.0)
        t, pose = daemon.start_point(_fix(later.x_m, later.y_m + 0.02))
        assert abs(t - later.t_s) < 0.1
        assert (pose.x_m, pose.y_m) == (later.x_m, later.y_m + 0.02)
        assert abs(pose.theta_rad - later.theta_rad) < 0.05

        with pytest.raises(StartError, match=r"from the trajectory .* place it on the path"):
            daemon.start_point(_fix(later.x_m, later.y_m + 2.0))
    finally:
        daemon.close()

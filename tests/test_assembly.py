"""One assembly (daemon/service/assembly.py): every config the schema accepts starts, every
part is built before a drive is enabled, and a failure after the enable still ramps the
tracks to zero and disables the drives."""

import json
import math
import time
from typing import get_args

import pytest

from daemon import exit_codes
from daemon.cli import main
from daemon.config.paths import config_dir
from daemon.config.schema import DrivesSection, load_config
from daemon.service import assembly
from daemon.service.daemon import Daemon
from drivers.canopen.cia402 import State
from sim.commands.demo import demo_config, start_vehicle
from sim.scenario.files import load_scenario

DEFAULT = config_dir() / "default.yaml"
SCENARIO = config_dir() / "scenarios" / "s_curve.yaml"


def _config(tmp_path, old: str, new: str):
    text = DEFAULT.read_text()
    assert old in text, old
    path = tmp_path / "crawlerd.yaml"
    path.write_text(text.replace(old, new).replace(
        "scenario: scenarios/s_curve.yaml", f"scenario: {SCENARIO}"))
    return path


def test_every_drive_protocol_the_schema_accepts_has_a_backend():
    assert set(get_args(DrivesSection.model_fields["protocol"].annotation)) == set(
        assembly.DRIVE_BACKENDS)


def test_fixed_icr_without_its_model_is_a_config_error_before_anything_starts(tmp_path,
                                                                              capsys):
    path = _config(tmp_path, "kind: proposed", "kind: fixed-icr")
    assert main(["check-config", str(path)]) == exit_codes.CONFIG
    err = capsys.readouterr().err
    assert "kind fixed-icr needs controller.fixed_icr.model" in err and str(path) in err
    # crawlerd run refuses it at load: no bus is opened, no drive is asked anything
    assert main(["run", "--config", str(path)]) == exit_codes.CONFIG


def test_fixed_icr_with_its_model_is_built_with_that_model(tmp_path):
    path = _config(tmp_path, "identified_on: loose_sand",
                   "identified_on: loose_sand\n    model: {x_m: -0.02, y_m: 0.0, tread_m: 0.5}")
    path.write_text(path.read_text().replace("kind: proposed", "kind: fixed-icr"))
    config = load_config(path)
    controller = assembly.build_control(config, load_scenario(SCENARIO).trajectory)
    assert (controller.fixed_model.x_m, controller.fixed_model.tread_m) == (-0.02, 0.5)


@pytest.mark.slow
def test_estimator_kind_direct_is_the_estimator_the_daemon_runs(tmp_path):
    path = _config(tmp_path, "kind: filter", "kind: direct")
    out = tmp_path / "summary.json"
    assert main(["demo", "--config", str(path), "--duration", "4", "--json", str(out),
                 "--out", str(tmp_path), "--quiet"]) == 0
    summary = json.loads(out.read_text())
    assert summary["estimator"] == "DirectStateEstimator"
    assert summary["failure"] is None


@pytest.mark.slow
def test_an_exception_in_the_loop_ramps_the_tracks_to_zero_and_disables_the_drives():
    config = demo_config(load_config(DEFAULT))
    scenario = load_scenario(SCENARIO)
    daemon = Daemon(config, scenario.trajectory)
    vehicle = start_vehicle(config, scenario, daemon.sensors.local_address[1])
    command = daemon.controller.command
    calls = []

    def failing(t, desired, pose, model):
        calls.append(t)
        if desired.t_s - scenario.trajectory.start_s > 3.0:
            raise ZeroDivisionError("a bug in the law")
        return command(t, desired, pose, model)

    daemon.controller.command = failing
    try:
        daemon.bring_up()
        daemon.wait_for_sensors()
        daemon.run()
        time.sleep(0.5)  # the vehicle's own thread goes on: it settles after the disable
    finally:
        vehicle.close_with(daemon)
    assert daemon.failure == "internal error: ZeroDivisionError: a bug in the law"
    samples = vehicle.recorder.samples
    speeds = [max(abs(s.left_speed_mps), abs(s.right_speed_mps)) for s in samples]
    fastest = max(range(len(speeds)), key=speeds.__getitem__)
    assert speeds[fastest] > 0.2  # it was moving when the loop failed
    assert speeds[-1] < 1e-3  # and came to rest
    # on the stop ramp (safety.stop_decel_mps2 = 2 m/s² at the belt, plus the drives' lag),
    # not dropped at once: over every 50 ms the belts lose at most what the ramp allows
    decel = config.safety.stop_decel_mps2
    for a, b in zip(samples[fastest:], samples[fastest + 5:], strict=False):
        lost = max(abs(a.left_speed_mps) - abs(b.left_speed_mps),
                   abs(a.right_speed_mps) - abs(b.right_speed_mps))
        assert lost <= 1.5 * decel * (b.t_s - a.t_s) + 0.01
    for side in ("left", "right"):
        assert vehicle.recorder.vehicle.drive(side).state is not State.OPERATION_ENABLED
    assert math.isfinite(sum(speeds))

"""The fault suite (tests/fault_suite.py, make faults) against its deadlines: each fault,
injected into a running demo, detected in time; the vehicle at rest by the simulator's
truth within the stopping distance; recovered where allowed, not where it is not; the daemon
still running; every setpoint finite and within limits in every state. About 1.5 minutes."""

from __future__ import annotations

import json

import pytest

from tests.fault_suite import markdown, run_suite, suite_config

CONFIG = suite_config()
STATES = {"tracking", "degraded", "stopping", "fault", "ready"}


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    results = run_suite(CONFIG)
    out = tmp_path_factory.mktemp("faults")
    (out / "fault-matrix.json").write_text(json.dumps(results, indent=2))
    print("\n" + markdown(results))
    return {r["fault"]: r for r in results}


def stop_distance_bound_m(record: dict) -> float:
    """Travel at up to 0.5 m/s (the scenario's 0.4 plus the controller's margin) until the
    detection, and while degraded, then the stop ramp at the configured deceleration, plus
    the drives' own ramp lag (5 cm)."""
    s = CONFIG.safety
    v = 0.5
    degraded = s.degraded_max_s if record["first_reaction"].startswith("degraded") else 0.0
    return v * (record["detected_after_ms"] / 1e3 + degraded) + v * v / (2 * s.stop_decel_mps2) \
        + 0.05


def test_every_fault_ran(matrix):
    assert not [r for r in matrix.values() if "error" in r]
    assert len(matrix) == 15


@pytest.mark.parametrize("fault", [
    "drive_tpdo_stop", "drive_feedback_frozen", "drive_heartbeat_stop", "drive_fault_emcy",
    "drive_left_enabled", "can_send_failing", "can_error_frames", "gnss_lost", "imu_lost",
    "imu_frozen", "mavlink_silent", "loop_overrun", "daemon_frozen", "gnss_jump",
    "track_slipping"])
def test_fault_detected_within_its_deadline_and_handled(matrix, fault):
    r = matrix[fault]
    assert r["detected_after_ms"] is not None, r
    assert r["detected_after_ms"] <= r["deadline_ms"], r
    assert r["recovered"] == r["expected_recovery"], r
    assert r["daemon_running"], r
    assert r["setpoint_violations"] == 0, r
    if r["must_stop"]:
        assert r["vehicle_stopped_after_ms"] is not None, r
        assert r["distance_after_fault_m"] <= stop_distance_bound_m(r), r


def test_a_case_run_twice_names_what_spoiled_its_first_attempt(matrix):
    """The suite runs a case again when its first attempt could not start or never saw its
    fault; that is allowed only for a named cause (another fault first, faults active)."""
    again = {name: r["first_attempt"] for name, r in matrix.items() if r.get("attempt") == 2}
    assert all(first["cause"] for first in again.values()), again


def test_feedback_loss_and_drive_fault_meet_the_issue_targets(matrix):
    assert matrix["drive_tpdo_stop"]["detected_after_ms"] <= 20
    assert matrix["gnss_lost"]["detected_after_ms"] <= 1.5 * 200  # GNSS at 5 Hz


def test_setpoints_were_checked_in_every_state(matrix):
    seen = set().union(*(r["states_seen"] for r in matrix.values()))
    assert seen >= STATES

"""Two pytest-xdist workers (`make test`): the real-time tests one after another on one of
them, the lockstep and pure tests on both.

A real-time test (the daemon's loop, the simulated vehicle paced on the clock, a VM, a
container, a client over UDP) is run beside at most one CPU-bound lockstep test, never
beside another real-time one: two 1 kHz loops and their simulated vehicles would share the
two cores' real time with each other, and some bind the same UDP ports. The lockstep tests
keep no clock but their own, so they may run on either worker, beside anything.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REALTIME_GROUP = "realtime"

#: Test files without a real-time clock, a fixed port or a child system: pure functions,
#: the lockstep simulator, the sweep on its own Dask cluster, the fuzzers on virtual buses.
LOCKSTEP_FILES = frozenset({
    "test_bad_input.py", "test_cia402.py", "test_closed_loop.py", "test_control.py",
    "test_ekf_filterpy.py", "test_estimated_loop.py", "test_gc_slack.py", "test_geodesy.py",
    "test_kinematics.py", "test_logs.py", "test_path.py", "test_scenario_config.py",
    "test_scenario_sensors.py", "test_sensor_realism.py", "test_sensors.py",
    "test_sim_config.py", "test_simulator.py", "test_supervisor.py", "test_sweep.py",
    "test_estimator_terrain.py", "test_law_ff.py", "test_paper_table.py", "test_recovery.py",
    "test_terrain.py",
    "test_trajectory.py", "test_truth_trace.py",
})


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if Path(str(item.fspath)).name not in LOCKSTEP_FILES:
            item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP))

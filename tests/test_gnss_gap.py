"""A GNSS gap in the real-time demo (issue 12 item 8): no lasting step in the true error.

`make demo` on a busy machine showed the plotted error of the true vehicle stepping up by
~1.7 cm at each 0.3 s GNSS gap and staying there. The vehicle was not off its path: while
degraded the trajectory's clock runs at `degraded_speed_ratio` (the vehicle slows down and
its desired pose with it), and the plot took the desired pose from the wall clock, which
does not slow down. The error is taken against the pose the loop commanded at each cycle
(sim/hardware/truth_trace.py true_errors), as the summary's figures always were.
"""

from __future__ import annotations

import math
import statistics
import time

from daemon.safety.states import State
from sim.hardware.truth_trace import true_errors
from tests.fault_suite import Rig, circle_laps, suite_config

GAP_S = 0.5  # the fix stream stops: gnss_lost after the default 0.3 s timeout, then degraded
BEFORE_S, SETTLE_S, AFTER_S = 2.0, 2.5, 2.0


def gap_config():
    """The shipped defaults (the 0.3 s GNSS timeout, degraded at half speed), but a drive
    feedback timeout that rides out the in-process simulator's rare TPDO1 gaps on a busy
    machine (18-19 ms seen with two busy processes beside it): this test is about the GNSS."""
    return suite_config(feedback_timeout_s=0.1)


def test_a_gnss_gap_in_the_real_time_demo_leaves_no_lasting_step_in_the_true_error():
    rig = Rig(gap_config(), circle_laps(20.0))
    records = []
    gap = {}

    def on_cycle(record) -> None:
        records.append(record)
        rig.on_cycle(record)

    def operator() -> None:
        """At speed on the circle for 4 s, the GNSS off for GAP_S, then the error settles."""
        deadline = time.monotonic() + 60.0  # the loop may end on its own: the test fails then
        while rig.daemon.stats.cycles < 6000 and time.monotonic() < deadline:
            time.sleep(0.01)
        gap["start"] = time.monotonic()
        rig.vehicle.set_gnss_output(False)
        time.sleep(GAP_S)
        rig.vehicle.set_gnss_output(True)
        gap["end"] = time.monotonic()
        time.sleep(SETTLE_S + AFTER_S)

    rig.run_with(operator, "gnss-gap", on_cycle)
    start, end = gap["start"], gap["end"]
    events = [e for e in rig.events() if e.t_s >= start - BEFORE_S]
    assert any(e.target is State.DEGRADED and e.cause.startswith("gnss_lost")
               and start <= e.t_s <= end + 0.1 for e in events), events  # the gap was seen
    stops = [e for e in events if e.target is State.STOPPING]
    assert [e.cause for e in stops] == ["stop requested"], stops  # only the run's end
    errors = true_errors(records, rig.truth(), math.inf)
    before = [e for t, e in errors if start - BEFORE_S <= t < start]
    after = [e for t, e in errors if end + SETTLE_S <= t < end + SETTLE_S + AFTER_S]
    assert len(before) > 1000 and len(after) > 1000
    print(f"true error before the gap {statistics.mean(before) * 100:.2f} cm, "
          f"after {statistics.mean(after) * 100:.2f} cm")
    # a lasting step would be the trajectory's lag: the degraded spell's (1 - 0.5) x 0.3 m/s
    assert statistics.mean(after) <= statistics.mean(before) + 0.005

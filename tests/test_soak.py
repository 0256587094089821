"""Three minutes of the soak (tests/soak.py; make soak runs 30): the demo at 1 kHz with random
faults. Memory must not grow (the 30-minute target is 5 MB; 3 minutes get 2 MB after the
first minute's warm-up), the deadline-miss ratio must not rise from the first half to the
second, every injected fault must be detected and recovered, every setpoint within limits."""

from __future__ import annotations

import pytest

from tests.soak import soak

pytestmark = pytest.mark.soak


def test_three_minutes_with_random_faults():
    r = soak(3.0, 30.0)
    print(r)
    assert r["intervals"] >= 5
    assert r["rss_growth_mb"] <= 2.0, r["samples"]
    assert r["miss_ratio_second_half"] <= max(2 * r["miss_ratio_first_half"], 0.01), r
    started = r["faults_injected"] - r["faults_not_started"]
    assert started >= 5
    assert r["faults_detected"] == started, r["faults"]
    assert r["faults_recovered"] == started, r["faults"]
    assert r["setpoint_violations"] == 0

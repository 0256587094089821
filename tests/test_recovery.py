"""Recovery from where the vehicle really is (issue 15): a 0.3 m, 30° start at 0.5 m/s with
the model at its initial guess; `proposed-ff` is back within 2 cm in 4 s without passing
the path by more than 5 cm, sooner than `conventional` and `pure-pursuit`."""

import math

import pytest

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from sim.lockstep.run import run
from sim.scenario.files import load_scenario

CONFIG = load_config()
OFFSET = load_scenario(config_dir() / "scenarios" / "recovery_offset.yaml")
OFFSET.duration_s = 8.0


@pytest.fixture(scope="module")
def recovered():
    return {name: run(OFFSET, name, CONFIG).metrics()
            for name in ("proposed-ff", "conventional", "pure-pursuit")}


def test_proposed_ff_recovers_within_4s_without_overshoot(recovered):
    m = recovered["proposed-ff"]
    assert m["recovery_s"] is not None and m["recovery_s"] <= 4.0
    assert m["recovery_overshoot_m"] <= 0.05


@pytest.mark.parametrize("baseline", ["conventional", "pure-pursuit"])
def test_proposed_ff_recovers_sooner_than_the_baselines(recovered, baseline):
    theirs = recovered[baseline]["recovery_s"]
    assert recovered["proposed-ff"]["recovery_s"] < (math.inf if theirs is None else theirs)

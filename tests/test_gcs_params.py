"""Settings as MAVLink parameters (issue 14 step 3): list, read, set through the SIGHUP
reload's validation and live/locked rules, refusals echoed with the running value."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from daemon.config.schema import CrawlerdConfig, load_config
from daemon.core.controllers import VirtualRobotController
from daemon.gcs.params import PARAMETERS, ParameterServer
from daemon.reload.rules import Plan
from drivers.mavlink.wire import mavlink
from tests.gcs_bench import Bench, of, texts

M = mavlink


@pytest.fixture
def bench() -> Iterator[tuple[Bench, list[tuple[Plan, CrawlerdConfig]]]]:
    plans: list[tuple[Plan, CrawlerdConfig]] = []
    b = Bench()
    b.vehicle.params = ParameterServer(load_config(), b.vehicle.outbox.append, b.vehicle.say,
                                       lambda plan, new: plans.append((plan, new)))
    yield b, plans
    b.close()


def param_set(b: Bench, name: str, value: float) -> object:
    b.drain()
    b.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    return b.reply("PARAM_VALUE", param_id=name)


def test_the_list_comes_whole_paced_with_count_and_indices(bench) -> None:
    b, _ = bench
    b.send(M.MAVLink_param_request_list_message(1, 1))
    names = b.vehicle.params.names
    heard = b.pump(lambda new: len(of("PARAM_VALUE", b.heard + new)) >= len(names), sim_s=2.0)
    values = of("PARAM_VALUE", heard)
    assert sorted(v.param_index for v in values) == list(range(len(names)))
    assert {v.param_count for v in values} == {len(names)}
    assert all(len(v.param_id) <= 16 for v in values)
    by_name = {v.param_id: v for v in values}
    assert by_name["GAIN_KTHETA"].param_value == pytest.approx(0.81)
    assert by_name["EKF_MAX_REJ"].param_type == M.MAV_PARAM_TYPE_INT32
    assert "GAIN_TAU_S" not in by_name  # gains given directly: the dynamics form is not offered
    assert set(PARAMETERS) >= set(by_name)


def test_read_by_name_and_by_index(bench) -> None:
    b, _ = bench
    b.send(M.MAVLink_param_request_read_message(1, 1, b"LIM_SPEED_MPS", -1))
    assert b.reply("PARAM_VALUE", param_id="LIM_SPEED_MPS").param_value == 1.5
    b.send(M.MAVLink_param_request_read_message(1, 1, b"", 0))
    assert b.reply("PARAM_VALUE").param_index == 0


def test_a_live_gain_is_planned_for_the_loop_and_echoed(bench) -> None:
    b, plans = bench
    echo = param_set(b, "GAIN_KX", 1.5)
    assert echo.param_value == 1.5
    (plan, new), = plans
    assert plan.line() == "reload: controller.gains.kx 1.0 → 1.5"
    controller = VirtualRobotController(load_config().controller.gains.resolve())
    controller.retune(plan.tuning["controller"])  # what ControlLoop.retune does with it
    assert controller.law.gains.kx == 1.5
    assert b.vehicle.params.running.controller.gains.kx == 1.5 == new.controller.gains.kx


@pytest.mark.parametrize(("name", "value", "why"), [
    ("LOOP_RATE_HZ", 500.0, "locked"),
    ("VEH_TREAD_M", 0.4, "locked"),
    ("GAIN_KX", -1.0, "invalid"),
    ("GAIN_KY", float("nan"), "invalid"),
    ("LIM_SPEED_MPS", 2.0, "out of bounds"),  # above the drives' clamp set at start
    ("EKF_MAX_REJ", 2.5, "invalid"),
])
def test_locked_invalid_and_out_of_bounds_values_are_refused_with_the_old_echoed(
        bench, name: str, value: float, why: str) -> None:
    b, plans = bench
    before = b.vehicle.params.value(name)
    echo = param_set(b, name, value)
    assert echo.param_value == pytest.approx(before)
    said = texts(b.pump(sim_s=0.05) + b.heard)
    assert any(t.startswith(name) and why in t for t in said), said
    assert not plans and b.vehicle.params.value(name) == before


def test_an_unknown_name_gets_no_answer(bench) -> None:
    b, plans = bench
    b.send(M.MAVLink_param_set_message(1, 1, b"SYSID_THISMAV", 3, M.MAV_PARAM_TYPE_REAL32))
    assert not of("PARAM_VALUE", b.pump(sim_s=0.2)) and not plans

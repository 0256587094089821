"""Live tuning: what a reload may change, the refusals with their messages, and the reload
path (file → checker process → plan → the loop) against the simulated vehicle in real time."""

from __future__ import annotations

import logging
import os
import signal
import threading
from pathlib import Path

import pytest

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.core.kinematics import ModelLimits
from daemon.core.law import Gains, VirtualRobotLaw
from daemon.core.limiter import SetpointLimiter
from daemon.estimation.ekf import VirtualModelFilter
from daemon.estimation.tuning import EstimatorTuning, FilterTuning
from daemon.reload.rules import (
    RULES,
    UNDECLARED,
    Plan,
    Refused,
    Rule,
    flatten,
    plan_reload,
    rule_for,
)
from daemon.reload.sighup import Reloader
from daemon.runtime.loop import CycleRecord
from daemon.service.daemon import Daemon
from drivers.ports.samples import CrawlerSetpoint, Pose
from sim.commands.demo import demo_config, start_vehicle
from sim.scenario.files import load_scenario

DEFAULT = config_dir() / "default.yaml"
SCENARIO = config_dir() / "scenarios" / "s_curve.yaml"
NEW_GAINS = Gains(4.0, 3.0, 2.0)


LOOSE = {"scenario: scenarios/s_curve.yaml": f"scenario: {SCENARIO}",
         "consumer_timeout_s: 0.3 ": "consumer_timeout_s: 2.0 "}


def write_config(path: Path, **replace: str) -> Path:
    """default.yaml with its scenario made absolute, a loose heartbeat consumer (a busy
    machine must not quick-stop the drives mid-test), and `old=new` line edits, each of
    which must find its line."""
    text = DEFAULT.read_text()
    for old, new in {**LOOSE, **replace}.items():
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)
    return path


NEW_GAINS_EDIT = {"kx: 1.0 ": "kx: 4.0 ", "ky: 1.0\n": "ky: 3.0\n", "ktheta: 0.81": "ktheta: 2.0"}


# -- the decision ------------------------------------------------------------------------
def test_gain_limit_and_filter_changes_are_one_plan_with_one_line_naming_each_key(tmp_path):
    old = load_config(write_config(tmp_path / "a.yaml"))
    new = load_config(write_config(tmp_path / "b.yaml", **NEW_GAINS_EDIT,
                                   **{"max_accel_mps2: 3.0": "max_accel_mps2: 2.0",
                                      "gate_probability: 0.999": "gate_probability: 0.99"}))
    plan = plan_reload(old, new)
    assert isinstance(plan, Plan)
    assert plan.line() == (
        "reload: controller.gains.kx 1.0 → 4.0, controller.gains.ky 1.0 → 3.0, "
        "controller.gains.ktheta 0.81 → 2.0, limits.max_accel_mps2 3.0 → 2.0, "
        "estimator.filter.gate_probability 0.999 → 0.99")
    assert set(plan.tuning) == {"controller", "limits", "estimator"}  # one retune each


def test_the_loose_heartbeat_edit_applies(tmp_path):
    """The real-time runs below need drives that outlast a busy machine's stalls: the edit
    of default.yaml's consumer timeout took (write_config also refuses an edit that finds
    no line)."""
    loaded = load_config(write_config(tmp_path / "a.yaml"))
    assert loaded.drives.heartbeat.consumer_timeout_s == 2.0
    assert loaded.trajectory.scenario == str(SCENARIO)


def test_a_locked_key_refuses_the_whole_file_naming_key_values_and_reason(tmp_path):
    old = load_config(write_config(tmp_path / "a.yaml"))
    new = load_config(write_config(tmp_path / "b.yaml", **NEW_GAINS_EDIT,
                                   **{"left_node_id: 1": "left_node_id: 3",
                                      "rate_hz: 1000": "rate_hz: 500"}))
    refused = plan_reload(old, new)
    assert isinstance(refused, Refused)
    assert refused.lines() == (
        "reload refused, old settings kept: loop.rate_hz 1000.0 → 500.0 is locked: the period "
        "is the ticker's, the limiter's per-cycle step and the filter's time base, all built "
        "at start; restart crawlerd to change it",
        "reload refused, old settings kept: drives.left_node_id 1 → 3 is locked: node ids, "
        "units, heartbeats and ramps are set up in the drives over SDO at bring-up; restart "
        "crawlerd to change it")


def test_every_key_of_the_schema_is_live_or_locked_with_a_reason_and_others_are_locked():
    """The rules come from the schema's own markers: every key that can hold a value (both
    gain forms, the fixed-icr model, null sections) carries one, with its reason."""
    from daemon.config.schema import CrawlerdConfig
    from daemon.config.settings import markers

    keys = [(key, m) for key, m, holds_value in markers(CrawlerdConfig) if holds_value]
    assert len(keys) > 100
    for key, m in keys:
        assert m is not None and m.reason.strip(), (
            f"{key}: define it with setting(..., live=<why> or locked=<why>)")
        assert rule_for(key) == Rule(key, m.live, m.reason)
    for key, _ in flatten(CrawlerdConfig().model_dump()):
        assert rule_for(key).reason != UNDECLARED, key
    assert rule_for("controller.fixed_icr.model.x_m").reason == rule_for(
        "controller.fixed_icr.model").reason
    assert not rule_for("newsection.key").live
    assert rule_for("newsection.key").reason == UNDECLARED
    assert rule_for("estimator.filter.gate_probability").live
    assert not rule_for("estimator.filter.history_s").live
    assert rule_for("newsection.key", {**RULES, "newsection": Rule("newsection", True, "a "
                                                                   "test's own")}).live


def test_every_section_with_a_live_key_converts_to_a_keyword_of_the_loops_retune():
    """A live key is applied by `getattr(config, section).resolve()` handed to
    ControlLoop.retune under the section's name: a section marked live without that would
    fail on the loop thread."""
    import inspect

    from daemon.config.schema import CrawlerdConfig
    from daemon.runtime.loop import ControlLoop

    live = {key.partition(".")[0] for key, rule in RULES.items() if rule.live}
    assert live == {"controller", "limits", "estimator"}
    keywords = inspect.signature(ControlLoop.retune).parameters
    for name in live:
        assert name in keywords
        getattr(CrawlerdConfig(), name).resolve()


def test_a_speed_limit_above_the_start_value_is_refused_below_it_accepted(tmp_path):
    started = load_config(write_config(tmp_path / "a.yaml"))
    slower = load_config(write_config(tmp_path / "b.yaml",
                                      **{"max_speed_mps: 1.5": "max_speed_mps: 1.0"}))
    faster = load_config(write_config(tmp_path / "c.yaml",
                                      **{"max_speed_mps: 1.5": "max_speed_mps: 2.0"}))
    assert isinstance(plan_reload(started, slower), Plan)
    assert isinstance(plan_reload(slower, started, started), Plan)  # back up to the start
    refused = plan_reload(slower, faster, started)
    assert isinstance(refused, Refused)
    assert "limits.max_speed_mps 2.0 is above 1.5, the drives' own setpoint clamp" in \
        refused.reasons[0]


def test_a_filter_retune_keeps_its_state_and_changes_its_noise():
    config = load_config(DEFAULT)
    settings, imu = config.estimator.filter.resolve(), config.estimator.imu.resolve()
    ekf = VirtualModelFilter(settings, ModelLimits(0.34, 0.55), imu, 0.001, 0.0,
                             Pose(x_m=1.0, y_m=2.0, theta_rad=0.3))
    x, P = list(ekf.x), ekf.P.copy()
    noisier = imu.__class__(imu.rate_hz, 4 * imu.gyro_noise_density_radps_per_rthz,
                            imu.gyro_bias_sigma_radps, imu.gyro_bias_walk_radps_per_rts)
    ekf.retune(EstimatorTuning(FilterTuning.of(settings, noisier),
                               config.estimator.direct.resolve()))
    assert ekf.x == x and (ekf.P == P).all()
    assert ekf._r_gyro == pytest.approx(16 * FilterTuning.of(settings, imu).r_gyro)


def test_a_limiter_retune_keeps_the_last_setpoint_and_takes_the_new_step():
    config = load_config(DEFAULT)
    limiter = SetpointLimiter(config.limits.resolve(), 0.001)
    limiter.apply(CrawlerSetpoint(left_mps=1.0, right_mps=1.0))
    last = limiter.last
    limiter.retune(config.limits.model_copy(update={"max_accel_mps2": 10.0}).resolve())
    assert limiter.last == last and limiter.step_mps == pytest.approx(0.01)


FIXED_MODEL = {"identified_on: loose_sand": "identified_on: loose_sand\n"
                                            "    model: {x_m: 0.05, y_m: 0.01, tread_m: 0.4}"}


@pytest.mark.parametrize("kind", ["proposed", "conventional", "fixed-icr", "pure-pursuit"])
def test_a_reload_reaches_the_running_controller_through_retune(tmp_path, kind):
    """The loop as Daemon.run builds it, on emulated drives: the plan of a gain (and
    lookahead) edit, applied as TuningSlot applies it, changes what the running controller
    commands to what a controller built with the new settings commands."""
    from daemon.core.controllers import build_controller
    from daemon.core.kinematics import VirtualModel
    from tests import bad_input as bi

    kind_edit = {"kind: proposed": f"kind: {kind}", **FIXED_MODEL}
    lookahead = {"  fixed_icr:": "  pure_pursuit: {lookahead_time_s: 0.5}\n  fixed_icr:"}
    old = load_config(write_config(tmp_path / "a.yaml", **kind_edit))
    new = load_config(write_config(tmp_path / "b.yaml", **kind_edit, **NEW_GAINS_EDIT,
                                   **lookahead))
    rig = bi.make_loop_rig(old)
    try:
        for _ in range(20):
            rig.cycle()
        trajectory = rig.loop.trajectory
        desired = trajectory.at(trajectory.start_s + 2.0)
        pose = Pose(x_m=desired.x_m - 0.05, y_m=desired.y_m + 0.03,
                    theta_rad=desired.theta_rad + 0.02)
        model = VirtualModel(0.02, -0.01, 0.36)

        def command(controller):
            return controller.command(2.0, desired, pose, model)

        def built(config):
            c = config.controller
            return build_controller(kind, c.gains.resolve(), config.vehicle.tread_m,
                                    trajectory, c.pure_pursuit.resolve(),
                                    c.fixed_icr.resolve())

        assert command(rig.loop.controller) == command(built(old))
        plan = plan_reload(old, new)
        assert isinstance(plan, Plan)
        rig.loop.limiter.reset()
        plan.apply(rig.loop)
        assert command(rig.loop.controller) == command(built(new)) != command(built(old))
        rig.cycle()  # and the loop runs on
    finally:
        rig.close()


def test_the_loop_threads_part_of_a_reload_is_a_few_calls_that_convert_nothing(tmp_path):
    """What the loop pays for a reload touching every live section (gains, limits, the
    filter's noise): Plan.apply, the loop's retune and each component's, which assign
    values the reload thread converted already. Counted, not timed: a count does not
    change with the machine's load (the time it takes is `make bench`'s reload_stall_ratio)."""
    import sys

    from tests import bad_input as bi

    old = load_config(write_config(tmp_path / "a.yaml"))
    new = load_config(write_config(tmp_path / "b.yaml", **NEW_GAINS_EDIT,
                                   **{"max_accel_mps2: 3.0": "max_accel_mps2: 2.0",
                                      "gate_probability: 0.999": "gate_probability: 0.99"}))
    plan = plan_reload(old, new)
    assert isinstance(plan, Plan) and set(plan.tuning) == {"controller", "limits", "estimator"}
    rig = bi.make_loop_rig(old)
    calls: list[str] = []

    def profile(frame, event, arg) -> None:
        if event in ("call", "c_call"):
            calls.append(getattr(arg, "__qualname__", None) or frame.f_code.co_qualname)

    try:
        rig.cycle()
        sys.setprofile(profile)
        try:
            plan.apply(rig.loop)
        finally:
            sys.setprofile(None)
        rig.cycle()
    finally:
        rig.close()
    calls = calls[:-1]  # sys.setprofile's own call, counted on the way out
    assert calls[:2] == ["Plan.apply", "ControlLoop.retune"], calls
    assert len(calls) <= 8, calls  # retune of the controller, filter and limiter: no more


def test_a_reload_reaches_either_estimator_through_retune(tmp_path):
    """The EKF takes the filter's part of the tuning, the direct method its gains."""
    from daemon.estimation.direct_model import DirectModelEstimator
    from daemon.estimation.direct_pose import DirectStateEstimator
    from daemon.estimation.tuning import chi2_2_ppf

    old = load_config(write_config(tmp_path / "a.yaml"))
    new = load_config(write_config(tmp_path / "b.yaml",
                                   **{"gate_probability: 0.999": "gate_probability: 0.99",
                                      "position_gain: 0.3": "position_gain: 0.5"}))
    plan = plan_reload(old, new)
    assert isinstance(plan, Plan) and set(plan.tuning) == {"estimator"}
    tuning = plan.tuning["estimator"]
    limits = ModelLimits(0.34, 0.55)
    ekf = VirtualModelFilter(old.estimator.filter.resolve(), limits,
                             old.estimator.imu.resolve(), 0.001, 0.0,
                             Pose(x_m=0.0, y_m=0.0, theta_rad=0.0))
    ekf.retune(tuning)
    assert ekf._gate2 == pytest.approx(chi2_2_ppf(0.99))
    direct = DirectStateEstimator(DirectModelEstimator(limits, 10.0, 0.001, 0.01, 0.02),
                                  old.estimator.direct.resolve(), 0.001,
                                  Pose(x_m=0.0, y_m=0.0, theta_rad=0.0))
    direct.retune(tuning)
    assert direct.gains == new.estimator.direct.resolve()


# -- the reload path, from the file, against the simulated vehicle ------------------------
class Captured(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def _law_setpoint(gains: Gains, record: CycleRecord, last, limits, period_s):
    """What the limiter lets out of the law with `gains` on the cycle's own inputs."""
    est = record.estimate
    command, _ = VirtualRobotLaw(gains).command(est.pose, est.model, record.desired)
    limiter = SetpointLimiter(limits, period_s)
    limiter.reset(last)
    return limiter.apply(command)


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    """One real-time run: a reload with a locked key, one with a bad value, one good one.

    SIGHUP goes to this process, as `systemctl reload` sends it; each next step waits for
    the previous reload to finish. The acceleration limit is high so the limiter lets each
    cycle's command through and a gain change shows in the setpoint.
    """
    tmp = tmp_path_factory.mktemp("reload")
    loose = {"max_accel_mps2: 3.0": "max_accel_mps2: 1000.0"}
    path = write_config(tmp / "crawlerd.yaml", **loose)
    steps = [
        lambda: write_config(path, **loose, **NEW_GAINS_EDIT,
                             **{"channel: crawlerd": "channel: crawlerd2"}),
        lambda: write_config(path, **loose, **{"kx: 1.0 ": "kx: -1.0 "}),
        lambda: write_config(path, **loose, **NEW_GAINS_EDIT),
    ]
    started = load_config(path)
    config = demo_config(started)
    daemon = Daemon(config, load_scenario(SCENARIO).trajectory)
    vehicle = start_vehicle(config, load_scenario(SCENARIO), daemon.sensors.local_address[1])
    reloader = Reloader(path, started, daemon.tuning)
    captured = Captured()
    logger = logging.getLogger("crawlerd")
    level = logger.level
    logger.addHandler(captured)
    logger.setLevel(logging.INFO)
    old_hup = signal.signal(signal.SIGHUP, lambda _n, _f: reloader.request())
    records: list[CycleRecord] = []
    sent: list[float] = []  # when each step's SIGHUP went out
    try:
        reloader.start()
        daemon.bring_up()
        daemon.wait_for_sensors()

        def on_cycle(record: CycleRecord) -> None:
            records.append(record)
            if daemon.stats.cycles < 500 or reloader.completed < len(sent):
                return
            if len(sent) < len(steps):
                steps[len(sent)]()
                sent.append(record.t_s)
                os.kill(os.getpid(), signal.SIGHUP)
            elif reloader.last_applied_s is None or record.t_s > reloader.last_applied_s + 0.5:
                daemon.stop_requested.set()

        threading.Timer(30.0, daemon.stop_requested.set).start()  # a safety net only
        daemon.run(on_cycle)
    finally:
        signal.signal(signal.SIGHUP, old_hup)
        logger.removeHandler(captured)
        logger.setLevel(level)
        reloader.close()
        vehicle.close_with(daemon)
    return {"records": records, "sent": sent, "reloader": reloader, "log": captured.lines,
            "path": path, "limits": config.limits.resolve(), "period_s": config.loop.period_s,
            "old": started.controller.gains.resolve()}


def _acting(run, gains, first: int, end: int) -> list[bool]:
    """For each tracking record in [first, end): is its setpoint the law's with `gains`?"""
    rec = run["records"]
    return [rec[i].setpoint == _law_setpoint(gains, rec[i], rec[i - 1].setpoint, run["limits"],
                                             run["period_s"])
            for i in range(max(first, 1), end)
            if rec[i].desired is not None and rec[i].estimate is not None]


def test_new_gains_act_from_the_cycle_after_acceptance(scripted):
    run = scripted
    reloader = run["reloader"]
    assert (reloader.refused, reloader.accepted) == (2, 1)
    applied = reloader.last_applied_s
    i = next(i for i, r in enumerate(run["records"]) if r.t_s == applied)
    before = _acting(run, run["old"], i - 50, i + 1)  # up to the accepting cycle: the old law
    after = _acting(run, NEW_GAINS, i + 1, i + 51)  # from the next cycle on: the new one
    assert len(before) == 51 and all(before)
    assert len(after) == 50 and all(after)
    assert not any(_acting(run, run["old"], i + 1, i + 51))  # which commands something else
    assert [line for line in run["log"] if line.startswith("reload: controller")] == [
        "reload: controller.gains.kx 1.0 → 4.0, controller.gains.ky 1.0 → 3.0, "
        "controller.gains.ktheta 0.81 → 2.0"]


def test_a_locked_key_and_a_bad_value_are_refused_and_the_old_gains_keep_acting(scripted):
    run = scripted
    refusals = [line for line in run["log"] if line.startswith("reload refused")]
    assert refusals[0] == (
        "reload refused, old settings kept: can.channel 'crawlerd' → 'crawlerd2' is locked: "
        "the bus is opened at start; restart crawlerd to change it")
    kx_line = next(n for n, line in enumerate(run["path"].read_text().splitlines(), 1)
                   if line.strip().startswith("kx:"))
    assert refusals[1] == (f"reload refused, old settings kept: {run['path']}:{kx_line}: "
                           "controller.gains.kx = -1.0: Input should be greater than 0")
    assert len(refusals) == 2
    times = [r.t_s for r in run["records"]]
    first, last = times.index(run["sent"][0]), times.index(run["reloader"].last_applied_s)
    acting = _acting(run, run["old"], first, last + 1)
    assert len(acting) > 10 and all(acting)


def test_hundreds_of_reloads_in_a_real_time_run_are_each_applied_and_logged():
    """36 s of the demo: 1.5 s with a SIGHUP every 20 ms (the next one waits for the
    previous reload), the file flipping between two gain sets, then 0.5 s without, and so
    on. Every reload goes the whole way and is applied and logged: over 1,000 on an idle
    machine; the checker runs at SCHED_BATCH, below the loop, so with the
    machine's cores taken by other work fewer complete (617 seen at a load average of 4.8
    on 2 cores), and the test asks for 200. What the loop thread pays for one is counted in
    test_the_loop_threads_part_of_a_reload_is_a_few_calls_that_convert_nothing; its CPU
    time is printed here, not bounded (94 µs at most under a load of 4.8, 492 µs seen in
    a fresh-clone run beside other tests: a thread's CPU time is not load-free on a
    virtual machine); whether the reloading blocks stall more often than the quiet ones
    is `make bench`'s reload_stall_ratio (side by side, in one run)."""
    from tests.reload_load import run

    figures = run(duration_s=36.0, every_s=0.020, block_s=1.5, quiet_s=0.5)
    print(figures)
    assert figures["failure"] is None
    assert figures["reloads_applied"] >= 200 and figures["reloads_refused"] == 0
    assert figures["reload_log_lines"] == figures["reloads_applied"]


def test_crawlerd_run_reloads_on_sighup_and_restores_the_handler_after(tmp_path):
    """serve(), as `crawlerd run` calls it: SIGHUP while tracking applies the new file; the
    checker process ends with the run and SIGHUP's old handler is back."""
    from daemon.service.notify import SdNotify
    from daemon.service.systemd import serve

    path = write_config(tmp_path / "crawlerd.yaml")
    started = load_config(path)
    config = demo_config(started)
    scenario = load_scenario(SCENARIO)
    daemon = Daemon(config, scenario.trajectory)
    vehicle = start_vehicle(config, scenario, daemon.sensors.local_address[1])
    reloader = Reloader(path, started, daemon.tuning)
    before = signal.getsignal(signal.SIGHUP)

    def operator() -> None:
        """Edit and SIGHUP once tracking; stop once the reload is through. The checker runs
        on idle CPU only: on a saturated machine its start can take many seconds."""
        while daemon.stats.cycles < 300 and not daemon.stop_requested.is_set():
            threading.Event().wait(0.05)
        write_config(path, **NEW_GAINS_EDIT)
        os.kill(os.getpid(), signal.SIGHUP)
        reloader.wait_completed(1, 25.0)
        daemon.stop_requested.set()

    side = threading.Thread(target=operator, daemon=True)
    side.start()
    try:
        serve(daemon, SdNotify(env={}), reloader=reloader)
    finally:
        vehicle.close_with(daemon)
    side.join(timeout=5)
    assert daemon.failure is None
    assert (reloader.accepted, reloader.refused) == (1, 0)
    assert reloader.running.controller.gains.resolve() == NEW_GAINS
    assert signal.getsignal(signal.SIGHUP) is before
    assert reloader.checker.proc is None

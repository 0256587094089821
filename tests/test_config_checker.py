"""The reload's config checker process (daemon/reload/checker.py): plans against the settings
running, refusals, and a child that does not answer within its time."""

import os
import signal
import time

import pytest

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.reload.checker import ConfigChecker
from daemon.reload.rules import Change, Plan, Refused

DEFAULT = config_dir() / "default.yaml"
STARTED = load_config(DEFAULT).model_dump_json()


def edited(path, old: str, new: str):
    text = DEFAULT.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    return path


def test_a_checker_that_does_not_answer_is_refused_in_its_time_and_replaced():
    # its start (imports, at low priority) may take long on a busy machine: not timed here
    checker = ConfigChecker(STARTED, timeout_s=120.0)
    try:
        assert checker.plan(DEFAULT) == Plan((), {})  # started, answering: nothing changed
        checker.timeout_s = 1.0
        os.kill(checker.proc.pid, signal.SIGSTOP)  # a child the machine gives no CPU
        started = time.monotonic()
        refused = checker.plan(DEFAULT)
        assert isinstance(refused, Refused)
        assert "the config checker did not answer within 1 s" in refused.reasons[0]
        assert time.monotonic() - started < 5.0
        assert checker.proc is None  # the stuck child is gone ...
        checker.timeout_s = 120.0
        assert checker.plan(DEFAULT) == Plan((), {})  # ... and a fresh one answers
    finally:
        checker.close()


def test_plans_diff_against_the_committed_settings_also_in_a_restarted_child(tmp_path):
    """The child keeps the settings running; a commit moves them on, in this process and in
    the child, and a child started afresh (after a kill) is handed them."""
    faster = edited(tmp_path / "faster.yaml", "kx: 1.0 ", "kx: 4.0 ")
    checker = ConfigChecker(STARTED, timeout_s=120.0)
    try:
        plan = checker.plan(faster)
        assert isinstance(plan, Plan)
        assert plan.changes == (Change("controller.gains.kx", 1.0, 4.0),)
        assert set(plan.tuning) == {"controller"}
        assert checker.plan(faster).changes  # not committed: still a change
        checker.commit()
        assert load_config(faster).model_dump_json() == checker.running
        assert checker.plan(faster) == Plan((), {})
        checker.kill()
        back = checker.plan(DEFAULT)  # a fresh child, planning against kx 4.0
        assert back.changes == (Change("controller.gains.kx", 4.0, 1.0),)
        os.kill(checker.proc.pid, signal.SIGKILL)  # the child dies before the commit ...
        checker.proc.wait()
        checker.commit()  # ... which still holds here, and is handed to its successor
        assert checker.plan(DEFAULT) == Plan((), {})
    finally:
        checker.close()


def test_a_refused_file_comes_back_naming_it_and_a_locked_key_is_refused(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("loop:\n  rate_hz: -5\n")
    locked = edited(tmp_path / "locked.yaml", "rate_hz: 1000", "rate_hz: 500")
    checker = ConfigChecker(STARTED)
    try:
        refused = checker.plan(bad)
        assert isinstance(refused, Refused)
        assert "bad.yaml:2" in refused.reasons[0] and "rate_hz" in refused.reasons[0]
        refused = checker.plan(locked)
        assert isinstance(refused, Refused)
        assert refused.reasons[0].startswith("loop.rate_hz 1000.0 → 500.0 is locked")
    finally:
        checker.close()


@pytest.mark.parametrize(("idle_only", "policy"),
                         [(True, os.SCHED_IDLE), (False, os.SCHED_BATCH)])
def test_the_checker_runs_below_the_loop_idle_or_batch_as_the_loop_is_normal_or_fifo(
        idle_only, policy):
    """Under a FIFO loop, SCHED_BATCH gets its share when other work saturates the machine
    (the loop preempts it at once); under a normal-priority loop, idle CPU only. The child
    takes its policy first thing (not waited for here: on a saturated machine an idle child
    gets no CPU for its imports)."""
    checker = ConfigChecker(STARTED, idle_only=idle_only)
    try:
        checker.start()
        pid = checker.proc.pid
        deadline = time.monotonic() + 60.0
        while os.sched_getscheduler(pid) != policy and time.monotonic() < deadline:
            time.sleep(0.01)
        assert os.sched_getscheduler(pid) == policy
    finally:
        checker.kill()

"""The reload's config checker process (daemon/reload/checker.py): answers, refusals, and a
child that does not answer within its time."""

import os
import signal
import time

import pytest

from daemon.config.paths import config_dir
from daemon.config.yamlconf import ConfigError
from daemon.reload.checker import ConfigChecker

DEFAULT = config_dir() / "default.yaml"


def test_a_checker_that_does_not_answer_is_refused_in_its_time_and_replaced():
    # its start (imports, at low priority) may take long on a busy machine: not timed here
    checker = ConfigChecker(timeout_s=120.0)
    try:
        assert checker.load(DEFAULT).loop.rate_hz == 1000.0  # started, answering
        checker.timeout_s = 1.0
        os.kill(checker.proc.pid, signal.SIGSTOP)  # a child the machine gives no CPU
        started = time.monotonic()
        with pytest.raises(ConfigError, match=r"did not answer within 1 s"):
            checker.load(DEFAULT)
        assert time.monotonic() - started < 5.0
        assert checker.proc is None  # the stuck child is gone ...
        checker.timeout_s = 120.0
        assert checker.load(DEFAULT).loop.rate_hz == 1000.0  # ... and a fresh one answers
    finally:
        checker.close()


def test_a_refused_file_comes_back_as_a_config_error_naming_it(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("loop:\n  rate_hz: -5\n")
    checker = ConfigChecker()
    try:
        with pytest.raises(ConfigError, match=r"bad.yaml:2.*rate_hz"):
            checker.load(bad)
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
    checker = ConfigChecker(idle_only=idle_only)
    try:
        checker.start()
        pid = checker.proc.pid
        deadline = time.monotonic() + 60.0
        while os.sched_getscheduler(pid) != policy and time.monotonic() < deadline:
            time.sleep(0.01)
        assert os.sched_getscheduler(pid) == policy
    finally:
        checker.kill()

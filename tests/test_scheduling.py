"""The loop thread's real-time scheduling: taken where allowed, given back when the loop ends."""

from __future__ import annotations

import os
import threading

from daemon.runtime.scheduling import realtime
from tests.unavailable import unavailable


def fifo_allowed() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def test_fifo_for_the_calling_thread_only_and_restored_after():
    """The telemetry writer and the sensor threads, started before the loop, stay at normal
    priority; the loop thread gets its policy back when the loop ends."""
    if not fifo_allowed():
        unavailable("SCHED_FIFO is not allowed to this user")
    seen: dict[str, int] = {}
    go = threading.Event()

    def helper_thread() -> None:
        go.wait()
        seen["helper"] = os.sched_getscheduler(0)

    helper = threading.Thread(target=helper_thread)
    helper.start()
    with realtime(20, lock_memory=False):
        seen["loop"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority
        go.set()
        helper.join()
    assert seen == {"loop": os.SCHED_FIFO, "priority": 20, "helper": os.SCHED_OTHER}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_priority_zero_leaves_scheduling_alone():
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with realtime(0, lock_memory=False):
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before

"""The loop thread's real-time scheduling: taken where allowed, given back when the loop ends."""

from __future__ import annotations

import os
import threading

from daemon.runtime.scheduling import HELPER_PRIORITY, realtime
from tests.unavailable import unavailable


def fifo_allowed() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def test_loop_at_its_priority_the_other_threads_just_above_normal_all_restored_after():
    """The loop thread at its FIFO priority; the threads started before it (the telemetry
    writer, the sensor link: GIL holders) at FIFO HELPER_PRIORITY while it runs, so no
    normal process preempts one holding the GIL; a thread already real-time (the simulated
    hardware) keeps its own. Every policy is back when the loop ends."""
    if not fifo_allowed():
        unavailable("SCHED_FIFO is not allowed to this user")
    policy = {}
    ready, go, done = threading.Event(), threading.Event(), threading.Event()

    def helper_thread(name: str, priority: int) -> None:
        if priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        ready.set()
        go.wait()
        policy[name] = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
        done.wait()
        policy[name + " after"] = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority

    threads = [threading.Thread(target=helper_thread, args=args)
               for args in (("writer", 0), ("hardware", 19))]
    for thread in threads:
        ready.clear()
        thread.start()
        ready.wait()
    with realtime(20, lock_memory=False):
        policy["loop"] = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
        go.set()
        while len(policy) < 3:
            threading.Event().wait(0.001)
    done.set()
    for thread in threads:
        thread.join()
    fifo, other = os.SCHED_FIFO, os.SCHED_OTHER
    assert policy == {"loop": (fifo, 20), "writer": (fifo, HELPER_PRIORITY),
                      "hardware": (fifo, 19), "writer after": (other, 0),
                      "hardware after": (fifo, 19)}
    assert os.sched_getscheduler(0) == other


def test_priority_zero_leaves_scheduling_alone():
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with realtime(0, lock_memory=False):
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before

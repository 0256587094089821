"""Real-time scheduling for the loop thread: SCHED_FIFO and locked memory, where allowed.

On a shared or virtualised 2-core machine the loop's wake-ups wait behind other processes:
a 20 s in-process demo under a load average of 3 measured period jitter p99 3.2-3.7 ms at
normal priority and 0.21-0.29 ms at SCHED_FIFO 50. The policy is set for the calling thread
(Linux applies sched_setscheduler(0, ...) to the thread; a thread the loop starts inherits
it) and restored when the loop ends (a process may run several loops: the demo's tests).

The process's other threads (the telemetry writer, the reload and GCS threads, the sensor
link, an in-process simulated vehicle) share the loop's GIL. At normal priority, a
CPU-bound process beside the daemon preempts one of them while it holds the GIL, and the
FIFO loop then waits out the other process's time slice for it (milliseconds: two busy
loops beside the demo gave 7-26 % missed deadlines). So while the loop runs FIFO they run
at SCHED_FIFO HELPER_PRIORITY, below the loop, above every normal process: they still give
the loop the GIL within GIL_SWITCH_S. The loop sleeps most of each period and the helpers
most of the time, so they do not starve a core; the kernel's RT throttling
(sched_rt_runtime_us) is the backstop if one ever spins.

Refusals (EPERM without CAP_SYS_NICE or an RLIMIT_RTPRIO: the systemd unit grants
LimitRTPRIO= and LimitMEMLOCK=) are logged, not fatal: the loop runs at normal priority.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import logging
import os
import sys
import threading
from collections.abc import Iterator

log = logging.getLogger("crawlerd")
MCL_CURRENT, MCL_FUTURE = 1, 2


#: The longest another thread of the process may keep the GIL once the loop wants it
#: (CPython's default is 5 ms, five periods at 1 kHz): the reload thread, the telemetry
#: writer, the sensor link's parsing, or the in-process simulated vehicle.
GIL_SWITCH_S = 0.0005

#: SCHED_FIFO priority of the process's other threads while the loop runs FIFO: above any
#: normal process, below the loop and the simulated hardware (the loop's priority - 1).
HELPER_PRIORITY = 1


@contextlib.contextmanager
def realtime(priority: int, lock_memory: bool) -> Iterator[None]:
    """For the duration of the block: SCHED_FIFO at `priority` (1-99; 0 leaves scheduling
    alone) for the calling thread, mlockall(MCL_CURRENT | MCL_FUTURE) if asked, and the
    interpreter's GIL switch interval at most GIL_SWITCH_S."""
    restore = _fifo(priority) if priority else None
    helpers = _raise_helpers() if restore is not None else {}
    libc = _locked() if lock_memory else None
    switch = sys.getswitchinterval()
    sys.setswitchinterval(min(switch, GIL_SWITCH_S))
    try:
        yield
    finally:
        sys.setswitchinterval(switch)
        if libc is not None:
            libc.munlockall()
        _lower_helpers(helpers)
        if restore is not None:
            os.sched_setscheduler(0, *restore)


def _fifo(priority: int) -> tuple[int, os.sched_param] | None:
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        log.warning("SCHED_FIFO %d refused (%s): thread %s runs at normal priority",
                    priority, exc.strerror, threading.current_thread().name)
        return None
    log.info("thread %s at SCHED_FIFO %d", threading.current_thread().name, priority)
    return before


def _raise_helpers() -> dict[int, tuple[int, os.sched_param]]:
    """The process's other threads at normal (or batch) policy to SCHED_FIFO HELPER_PRIORITY;
    their policies before, by thread id. A thread already real-time keeps its own."""
    raised = {}
    own = threading.get_native_id()
    for tid in _thread_ids():
        if tid == own:
            continue
        try:
            before = os.sched_getscheduler(tid), os.sched_getparam(tid)
            if before[0] not in (os.SCHED_OTHER, os.SCHED_BATCH):
                continue
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(HELPER_PRIORITY))
        except OSError:  # ended meanwhile, or refused: it keeps its policy
            continue
        raised[tid] = before
    return raised


def _lower_helpers(raised: dict[int, tuple[int, os.sched_param]]) -> None:
    """Back to their policies, those still at the one _raise_helpers gave them (another loop
    of the process may have raised one since: it restores it itself)."""
    for tid, before in raised.items():
        with contextlib.suppress(OSError):
            if (os.sched_getscheduler(tid) == os.SCHED_FIFO
                    and os.sched_getparam(tid).sched_priority == HELPER_PRIORITY):
                os.sched_setscheduler(tid, *before)


def _thread_ids() -> list[int]:
    try:
        return [int(name) for name in os.listdir("/proc/self/task")]
    except OSError:
        return []


def _locked() -> ctypes.CDLL | None:
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        log.warning("mlockall refused (%s): memory not locked", os.strerror(ctypes.get_errno()))
        return None
    log.info("memory locked (mlockall)")
    return libc

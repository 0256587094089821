"""Python's garbage collector runs between the loop's cycles, never inside one
(daemon/runtime/gc_slack.py), and still frees cyclic garbage."""

from __future__ import annotations

import gc
import weakref

from daemon.runtime.gc_slack import FULL_EVERY_S, SlackCollector


class Node:
    """A reference cycle: only the cyclic collector frees it."""

    def __init__(self) -> None:
        self.me = self


def test_collections_come_between_cycles_and_still_free_cyclic_garbage():
    in_cycle = False
    started_in_cycle: list[bool] = []

    def watch(phase: str, info: dict) -> None:
        if phase == "start":
            started_in_cycle.append(in_cycle)

    gc.callbacks.append(watch)
    try:
        with SlackCollector(0.0) as slack:
            first = weakref.ref(Node())
            period = 0.01
            for k in range(20_000):  # 200 s of cycles at 100 Hz, 100 cyclic objects each
                in_cycle = True
                for _ in range(100):
                    Node()
                in_cycle = False
                slack.after_cycle(k * period)
            assert first() is None, "cyclic garbage was never collected"
    finally:
        gc.callbacks.remove(watch)
    assert started_in_cycle and not any(started_in_cycle)
    young, middle, full = slack.collections
    assert young > middle > 0
    assert 1 <= full <= 200.0 / FULL_EVERY_S


def test_the_automatic_collector_is_off_inside_and_as_before_after():
    assert gc.isenabled()
    with SlackCollector(0.0):
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with SlackCollector(0.0):
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()

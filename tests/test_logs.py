"""Log lines go to stderr as it is at each record (daemon/service/logs.py)."""

from __future__ import annotations

import io
import logging
import sys

from daemon.service.logs import setup_logging


def test_a_record_after_stderr_was_swapped_and_closed_goes_to_the_new_one(monkeypatch):
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    try:
        first = io.StringIO()
        monkeypatch.setattr(sys, "stderr", first)
        setup_logging("INFO")
        first.close()  # what pytest's capture does to a test's stderr after it
        second = io.StringIO()
        monkeypatch.setattr(sys, "stderr", second)
        logging.getLogger("crawlerd").warning("drive node 1 left armed")
        text = second.getvalue()
    finally:
        root.handlers[:], _ = saved
        root.setLevel(saved[1])
    assert "WARNING crawlerd: drive node 1 left armed" in text
    assert "Logging error" not in text

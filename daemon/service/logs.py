"""Plain log lines that read well in journald and on a terminal.

Under systemd (JOURNAL_STREAM set) each line carries a `<N>` syslog priority prefix, which
journald turns into the entry's level; journald adds its own timestamp. On a terminal, lines
start with the time instead.
"""

from __future__ import annotations

import logging
import os
import sys
from typing import TextIO

_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3,
             logging.CRITICAL: 2}


class JournalFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"<{_PRIORITY.get(record.levelno, 6)}>{super().format(record)}"


class StderrHandler(logging.StreamHandler):
    """Writes to sys.stderr as it is when a record comes, not as it was when the handler
    was made (as logging's own last-resort handler does). Bound at set-up, a `main()` run
    in a process that later swapped and closed its stderr (pytest's capture) made every
    later record fail with a traceback printed in its place: 4,000 in one CI run, on the
    reload thread, and the loop missed deadlines behind them."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, _value: object) -> None:
        pass


def setup_logging(level: str = "INFO") -> None:
    handler = StderrHandler()
    if os.environ.get("JOURNAL_STREAM"):
        handler.setFormatter(JournalFormatter("%(name)s: %(message)s"))
    else:
        handler.setFormatter(logging.Formatter(
            "%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    logging.getLogger("canopen").setLevel(max(logging.WARNING, root.level))  # a line per SDO

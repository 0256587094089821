"""What crawlerd's exit status means (sysexits(3) numbers where one fits); README "Commands"."""

from __future__ import annotations

OK = 0
FAILED = 1  # the job ran and failed (a run ended on a fault it could not recover from)
USAGE = 2  # bad command line (argparse's own)
DATAERR = 65  # EX_DATAERR: `plot` got a file that is not a crawlerd telemetry log
NOINPUT = 66  # EX_NOINPUT: `plot`'s log is missing or unreadable
UNAVAILABLE = 69  # EX_UNAVAILABLE: the drives would not enable or the sensors stayed silent
CONFIG = 78  # EX_CONFIG: a configuration or scenario file was refused

EPILOG = ("Exit codes: 0 ok, 1 failed, 2 bad usage, 65/66 plot: garbled/missing log, "
          "69 drives would not enable or sensors silent, 78 configuration refused.")

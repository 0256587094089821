"""The child process that reads, validates and plans config files for live reloads
(daemon/reload/sighup.py), and the daemon's handle on it.

It exists so that the YAML parse, pydantic and the plan (the diff of the running settings
against the file's, the changed sections' conversions) never hold the daemon's GIL, which
the loop needs every period: done in the daemon, the JSON validation and the plan held it
~0.2 ms per reload, and the loop's lateness p99 in the reloading blocks of
`python -m tests.reload_load` was 5 × the quiet blocks'. The daemon is left a pickle of the
outcome to load (~25 µs) and a pointer to swap.

It lowers its priority before importing anything heavy (its start: numpy, scipy, pydantic,
about 1.5 s of CPU), so neither that nor a parse takes CPU the loop could use:

- the loop at SCHED_FIFO (`loop.realtime_priority` > 0): SCHED_BATCH, nice 0. The loop and
  its helper threads preempt it at once; it still gets a fair share of a machine saturated
  by other work (two busy loops beside the daemon left it no CPU under SCHED_IDLE and 5 %
  of a core at nice 10: its start took 30 s, and reloads timed out);
- the loop at normal priority: SCHED_IDLE, on what the machine leaves idle (at SCHED_BATCH
  nice 10, 60 reloads a second on a saturated two-core machine raised such a loop's misses
  by half; under SCHED_IDLE they did not change, tests/reload_load.py).

The child keeps the settings the daemon started with and those running. One JSON request
per line on its stdin:

- `{"started": S, "running": R}` (S, R: the configs as JSON text): first, and after every
  restart of the child, so a fresh child plans against what runs;
- `{"plan": path}`: answered on stdout by one frame, a 4-byte big-endian length and a
  pickle of (Plan or Refused, the file's settings as JSON text or None). The pickle comes
  from this module, run by the daemon's own interpreter: it is trusted as the daemon's code;
- `{"commit": true}`: the loop applied the last plan; its settings now run.

It ends when its stdin closes.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from daemon.reload.rules import Plan, Refused

# How long a reload waits for the checker's answer: a parse takes milliseconds of idle CPU,
# its start about 1.5 s; past this the machine has none to give, and the reload is refused.
CHECK_TIMEOUT_S = 30.0
IDLE, BATCH = "idle", "batch"  # the child's scheduling (module doc), its argument
LENGTH = struct.Struct(">I")  # an answer frame's header


class ConfigChecker:
    """The daemon's side: start the child, hand it the settings, ask for one plan at a time.

    `started`: the config the daemon started with, as JSON text (it bounds some live keys,
    daemon/reload/rules.py BOUNDS); `running` is that too, until a plan is committed.
    """

    def __init__(self, started: str, timeout_s: float = CHECK_TIMEOUT_S, *,
                 idle_only: bool = False) -> None:
        """`idle_only`: SCHED_IDLE (the loop runs at normal priority); else SCHED_BATCH."""
        self.proc: subprocess.Popen[bytes] | None = None
        self.timeout_s = timeout_s
        self.policy = IDLE if idle_only else BATCH
        self.started = self.running = started
        self._proposed: str | None = None

    def start(self) -> None:
        env = {k: v for k, v in os.environ.items()
               if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daemon.reload.checker", self.policy],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        self._send({"started": self.started, "running": self.running})

    def plan(self, path: Path, pace: Callable[[], None] | None = None) -> Plan | Refused:
        """The plan for `path` against the settings running, or why it is refused
        (`pace`: as `ask`'s)."""
        from daemon.config.yamlconf import ConfigError
        from daemon.reload.rules import Refused

        try:
            return self.outcome(self.ask(path, pace))
        except ConfigError as exc:
            return Refused.of(exc)

    def ask(self, path: Path, pace: Callable[[], None] | None = None) -> bytes:
        """The child's answer frame for `path` (this thread waits, without the GIL);
        ConfigError when the child does not answer in time or has ended.

        `pace`: called before each look at the pipe, which then does not block, so that this
        thread wakes only when `pace` returns (the reload thread: at the loop's cycle
        boundaries, while the loop sleeps; a wake on the child's answer would take the GIL
        from the loop at any moment of its cycle)."""
        from daemon.config.yamlconf import ConfigError

        if self.proc is None or self.proc.poll() is not None:
            self.start()
        deadline = time.monotonic() + self.timeout_s
        try:
            self._send({"plan": str(path)})
            if pace is not None:
                self._paced(pace, deadline)
            header = self._read(LENGTH.size, deadline)
            answer = header and self._read(LENGTH.unpack(header)[0], deadline)
        except OSError:
            answer = b""
        if answer is None:
            self.kill()
            raise ConfigError(f"{path}: the config checker did not answer within "
                              f"{self.timeout_s:g} s (it runs at low priority, and the machine "
                              "had no CPU for it); retried on the next reload")
        if not answer:
            self.close()
            raise ConfigError(f"{path}: the config checker process ended; retried on the "
                              "next reload")
        return answer

    def outcome(self, answer: bytes) -> Plan | Refused:
        """The plan or refusal of an answer frame (a pickle load, ~25 µs)."""
        outcome, self._proposed = pickle.loads(answer)
        return outcome

    def commit(self) -> None:
        """The loop applied the last plan: its settings run, here and in the child."""
        assert self._proposed is not None
        self.running = self._proposed
        proc = self.proc
        if proc is None:  # closed meanwhile (the daemon stopping): a new child gets `running`
            return
        with contextlib.suppress(OSError, ValueError):  # it ended: the same
            self._send({"commit": True}, proc)

    def _send(self, request: dict[str, object], proc: subprocess.Popen[bytes] | None = None
              ) -> None:
        """One request line. Buffered and flushed: a raw write of the settings (kilobytes)
        could end part-way when a signal (SIGHUP) interrupts it, and split the line."""
        proc = proc or self.proc
        assert proc is not None and proc.stdin is not None
        proc.stdin.write(json.dumps(request).encode() + b"\n")
        proc.stdin.flush()

    def _paced(self, pace: Callable[[], None], deadline: float) -> None:
        """Until the child's answer is there or the deadline passed, one look per `pace`."""
        assert self.proc is not None and self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            pace()
            if select.select([fd], [], [], 0.0)[0]:
                return

    def _read(self, size: int, deadline: float) -> bytes | None:
        """`size` bytes from the child; b"" if it ended, None if the deadline passed."""
        assert self.proc is not None and self.proc.stdout is not None
        fd, chunks, left = self.proc.stdout.fileno(), [], size
        while left:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                return None
            chunk = os.read(fd, left)
            if not chunk:
                return b""
            chunks.append(chunk)
            left -= len(chunk)
        return b"".join(chunks)

    def kill(self) -> None:
        """End a child that does not answer: the next request starts a fresh one."""
        if self.proc is not None:
            self.proc.kill()
        self.close()

    def close(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        if proc.stdin:
            with contextlib.suppress(OSError):
                proc.stdin.close()
        try:
            proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stdout:
            proc.stdout.close()


def _low_priority(policy: str) -> None:
    """The checker must never take a core from the loop (module doc); a parent thread under
    SCHED_FIFO would otherwise hand its policy down."""
    with contextlib.suppress(OSError, AttributeError):
        idle = os.SCHED_BATCH if policy == BATCH else os.SCHED_IDLE
        os.sched_setscheduler(0, idle, os.sched_param(0))


class _Planner:
    """The child's state: the settings started and running, the last plan's settings."""

    def __init__(self, request: dict[str, str]) -> None:
        from daemon.config.schema import CrawlerdConfig

        self.started = CrawlerdConfig.model_validate_json(request["started"])
        self.running = CrawlerdConfig.model_validate_json(request["running"])
        self.proposed = self.running

    def plan(self, path: str) -> tuple[object, str | None]:
        from daemon.config.schema import load_config
        from daemon.config.yamlconf import ConfigError
        from daemon.reload.rules import Refused, plan_reload

        try:
            new = load_config(Path(path))
        except ConfigError as exc:
            return Refused.of(exc), None
        self.proposed = new
        return plan_reload(self.running, new, self.started), new.model_dump_json()

    def commit(self) -> None:
        self.running = self.proposed


def serve_checks(policy: str) -> None:
    """The child's side: answer each request line until stdin closes (the daemon ended)."""
    _low_priority(policy)
    from daemon.reload.rules import Refused

    planner: _Planner | None = None
    out = sys.stdout.buffer
    for line in sys.stdin:
        request = json.loads(line)
        if "started" in request:
            planner = _Planner(request)
        elif "commit" in request and planner is not None:
            planner.commit()
        elif "plan" in request:
            try:
                assert planner is not None, "no settings were given before a plan"
                answer = planner.plan(request["plan"])
            except Exception as exc:  # a bug here must not end the daemon's reloads
                answer = Refused((f"{request['plan']}: {type(exc).__name__}: {exc}",)), None
            blob = pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL)
            out.write(LENGTH.pack(len(blob)) + blob)
            out.flush()


if __name__ == "__main__":
    serve_checks(sys.argv[1] if len(sys.argv) > 1 else IDLE)

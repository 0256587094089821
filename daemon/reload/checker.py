"""The child process that reads and validates config files for live reloads
(daemon/reload/sighup.py), and the daemon's handle on it.

It exists so that the YAML parse and pydantic never hold the daemon's GIL, which the loop
needs every period. It lowers its priority before importing anything heavy (its start:
numpy, scipy, pydantic, about 1.5 s of CPU), so neither that nor a parse takes CPU the loop
could use:

- the loop at SCHED_FIFO (`loop.realtime_priority` > 0): SCHED_BATCH, nice 0. The loop and
  its helper threads preempt it at once; it still gets a fair share of a machine saturated
  by other work (two busy loops beside the daemon left it no CPU under SCHED_IDLE and 5 %
  of a core at nice 10: its start took 30 s, and reloads timed out);
- the loop at normal priority: SCHED_IDLE, on what the machine leaves idle (at SCHED_BATCH
  nice 10, 60 reloads a second on a saturated two-core machine raised such a loop's misses
  by half; under SCHED_IDLE they did not change, tests/reload_load.py).

One request per line: a JSON path in; `C` + the config as JSON, or `E` + the refusal text
as a JSON string, out. It ends when its stdin closes.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from daemon.config.schema import CrawlerdConfig

# How long a reload waits for the checker's answer: a parse takes milliseconds of idle CPU,
# its start about 1.5 s; past this the machine has none to give, and the reload is refused.
CHECK_TIMEOUT_S = 30.0
IDLE, BATCH = "idle", "batch"  # the child's scheduling (module doc), its argument


class ConfigChecker:
    """The daemon's side: start the child, ask it for one file at a time."""

    def __init__(self, timeout_s: float = CHECK_TIMEOUT_S, *, idle_only: bool = False) -> None:
        """`idle_only`: SCHED_IDLE (the loop runs at normal priority); else SCHED_BATCH."""
        self.proc: subprocess.Popen[str] | None = None
        self.timeout_s = timeout_s
        self.policy = IDLE if idle_only else BATCH

    def start(self) -> None:
        env = {k: v for k, v in os.environ.items()
               if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "daemon.reload.checker", self.policy],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True, bufsize=1, env=env)

    def load(self, path: Path) -> CrawlerdConfig:
        """The validated config in `path`; ConfigError with the file, line and key if not."""
        return self.parse(self.ask(path))

    def ask(self, path: Path) -> str:
        """The child's answer line for `path` (this thread waits, without the GIL)."""
        # imported here, not at the top: the child runs this module before it may import them
        from daemon.config.yamlconf import ConfigError

        if self.proc is None or self.proc.poll() is not None:
            self.start()
        assert self.proc is not None and self.proc.stdin and self.proc.stdout
        try:
            self.proc.stdin.write(json.dumps(str(path)) + "\n")
            self.proc.stdin.flush()
            ready, _, _ = select.select([self.proc.stdout], [], [], self.timeout_s)
            answer = self.proc.stdout.readline() if ready else None
        except OSError:
            answer = ""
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

    def parse(self, answer: str) -> CrawlerdConfig:
        """The config of an answer line (about 0.1 ms: pydantic's JSON validation)."""
        from daemon.config.schema import CrawlerdConfig
        from daemon.config.yamlconf import ConfigError

        if answer[0] == "E":
            raise ConfigError(json.loads(answer[1:]))
        return CrawlerdConfig.model_validate_json(answer[1:])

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


def serve_checks(policy: str) -> None:
    """The child's side: answer each request line until stdin closes (the daemon ended)."""
    _low_priority(policy)
    from daemon.config.schema import load_config
    from daemon.config.yamlconf import ConfigError

    for line in sys.stdin:
        try:
            answer = "C" + load_config(Path(json.loads(line))).model_dump_json()
        except ConfigError as exc:
            answer = "E" + json.dumps(str(exc))
        except Exception as exc:  # a bug here must not end the daemon's reloads
            answer = "E" + json.dumps(f"{line.strip()}: {type(exc).__name__}: {exc}")
        sys.stdout.write(answer + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    serve_checks(sys.argv[1] if len(sys.argv) > 1 else IDLE)

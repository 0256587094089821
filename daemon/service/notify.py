"""systemd's service notification protocol (sd_notify(3)), spoken directly.

A notification is one datagram of newline-separated `KEY=value` fields on the AF_UNIX
SOCK_DGRAM socket named by $NOTIFY_SOCKET (a path, or an abstract name written with a
leading '@'). Without $NOTIFY_SOCKET every call is a no-op, so the daemon runs the same from
a terminal. The watchdog (systemd.service(5) WatchdogSec=) is on when $WATCHDOG_USEC is set
and $WATCHDOG_PID is unset or this process's id; the service must send WATCHDOG=1 at least
once per interval, and pings at half of it, as sd_watchdog_enabled(3) advises.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


def watchdog_interval_s(env: Mapping[str, str], pid: int) -> float | None:
    """The watchdog interval systemd gave this process, or None when it gave none."""
    usec = env.get("WATCHDOG_USEC", "")
    owner = env.get("WATCHDOG_PID", "")
    if not usec.isdigit() or int(usec) == 0:
        return None
    if owner and (not owner.isdigit() or int(owner) != pid):
        return None
    return int(usec) / 1e6


def socket_address(name: str) -> str | bytes:
    """$NOTIFY_SOCKET as a socket address: '@name' is the abstract name '\\0name'."""
    return b"\0" + name[1:].encode() if name.startswith("@") else name


class SdNotify:
    """Send READY=1, STATUS=, WATCHDOG=1 and STOPPING=1 to the service manager.

    Sending never raises: a manager that went away must not take the loop down with it.
    `failed` counts the datagrams that could not be sent.
    """

    def __init__(self, env: Mapping[str, str] | None = None, pid: int | None = None) -> None:
        env = os.environ if env is None else env
        name = env.get("NOTIFY_SOCKET", "")
        self.address = socket_address(name) if name else None
        self.watchdog_s = watchdog_interval_s(env, os.getpid() if pid is None else pid)
        self.failed = 0
        self._sock: socket.socket | None = None
        if self.address is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    @property
    def ping_interval_s(self) -> float | None:
        """How often to send WATCHDOG=1: half the watchdog interval."""
        return None if self.watchdog_s is None else self.watchdog_s / 2

    def send(self, *fields: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto("\n".join(fields).encode(), self.address)
            return True
        except OSError:
            self.failed += 1
            return False

    def ready(self, status: str) -> bool:
        return self.send("READY=1", f"STATUS={status}")

    def status(self, text: str) -> bool:
        return self.send(f"STATUS={text}")

    def watchdog(self, status: str | None = None) -> bool:
        return self.send("WATCHDOG=1", *(() if status is None else (f"STATUS={status}",)))

    def stopping(self, status: str = "stopping") -> bool:
        return self.send("STOPPING=1", f"STATUS={status}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

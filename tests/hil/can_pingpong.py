"""Two-process SocketCAN exchange on a real (v)CAN interface: the HIL runner's proof of life.

The main process starts an echo process and python-can's logger (``python -m can.logger``,
candump ``.log`` format) as separate processes, sends ``--frames`` ping frames one at a time,
waits for each pong, and measures the round trip. Then it stops the logger and replays its
file with ``can.LogReader``: every ping and pong must be in it, in order, with its payload.
Prints the figures and exits 0 only if every check holds.

    python tests/hil/can_pingpong.py [--channel vcan0] [--frames 200] [--log FILE]
"""

from __future__ import annotations

import argparse
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can

PING_ID = 0x123
PONG_ID = 0x321
READY = "echo ready"
START_TIMEOUT_S = 180.0  # a child's python-can import takes seconds under TCG emulation


def payload(seq: int) -> bytes:
    """8 bytes: the sequence number and a multiplicative hash of it, so corruption shows."""
    return seq.to_bytes(4, "big") + ((seq * 2654435761) & 0xFFFFFFFF).to_bytes(4, "big")


def open_bus(channel: str, rx_id: int) -> can.BusABC:
    filters = [{"can_id": rx_id, "can_mask": 0x7FF, "extended": False}]
    return can.Bus(interface="socketcan", channel=channel, can_filters=filters)


def echo(channel: str, frames: int, idle_s: float) -> int:
    """Answer each ping with a pong of the same payload; exit after ``frames`` or idle."""
    with open_bus(channel, PING_ID) as bus:
        print(READY, flush=True)
        answered = 0
        while answered < frames:
            msg = bus.recv(timeout=idle_s)
            if msg is None:
                break
            if msg.arbitration_id == PING_ID and not msg.is_extended_id:
                bus.send(can.Message(arbitration_id=PONG_ID, data=msg.data, is_extended_id=False))
                answered += 1
    print(f"echo: answered {answered}/{frames}", flush=True)
    return 0 if answered == frames else 1


def watch(proc: subprocess.Popen, name: str, needle: str) -> threading.Event:
    """Echo the child's output with a prefix; the event is set when ``needle`` shows.

    A thread drains the pipe to its end, so the child never blocks on a full pipe.
    """
    seen = threading.Event()

    def drain() -> None:
        for line in proc.stdout:
            print(f"[{name}] {line.rstrip()}", flush=True)
            if needle in line:
                seen.set()

    threading.Thread(target=drain, daemon=True).start()
    return seen


def wait_ready(proc: subprocess.Popen, seen: threading.Event, timeout_s: float) -> None:
    """Block until the child printed its ready line (it is then bound to the bus)."""
    deadline = time.monotonic() + timeout_s
    while not seen.wait(0.1):
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args[2:]} exited {proc.returncode} before it was ready")
        if time.monotonic() > deadline:
            raise RuntimeError(f"{proc.args[2:]} not ready within {timeout_s:g} s")


def wait_drained(proc: subprocess.Popen, timeout_s: float) -> None:
    """Block until the child sleeps (in its bus's select), i.e. its receive queue is empty.

    vcan delivers a frame to every bound socket in one softirq pass, so each pong we got
    is in the logger's queue too; SIGINT before the logger has read them would lose them.
    A process that has frames queued is runnable, never asleep in select.
    """
    stat = Path(f"/proc/{proc.pid}/stat")
    deadline, streak = time.monotonic() + timeout_s, 0
    while streak < 3:  # three samples in a row: not a passing instant
        state = stat.read_text().rsplit(")", 1)[1].split()[0]
        streak = streak + 1 if state == "S" else 0
        if time.monotonic() > deadline:
            raise RuntimeError(f"{proc.args[2:]} still busy after {timeout_s:g} s")
        time.sleep(0.02)


def ping(channel: str, frames: int, reply_timeout_s: float) -> tuple[list[float], list[int]]:
    """Send pings one at a time; returns round trips (s) and the sequence numbers lost."""
    rtts, lost = [], []
    with open_bus(channel, PONG_ID) as bus:
        for seq in range(frames):
            sent = time.perf_counter()
            bus.send(can.Message(arbitration_id=PING_ID, data=payload(seq), is_extended_id=False))
            # A late pong of an earlier ping is skipped, so one loss does not shift the rest.
            while (left := sent + reply_timeout_s - time.perf_counter()) > 0:
                reply = bus.recv(timeout=left)
                if reply is not None and bytes(reply.data) == payload(seq):
                    rtts.append(time.perf_counter() - sent)
                    break
            else:
                lost.append(seq)
    return rtts, lost


def check_log(path: Path, frames: int) -> list[str]:
    """Replay the candump log; the problems found (empty when every frame is there, in order)."""
    pings, pongs = [], []
    for msg in can.LogReader(path):
        if msg.arbitration_id == PING_ID:
            pings.append(bytes(msg.data))
        elif msg.arbitration_id == PONG_ID:
            pongs.append(bytes(msg.data))
    expected = [payload(seq) for seq in range(frames)]
    problems = []
    for name, got in (("ping", pings), ("pong", pongs)):
        if got != expected:
            problems.append(f"log has {len(got)} {name} frames, not the {frames} sent in order")
    print(f"log: {path} replayed: {len(pings)} ping + {len(pongs)} pong frames")
    return problems


def spawn(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-u", *args], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True
    )


def main_role(channel: str, frames: int, log: Path, reply_timeout_s: float) -> int:
    here = str(Path(__file__).resolve())
    echoer = spawn([here, "--echo", "--channel", channel, "--frames", str(frames)])
    logger = spawn(["-m", "can.logger", "-i", "socketcan", "-c", channel, "-f", str(log)])
    echo_seen, logger_seen = watch(echoer, "echo", READY), watch(logger, "logger", "Can Logger")
    try:
        wait_ready(echoer, echo_seen, START_TIMEOUT_S)
        wait_ready(logger, logger_seen, START_TIMEOUT_S)
        rtts, lost = ping(channel, frames, reply_timeout_s)
        echo_status = echoer.wait(timeout=START_TIMEOUT_S)
        wait_drained(logger, START_TIMEOUT_S)
        logger.send_signal(signal.SIGINT)  # the logger flushes and closes its file on Ctrl-C
        logger.wait(timeout=START_TIMEOUT_S)
    finally:
        for proc in (echoer, logger):
            if proc.poll() is None:
                proc.kill()
    problems = [f"{len(lost)} pings unanswered, first {lost[:5]}"] if lost else []
    if echo_status != 0:
        problems.append(f"echo process exited {echo_status}")
    if rtts:
        ms = sorted(r * 1e3 for r in rtts)
        print(
            f"pingpong: {len(rtts)}/{frames} replies on {channel}; round trip ms: "
            f"min {ms[0]:.3f} median {statistics.median(ms):.3f} "
            f"p95 {ms[int(0.95 * (len(ms) - 1))]:.3f} max {ms[-1]:.3f}"
        )
    problems += check_log(log, frames)
    for problem in problems:
        print(f"FAIL: {problem}")
    print("pingpong: OK" if not problems else "pingpong: FAILED")
    return 0 if not problems else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--channel", default="vcan0")
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--log", type=Path, help="candump log (default: a temporary file)")
    parser.add_argument("--reply-timeout", type=float, default=5.0, help="per ping, s")
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.echo:
        return echo(args.channel, args.frames, idle_s=START_TIMEOUT_S)
    if args.log is not None:
        return main_role(args.channel, args.frames, args.log, args.reply_timeout)
    with tempfile.TemporaryDirectory() as tmp:
        return main_role(args.channel, args.frames, Path(tmp) / "pingpong.log", args.reply_timeout)


if __name__ == "__main__":
    sys.exit(main())

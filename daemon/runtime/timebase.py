"""The clock a run keeps, and how it sleeps: CLOCK_MONOTONIC, or a declared time dilation.

A simulated vehicle on an emulated machine (the HIL VM: TCG runs the guest ~12 times slower
than the host, more when the host is busy) cannot step its world in real time. With a
dilation D, every process of the run (`crawlerd run` and `crawlerd sim`, both given
`--time-dilation D`) keeps world time t = CLOCK_MONOTONIC / D and sleeps D real seconds per
world second: loop rate, deadlines, heartbeats, sensor timeouts and the trajectory all run D
times slower together, and what the run reports is in world seconds. The processes agree on
t without talking to each other, because it is one function of the clock they share.

It is a simulation's tool: a real vehicle's drives and receivers keep real time (its drives
would quick-stop on a heartbeat D times too slow), so `crawlerd run` and `crawlerd sim` refuse
a dilation unless their bus is one a simulator serves (`declare`).
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

MAX_DILATION = 100.0


@dataclass(frozen=True)
class Timebase:
    """World seconds pass `dilation` times slower than real ones (1: real time)."""

    dilation: float = 1.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.dilation <= MAX_DILATION:
            raise ValueError(f"time dilation {self.dilation} is outside [1, {MAX_DILATION:g}]")

    @property
    def clock(self) -> Callable[[], float]:
        """World time in s: CLOCK_MONOTONIC itself at dilation 1 (no cost in the loop)."""
        if self.dilation == 1.0:
            return time.monotonic
        d = self.dilation
        return lambda: time.monotonic() / d

    @property
    def sleep(self) -> Callable[[float], None]:
        """Sleep for world seconds."""
        if self.dilation == 1.0:
            return time.sleep
        d = self.dilation
        return lambda s: time.sleep(s * d)

    def real_s(self, world_s: float) -> float:
        """Real seconds that `world_s` world seconds take."""
        return world_s * self.dilation

    def world_s(self, real_s: float) -> float:
        """World seconds that pass in `real_s` real seconds."""
        return real_s / self.dilation


REAL_TIME = Timebase()  # no dilation: world time is CLOCK_MONOTONIC


def simulated_bus(interface: str, channel: str) -> bool:
    """Buses only a simulated vehicle is on: python-can's in-process and UDP ones, and a
    SocketCAN virtual interface (vcan*)."""
    return interface in ("virtual", "udp_multicast") or (
        interface == "socketcan" and channel.startswith("vcan"))


def declare(world: Timebase, interface: str, channel: str, key: str,
            log: logging.Logger) -> None:
    """A process's check of its dilation against its CAN bus (the config's `key`): a
    ConfigError (exit 78) on a bus that may be a real vehicle's, else one warning line."""
    if world.dilation == 1.0:
        return
    # Imported here: the HIL script imports this module before its children start, in an
    # emulated guest where the config's pydantic costs seconds (tests/hil/hil_scenario.py).
    from daemon.config.yamlconf import ConfigError

    if not simulated_bus(interface, channel):
        raise ConfigError(f"--time-dilation {world.dilation:g}: {key} is {interface} {channel}, "
                          "not a simulator's bus (virtual, udp_multicast or a vcan): a real "
                          "drive keeps real time")
    log.warning("time dilation %g: the world runs %g times slower than real time",
                world.dilation, world.dilation)


def _dilation(text: str) -> Timebase:
    try:
        return Timebase(float(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_argument(parser: argparse.ArgumentParser) -> None:
    """`--time-dilation D`, the one definition `crawlerd run` and `crawlerd sim` share;
    parsed into `args.timebase`."""
    parser.add_argument(
        "--time-dilation", dest="timebase", type=_dilation, default=REAL_TIME, metavar="D",
        help=f"run the world D times slower than real time (1 to {MAX_DILATION:g}; default 1): "
             "for a simulated vehicle on an emulated machine, with the same D given to "
             "`crawlerd sim` and `crawlerd run`. Rates, deadlines and durations stay in "
             "world seconds (CAN bus: virtual, udp_multicast or a vcan only)")

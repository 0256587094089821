"""The demo's simulated vehicle in a process of its own, off the loop's interpreter.

In one process the vehicle's stepping (about 130 µs of interpreter time per simulated ms)
and the daemon's loop take turns at the GIL, and the loop's wake-ups wait for it: the
in-process demo ran at about ten times the machine's jitter floor (issue 16). Here the
vehicle is `crawlerd sim`'s run_sim (sim/commands/sim_process.py) in a child process, the
same one the HIL runs, and the daemon's loop has its interpreter to itself.

CAN between the two is python-can's `udp_multicast`, opened with hop_limit 0. A multicast
datagram with a time-to-live of 0 is not sent on any network, only looped back to this
host's members of the group (RFC 1112 §6.1; Linux ip_mc_output), so no frame leaves the
machine, without a private network namespace and without privileges. Linux hands a group's
datagrams to every socket bound to the port, whatever group it joined, so each run takes a
port of its own (the kernel's choice); a host on the LAN that sent to this group and port
would be heard, and its frames treated as untrusted, as every frame is. Every node of a
udp_multicast bus also hears its own frames; the daemon ignores frames that are not its
drives' (drivers/canopen/drives.py).

The child prints "ready" once the vehicle steps, writes its truth trace
(sim/hardware/truth_trace.py) and, after SIGTERM, a summary of what only it knows
(sim_process.vehicle_summary).

    python -m sim.commands.vehicle_process SECTION_JSON --can-port N --truth F --summary F
"""

from __future__ import annotations

import argparse
import json
import logging
import select
import signal
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import can

from daemon.config.schema import CanSection, CrawlerdConfig
from daemon.service.daemon import Daemon
from sim.commands.sim_config import SimSection
from sim.hardware.truth_trace import TruthRow, read_truth

log = logging.getLogger("crawlerd.demo")
GROUP = "239.74.163.2"  # python-can's UdpMulticastBus.DEFAULT_GROUP_IPv4
READY = "ready"
START_TIMEOUT_S = 120.0  # a cold numba cache compiles the plant first (17 s of CPU)
STOP_TIMEOUT_S = 30.0
STATUS_PERIOD_S = 3600.0  # the child's status lines: its summary says it at the end


def free_udp_port() -> int:
    """A UDP port the kernel has no use for now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def host_bus_kwargs(port: int) -> dict[str, object]:
    """can.Bus arguments of this machine's udp_multicast bus at `port` (time-to-live 0:
    module doc)."""
    return {"interface": "udp_multicast", "channel": GROUP, "port": port, "hop_limit": 0}


def host_bus(port: int) -> can.BusABC:
    """A node on this machine's udp_multicast bus at `port`."""
    return can.Bus(**host_bus_kwargs(port))


@dataclass
class VehicleProcess:
    """The running child: stop() it, then read its truth and summary."""

    proc: subprocess.Popen
    truth_path: Path
    summary_path: Path

    def stop(self) -> int:
        """SIGTERM and wait; the child's exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def truth(self) -> list[TruthRow]:
        return read_truth(self.truth_path) if self.truth_path.exists() else []

    def figures(self) -> dict[str, float]:
        """The child's summary (sim_process.vehicle_summary), {} if it wrote none."""
        try:
            return json.loads(self.summary_path.read_text())
        except (OSError, ValueError):
            return {}

    def close_with(self, daemon: Daemon) -> None:
        """The vehicle stops (its truth and summary written), then the daemon closes."""
        status = self.stop()
        if status != 0:
            log.error("the simulated vehicle exited %d", status)
        daemon.close()


def section_for(config: CrawlerdConfig, scenario_path: Path, mavlink_port: int) -> SimSection:
    """The `sim:` section that presents the vehicle as the demo's in-process one does: the
    config's drives, the daemon's MAVLink port, the config's origin, just below the loop's
    priority."""
    d = config.drives
    lat, lon, alt = config.mavlink.origin() or (0.0, 0.0, 0.0)
    return SimSection(
        scenario=scenario_path, can=CanSection(interface="udp_multicast", channel=GROUP),
        left_node_id=d.left_node_id, right_node_id=d.right_node_id,
        invert_left=d.invert_left, invert_right=d.invert_right,
        mavlink_connection=f"udpout:127.0.0.1:{mavlink_port}",
        origin_lat_deg=lat, origin_lon_deg=lon, origin_alt_m=alt,
        realtime_priority=max(0, config.loop.realtime_priority - 1),
        status_period_s=STATUS_PERIOD_S)


def start_vehicle_process(section: SimSection, can_port: int, folder: Path) -> VehicleProcess:
    """Start the child and wait until its vehicle steps; RuntimeError if it does not."""
    folder.mkdir(parents=True, exist_ok=True)
    truth, summary = folder / "truth.csv", folder / "vehicle-summary.json"
    summary.unlink(missing_ok=True)
    argv = [sys.executable, "-m", "sim.commands.vehicle_process", section.model_dump_json(),
            "--can-port", str(can_port), "--truth", str(truth), "--summary", str(summary)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    child = VehicleProcess(proc, truth, summary)
    ready, _, _ = select.select([proc.stdout], [], [], START_TIMEOUT_S)
    if not ready or proc.stdout.readline().strip() != READY:
        status = child.stop()
        raise RuntimeError(f"the simulated vehicle did not start (exit {status}; its log "
                           f"is above)")
    return child


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("section", help="the sim: section as JSON")
    parser.add_argument("--can-port", type=int, required=True)
    parser.add_argument("--truth", type=Path, required=True)
    parser.add_argument("--summary", type=Path, required=True)
    args = parser.parse_args(argv)
    from daemon.service.logs import setup_logging
    from sim.commands.sim_process import run_sim  # after argparse: --help stays quick

    setup_logging()
    section = SimSection.model_validate_json(args.section)
    return run_sim(section, truth_path=args.truth, bus=host_bus(args.can_port),
                   ready=lambda: print(READY, flush=True), summary_path=args.summary)


if __name__ == "__main__":
    sys.exit(main())

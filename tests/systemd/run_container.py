"""The shipped crawlerd.service under a real systemd: `make systemd-test`.

Boots a throw-away systemd-nspawn container from this machine's own tree (recipe:
../shared/reference/systemd-test.md) with a private network (loopback only, so CAN runs on
python-can's udp_multicast), the unit as shipped at /etc/systemd/system/crawlerd.service and
this checkout bound at /opt/crawlerd, where the unit's ExecStart looks. tests/systemd/runner.sh
runs the scenario inside and leaves its results in the output folder; this side checks them.
Exit 0 when every check passed, 1 when one failed, 2 when the container could not be run.

One addition to the unit, only where the venv's Python lives under a home folder (pyenv in
/root): a drop-in with ProtectHome=tmpfs and BindReadOnlyPaths= of that Python, since
ProtectHome=yes hides it. On a vehicle the venv is made from /usr/bin/python3.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HERE = REPO / "tests" / "systemd"
UNITS = "/etc/systemd/system"
EXIT_FAILED, EXIT_UNRUNNABLE = 1, 2
CAP_SYS_RESOURCE = 24  # linux/capability.h


class ContainerUnavailable(RuntimeError):
    """systemd-nspawn (or root, or the venv) is missing here."""


@dataclass
class Outcome:
    returncode: int
    wall_s: float
    failures: list[str] = field(default_factory=list)
    figures: dict[str, float] = field(default_factory=dict)


def venv_python_prefix() -> Path:
    python = REPO / ".venv" / "bin" / "python"
    if not python.exists():
        raise ContainerUnavailable(f"{python} is missing: run make venv")
    out = subprocess.run([str(python), "-c", "import sys; print(sys.base_prefix)"],
                         capture_output=True, text=True, check=True)
    return Path(out.stdout.strip())


def require_nspawn() -> str:
    nspawn = shutil.which("systemd-nspawn")
    if nspawn is None:
        raise ContainerUnavailable("systemd-nspawn is not installed (apt-get install "
                                   "systemd-container; make systemd-setup does it)")
    if not Path("/usr/lib/systemd/systemd").exists():
        raise ContainerUnavailable("no systemd in /usr/lib/systemd to boot")
    if os.geteuid() != 0:
        raise ContainerUnavailable("systemd-nspawn needs root")
    return nspawn


#: Where the container sees this checkout. The checkout's own path may be under /tmp (a CI
#: clone), which the container's tmp.mount and the unit's PrivateTmp hide; so the test runs
#: everything from here, with python -m (the venv's scripts' shebangs name the real path).
MOUNT = "/opt/crawlerd"
PYTHON_M = f"{MOUNT}/.venv/bin/python -m daemon.cli"


def _template(name: str, dest: Path) -> Path:
    dest.write_text((HERE / name).read_text().replace("@REPO@", MOUNT)
                    .replace("@CRAWLERD@", PYTHON_M))
    return dest


#: The loop's rate where the container's loop runs at normal priority (no CAP_SYS_RESOURCE
#: here, see host_can_raise_rlimits): at 1 kHz, beside two busy processes on 2 cores, it
#: overran 239 of its first 1,764 periods and the supervisor stopped it (loop_overrun)
#: before the runner saw it tracking, a failure of the machine's load, not of systemd's
#: READY, watchdog, restart or stop, which this test is about. Its timing is make bench's.
NORMAL_PRIORITY_RATE_HZ = 200


def daemon_config(units: Path) -> Path:
    """tests/systemd/crawlerd.yaml, at NORMAL_PRIORITY_RATE_HZ where the loop cannot have
    SCHED_FIFO."""
    shipped = HERE / "crawlerd.yaml"
    if host_can_raise_rlimits():
        return shipped
    text = shipped.read_text()
    assert "\n  rate_hz: 1000 " in text and "\nsafety:" not in text
    text = text.replace("\n  rate_hz: 1000 ", f"\n  rate_hz: {NORMAL_PRIORITY_RATE_HZ} ")
    # the one default deadline under two periods at that rate (the schema refuses it)
    text += f"safety:\n  can_send_fail_s: {2 / NORMAL_PRIORITY_RATE_HZ}\n"
    dest = units / "crawlerd.yaml"
    dest.write_text(text)
    return dest


def nspawn_command(nspawn: str, out: Path, units: Path) -> list[str]:
    binds = [
        f"--bind={out}:/out",
        f"--bind-ro={REPO}:{MOUNT}",
        f"--bind-ro={REPO / 'systemd' / 'crawlerd.service'}:{UNITS}/crawlerd.service",
        f"--bind-ro={_template('crawlerd-sim.service', units / 'crawlerd-sim.service')}:"
        f"{UNITS}/crawlerd-sim.service",
        f"--bind-ro={_template('runner.service', units / 'runner.service')}:"
        f"{UNITS}/runner.service",
        f"--bind-ro={daemon_config(units)}:/etc/crawlerd/crawlerd.yaml",
        f"--bind-ro={REPO / 'config' / 'scenarios'}:/etc/crawlerd/scenarios",
        f"--bind-ro={REPO / 'systemd' / 'crawlerd.sysusers'}:/etc/sysusers.d/crawlerd.conf",
    ]
    prefix = venv_python_prefix()
    dropin_text = ("# test only: run from the checkout's mount (see MOUNT), sources first\n"
                   f"[Service]\nEnvironment=PYTHONPATH={MOUNT}\nExecStart=\n"
                   f"ExecStart={PYTHON_M} run --config /etc/crawlerd/crawlerd.yaml\n")
    if not prefix.is_relative_to("/usr"):
        binds.append(f"--bind-ro={prefix}")
    if prefix.is_relative_to("/root") or prefix.is_relative_to("/home"):
        # the venv's Python is under a home folder, which ProtectHome hides
        dropin_text += f"ProtectHome=tmpfs\nBindReadOnlyPaths={prefix}\n"
    dropin = units / "test-paths.conf"
    dropin.write_text(dropin_text)
    binds.append(f"--bind-ro={dropin}:{UNITS}/crawlerd.service.d/test-paths.conf")
    # nspawn drops CAP_SYS_RESOURCE, without which the container's systemd cannot raise the
    # unit's LimitRTPRIO/LimitMEMLOCK above its own (0 and 8 MB): the loop would be refused
    # SCHED_FIFO. A real PID 1 has it.
    return [nspawn, "--quiet", "--register=no", "--keep-unit", "-D", "/", "--volatile=yes",
            "--private-network", "--capability=CAP_SYS_RESOURCE", *binds, "--boot",
            "systemd.unit=runner.service", "systemd.firstboot=off"]


def read_marks(out: Path) -> dict[str, float]:
    path = out / "marks"
    if not path.exists():
        return {}
    return {k: float(v) for k, v in (line.split() for line in path.read_text().splitlines())}


def read_props(path: Path) -> dict[str, str]:
    if not path.exists():
        return {}
    return dict(line.split("=", 1) for line in path.read_text().splitlines() if "=" in line)


def first_activation(out: Path) -> tuple[list[dict[str, str]], dict[str, str] | None]:
    """The unit's properties in each timeline sample before the first `active`, and in
    that first active one."""
    before: list[dict[str, str]] = []
    path = out / "timeline"
    for line in path.read_text().splitlines() if path.exists() else []:
        sample = dict(kv.split("=", 1) for kv in line.split(" ", 1)[1].split("\t"))
        if sample.get("ActiveState") == "active":
            return before, sample
        before.append(sample)
    return before, None


def host_can_raise_rlimits() -> bool:
    """Whether this host has CAP_SYS_RESOURCE to give the container's systemd, which needs
    it to apply the unit's LimitRTPRIO= (some sandboxes drop it: then the loop runs at
    normal priority in the container, and the test says so instead of failing)."""
    status = Path("/proc/self/status").read_text()
    bounding = next(int(line.split()[1], 16) for line in status.splitlines()
                    if line.startswith("CapBnd:"))
    return bool(bounding >> CAP_SYS_RESOURCE & 1)


def journal_lines(journal: str, needle: str) -> str:
    """The journal's lines holding `needle`, the last 12, to say why a check failed."""
    return "\n".join([line for line in journal.splitlines() if needle in line][-12:])


def check(out: Path, launched_s: float) -> tuple[list[str], dict[str, float]]:
    failures: list[str] = []
    marks = read_marks(out)
    for mark in ("runner_started", "crawlerd_active", "restarted", "active_again", "stopped",
                 "done"):
        if mark not in marks:
            failures.append(f"runner never reached {mark!r}")
    before, active = first_activation(out)
    if not any(s["ActiveState"] == "activating" and s["MainPID"] != "0" and s["StatusText"]
               for s in before):
        failures.append("crawlerd was never seen running-but-activating (before READY=1) "
                        f"before it became active: {before[-3:]}")
    if active is None or not active["StatusText"].startswith("tracking"):
        failures.append(f"first active state without READY's STATUS=tracking: {active}")
    journal = (out / "journal").read_text() if (out / "journal").exists() else ""
    for line in ("Watchdog timeout", "Failed with result 'watchdog'", "Scheduled restart job",
                 "test hook (SIGUSR1)", "sensors live"):
        if line not in journal:
            failures.append(f"journal -u crawlerd lacks {line!r}")
    if host_can_raise_rlimits() and ("at SCHED_FIFO" not in journal
                                     or "SCHED_FIFO 50 refused" in journal):
        failures.append("the unit did not let the loop thread take SCHED_FIFO 50: "
                        + (journal_lines(journal, "SCHED_FIFO") or "no line about it"))
    if journal.count("stopped: ") < 1 or "SIGTERM received" not in journal:
        failures.append("no controlled stop (SIGTERM received ... stopped:) in the journal")
    after = read_props(out / "after_stop")
    want = {"Result": "success", "ExecMainStatus": "0", "ActiveState": "inactive"}
    got = {k: after.get(k) for k in want}
    if got != want:
        failures.append(f"after systemctl stop: {got}, expected {want}; the supervisor's "
                        f"transitions:\n{journal_lines(journal, 'crawlerd.supervisor')}")
    if int(after.get("NRestarts", "0")) < 1:
        failures.append("the watchdog did not restart the service (NRestarts 0)")
    telemetry = (out / "telemetry_files").read_text() if (out / "telemetry_files").exists() \
        else ""
    if not {"telemetry.csv", "telemetry.1.csv"} <= set(telemetry.split()):
        failures.append("no telemetry of both runs (before and after the watchdog restart) in "
                        f"the unit's LogsDirectory /var/log/crawlerd: {telemetry!r}")
    first = read_props(out / "first_start")
    if first.get("NRestarts") != "0":
        failures.append(f"the first start was not the first attempt: {first}")
    figures: dict[str, float] = {}
    if "runner_started" in marks:
        figures["container_boot_s"] = marks["runner_started"] - launched_s
    enter, start = first.get("ActiveEnterTimestampMonotonic"), first.get(
        "ExecMainStartTimestampMonotonic")
    if enter and start and int(enter) and int(start):
        figures["ready_after_exec_s"] = (int(enter) - int(start)) / 1e6
    if {"stall", "restarted"} <= marks.keys():
        figures["stall_to_restart_s"] = marks["restarted"] - marks["stall"]
    if {"stall", "active_again"} <= marks.keys():
        figures["stall_to_active_again_s"] = marks["active_again"] - marks["stall"]
    if {"stop", "stopped"} <= marks.keys():
        figures["stop_s"] = marks["stopped"] - marks["stop"]
    return failures, {k: round(v, 3) for k, v in figures.items()}


def run(out: Path, timeout_s: float = 120.0) -> Outcome:
    """Boot the container, run the scenario, check what it left in `out`."""
    nspawn = require_nspawn()
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.iterdir():
        if stale.is_file():
            stale.unlink()
    with tempfile.TemporaryDirectory(prefix="crawlerd-units-") as units:
        cmd = nspawn_command(nspawn, out, Path(units))
        launched = time.time()
        with (out / "console.log").open("w") as console:
            try:
                proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=console,
                                      stderr=subprocess.STDOUT, timeout=timeout_s)
                code = proc.returncode
            except subprocess.TimeoutExpired:
                code = -1
        wall = time.time() - launched
    outcome = Outcome(code, wall)
    outcome.failures, outcome.figures = check(out, launched)
    if code != 0:
        outcome.failures.insert(0, f"systemd-nspawn exited {code} after {wall:.1f} s "
                                   f"(timeout {timeout_s} s); see {out / 'console.log'}")
    outcome.figures["container_wall_s"] = round(wall, 3)
    return outcome


def report(outcome: Outcome, out: Path) -> str:
    lines = [f"systemd-test: {'PASS' if not outcome.failures else 'FAIL'} (results in {out})"]
    lines += [f"  {k}: {v}" for k, v in outcome.figures.items()]
    if not host_can_raise_rlimits():
        lines.append("  note: this host has no CAP_SYS_RESOURCE, so the container's systemd "
                     "cannot apply LimitRTPRIO=: the loop ran at normal priority, at "
                     f"{NORMAL_PRIORITY_RATE_HZ} Hz")
    lines += [f"  FAILED: {f}" for f in outcome.failures]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "systemd-test")
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args(argv)
    try:
        outcome = run(args.out.resolve(), args.timeout)
    except ContainerUnavailable as exc:
        print(f"systemd-test: cannot run: {exc}", file=sys.stderr)
        return EXIT_UNRUNNABLE
    print(report(outcome, args.out))
    return EXIT_FAILED if outcome.failures else 0


if __name__ == "__main__":
    sys.exit(main())

"""Run a command where SocketCAN ``vcan0`` exists: on the host if it has vcan, else in a VM.

The CI kernel has no CAN (``AF_CAN`` fails), so the VM path boots the stock Debian kernel
that ``tests/hil/setup_vm.sh`` put in ``.hil-cache/`` with virtme-ng (``vng``, TCG: a KVM
guest does not boot on these hosts). vng shows the guest the host's filesystem read-only, so
the repo and its ``.venv`` run there as they are; only ``outdir`` (``--rwdir``) is writable.
vng's exit status and console are not the script's, so a generated guest script writes
everything the host needs into ``outdir``:

    booted      guest uptime (s) when the script started; its appearance ends the boot wait
    guest.log   the script's own log: kernel, vcan0 set-up, timings
    stdout.log  CMD's standard output        stderr.log  CMD's standard error
    status      CMD's exit status (or one of the STATUS_* codes below)
    vng.log     vng's output and the kernel console (read when the boot stalls)

CLI: ``run_in_vm.py --outdir DIR [--timeout S] [--boot-timeout S] [--mode auto|host|vm]
[--memory 1G] [--cpus 2] [--env K=V]... [--no-pyimages] -- CMD...``; prints the logs and
exits with CMD's status. Python in the guest imports from disk images of the stdlib and the
venv (tests/hil/pyimage.py), built or refreshed before the boot when the venv changed.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

if not __package__:  # run as a script: make the `tests.hil` package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.hil import pyimage

REPO = pyimage.REPO
KERNEL_GLOB = ".hil-cache/kernel/boot/vmlinuz-*"
RESULT_FILES = ("booted", "guest.log", "stdout.log", "stderr.log", "status", "vng.log")

STATUS_TIMEOUT = 124  # as coreutils timeout(1): CMD ran past its time limit
STATUS_BOOT_STALLED = 97  # the VM did not start the guest script within boot_timeout_s
STATUS_VCAN_FAILED = 98  # modprobe vcan / ip link add vcan0 failed in the guest
STATUS_NO_STATUS = 99  # the VM ended without a status (kernel panic, OOM, vng error)

SHUTDOWN_GRACE_S = 60.0  # after CMD's own limit: guest poweroff plus vng teardown
POLL_S = 0.2


@dataclass(frozen=True)
class VmConfig:
    boot_timeout_s: float
    memory: str
    cpus: int
    pyimages: bool


class HilSetupError(RuntimeError):
    """The runner's prerequisites (kernel in .hil-cache, vng) are missing."""


@dataclass(frozen=True)
class RunResult:
    """What one run produced; the logs themselves are in ``outdir`` (see module doc)."""

    status: int
    mode: str  # "host" or "vm"
    outdir: Path
    boot_s: float | None  # wall time from vng start to the guest script (VM only)
    total_s: float


def run(
    cmd: Sequence[str],
    outdir: Path,
    *,
    timeout_s: float = 600.0,
    boot_timeout_s: float = 180.0,
    mode: str = "auto",
    memory: str = "1G",
    cpus: int = 2,
    cwd: Path | None = None,
    env: Mapping[str, str] | None = None,
    pyimages: bool = True,
) -> RunResult:
    """Run ``cmd`` with ``vcan0`` up; ``mode`` "auto" uses the host when it has vcan.

    ``pyimages``: in the VM, import Python from ext4 images of the stdlib and site-packages
    (tests/hil/pyimage.py) instead of the 9p root: 2-4x faster imports under emulation.
    """
    if not cmd:
        raise ValueError("no command given")
    if mode not in ("auto", "host", "vm"):
        raise ValueError(f"mode must be auto, host or vm, not {mode!r}")
    outdir = Path(outdir).resolve()
    outdir.mkdir(parents=True, exist_ok=True)
    for name in RESULT_FILES:
        (outdir / name).unlink(missing_ok=True)
    cwd = Path(cwd or os.getcwd()).resolve()
    if mode == "host" or (mode == "auto" and host_has_vcan()):
        return _run_on_host(cmd, outdir, timeout_s, cwd, env or {})
    vm = VmConfig(boot_timeout_s, memory, cpus, pyimages)
    return _run_in_vm(cmd, outdir, timeout_s, vm, cwd, env or {})


def host_has_vcan() -> bool:
    """True when the host has (or can create) vcan0 and it is up: then no VM is needed."""
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    if shutil.which("ip") is None:
        return False
    if subprocess.run(["ip", "link", "show", "vcan0"], **quiet).returncode != 0:
        if shutil.which("modprobe"):
            subprocess.run(["modprobe", "vcan"], **quiet)
        add = ["ip", "link", "add", "dev", "vcan0", "type", "vcan"]
        if subprocess.run(add, **quiet).returncode != 0:
            return False
    return subprocess.run(["ip", "link", "set", "vcan0", "up"], **quiet).returncode == 0


def _run_on_host(
    cmd: Sequence[str], outdir: Path, timeout_s: float, cwd: Path, env: Mapping[str, str]
) -> RunResult:
    start = time.monotonic()
    with (outdir / "stdout.log").open("wb") as out, (outdir / "stderr.log").open("wb") as err:
        proc = subprocess.Popen(
            list(cmd), stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=cwd,
            env={**os.environ, **env}, start_new_session=True,
        )
        try:
            status = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            status = STATUS_TIMEOUT
        finally:
            _kill_group(proc)
    total = time.monotonic() - start
    (outdir / "guest.log").write_text(f"hil: ran on the host, without a VM, in {total:.1f} s\n")
    (outdir / "status").write_text(f"{status}\n")
    return RunResult(status, "host", outdir, None, total)


def find_kernel() -> Path:
    """The vmlinuz that setup_vm.sh extracted; raises with the fix when there is none."""
    found = sorted(REPO.glob(KERNEL_GLOB))
    if not found:
        raise HilSetupError(f"no kernel at {REPO / KERNEL_GLOB}: run `make hil-setup`")
    return found[-1]


def find_vng() -> Path:
    """vng from this interpreter's venv (it runs ``virtme-run`` from the same bin dir)."""
    beside = Path(sys.executable).parent / "vng"
    found = beside if beside.exists() else shutil.which("vng")
    if found is None:
        raise HilSetupError("vng (virtme-ng) not found: run `make venv` (a dev extra)")
    return Path(found)


def guest_script(
    cmd: Sequence[str],
    outdir: Path,
    timeout_s: float,
    cwd: Path,
    env: Mapping[str, str],
    mounts: str = "",
) -> str:
    """The POSIX sh script the guest runs: ``mounts``, vcan0 up, then CMD under timeout(1)."""
    out, quoted_cwd = shlex.quote(str(outdir)), shlex.quote(str(cwd))
    exports = "".join(f"export {k}={shlex.quote(v)}\n" for k, v in env.items())
    return f"""\
# Generated by tests/hil/run_in_vm.py: runs inside the VM as root.
out={out}
cut -d' ' -f1 /proc/uptime > "$out/booted"
exec > "$out/guest.log" 2>&1
up() {{ cut -d' ' -f1 /proc/uptime; }}
echo "hil-guest: kernel $(uname -r), script started at uptime $(up) s"
{exports}mkdir -p "$HOME"
{mounts}if ! {{ modprobe vcan && ip link add dev vcan0 type vcan && ip link set vcan0 up; }}; then
    echo "hil-guest: could not bring up vcan0"
    echo {STATUS_VCAN_FAILED} > "$out/status"
    exit 0
fi
echo "hil-guest: vcan0 up at uptime $(up) s; in {quoted_cwd} running:"
printf '  %s\\n' {shlex.quote(shlex.join(cmd))}
cd {quoted_cwd} || {{ echo {STATUS_NO_STATUS} > "$out/status"; exit 0; }}
timeout -k 5 {timeout_s:g} {shlex.join(cmd)} \\
    < /dev/null > "$out/stdout.log" 2> "$out/stderr.log"
status=$?
echo "hil-guest: command exited $status at uptime $(up) s"
echo $status > "$out/status.tmp" && mv "$out/status.tmp" "$out/status"
"""


#: The world's time dilation in the guest (hil_scenario.py reads it from DILATION_ENV;
#: daemon/runtime/timebase.py), unless the host's environment sets DILATION_ENV. TCG runs
#: the guest's Python 12-55 times slower than the host (the daemon's 50 Hz cycle: 11 ms of CPU
#: in the guest, ~0.2 ms on the host), and two busy loops on the host's 2 cores take more than
#: half of what the vCPUs get. On a quiet host the simulator lost 10 % of world time at 1 and
#: none at 4; beside two busy loops it lost 24 % at 4 (4.0 s of 17), so 8 keeps it with margin.
GUEST_TIME_DILATION = 8.0
DILATION_ENV = "HIL_TIME_DILATION"


def _guest_env(env: Mapping[str, str]) -> dict[str, str]:
    """The guest's environment: the host's PATH, a writable HOME, and the world's time
    dilation there (GUEST_TIME_DILATION).

    HOME must be writable because the host's is read-only in the guest: numba's user-wide
    cache (its fallback when a package dir is read-only) and matplotlib's config live there.
    PYTHONDONTWRITEBYTECODE spares futile .pyc writes on the read-only repo.
    """
    base = {
        "PATH": os.environ.get("PATH", "/usr/sbin:/usr/bin:/sbin:/bin"),
        "HOME": "/tmp/hil-home",
        "PYTHONDONTWRITEBYTECODE": "1",
        DILATION_ENV: os.environ.get(DILATION_ENV, f"{GUEST_TIME_DILATION:g}"),
    }
    return {**base, **env}


def _run_in_vm(
    cmd: Sequence[str],
    outdir: Path,
    timeout_s: float,
    vm: VmConfig,
    cwd: Path,
    env: Mapping[str, str],
) -> RunResult:
    kernel, vng = find_kernel(), find_vng()
    trees = pyimage.ensure() if vm.pyimages else []
    script = outdir / "guest.sh"
    mounts = pyimage.guest_mounts(trees) if trees else ""
    script.write_text(guest_script(cmd, outdir, timeout_s, cwd, _guest_env(env), mounts))
    vng_cmd = [
        # --force-9p: else vng waits ~3 s for a virtiofsd that fails here, then uses 9p.
        str(vng), "--run", str(kernel), "--disable-kvm", "--force-9p", "--memory", vm.memory,
        "--cpus", str(vm.cpus), "--rwdir", str(outdir), "--verbose",
        "--exec", f"sh {shlex.quote(str(script))}",
    ]
    if trees:  # vng hands these to virtme-run through a shell: quote them
        vng_cmd.append(f"--qemu-opts={shlex.join(pyimage.qemu_drives(trees))}")
    vng_env = {**os.environ, "PATH": f"{vng.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    start = time.monotonic()
    with (outdir / "vng.log").open("wb") as log:
        proc = subprocess.Popen(
            vng_cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            cwd=cwd, env=vng_env, start_new_session=True,
        )
        try:
            boot_s, status = _wait_vm(proc, outdir, start, vm.boot_timeout_s, timeout_s)
        finally:
            _kill_group(proc)
    if status is None:
        status = _read_status(outdir)
    return RunResult(status, "vm", outdir, boot_s, time.monotonic() - start)


def _wait_vm(
    proc: subprocess.Popen, outdir: Path, start: float, boot_timeout_s: float, timeout_s: float
) -> tuple[float | None, int | None]:
    """Wait for vng; returns (boot time, a runner status if it had to kill the VM)."""
    boot_s = None
    deadline = start + boot_timeout_s + timeout_s + SHUTDOWN_GRACE_S
    while proc.poll() is None:
        now = time.monotonic()
        if boot_s is None and (outdir / "booted").exists():
            boot_s = now - start
        if boot_s is None and now - start > boot_timeout_s:
            return None, STATUS_BOOT_STALLED
        if now > deadline:
            return boot_s, STATUS_TIMEOUT
        time.sleep(POLL_S)
    if boot_s is None and (outdir / "booted").exists():
        boot_s = time.monotonic() - start
    return boot_s, None


def _read_status(outdir: Path) -> int:
    try:
        return int((outdir / "status").read_text().strip())
    except (FileNotFoundError, ValueError):
        return STATUS_NO_STATUS


def _kill_group(proc: subprocess.Popen) -> None:
    """End the process group we started (vng and its qemu), TERM first, then KILL."""
    if proc.poll() is not None:
        return
    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def explain(result: RunResult, timeout_s: float, boot_timeout_s: float) -> str:
    """A human summary line, with the cause for the runner's own status codes."""
    where = f"vm, boot {result.boot_s:.1f} s" if result.boot_s is not None else result.mode
    causes = {
        STATUS_BOOT_STALLED: f"VM boot stalled: no guest script after {boot_timeout_s:g} s "
        "(kernel console in vng.log)",
        STATUS_VCAN_FAILED: "vcan0 could not be brought up in the guest (see guest.log)",
        STATUS_NO_STATUS: "the VM ended without writing a status (panic/OOM? see vng.log)",
        STATUS_TIMEOUT: f"command ran past its {timeout_s:g} s limit",
    }
    cause = causes.get(result.status, "")
    line = f"hil: exit {result.status} ({where}, total {result.total_s:.1f} s)"
    return f"{line}: {cause}" if cause else line


def report(result: RunResult, tail_lines: int = 40) -> str:
    """The logs a person reads after a run: guest log, CMD's output, console on failure."""
    parts = []
    for name in ("guest.log", "stdout.log", "stderr.log"):
        path = result.outdir / name
        if path.exists() and path.stat().st_size:
            parts.append(f"----- {name} -----\n{path.read_text(errors='replace').rstrip()}")
    if result.status in (STATUS_BOOT_STALLED, STATUS_NO_STATUS, STATUS_TIMEOUT):
        console = result.outdir / "vng.log"
        if console.exists():
            lines = console.read_text(errors="replace").splitlines()[-tail_lines:]
            parts.append(f"----- vng.log (last {tail_lines} lines) -----\n" + "\n".join(lines))
    return "\n".join(parts)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--outdir", type=Path, required=True)
    parser.add_argument("--timeout", type=float, default=600.0, help="CMD limit, s")
    parser.add_argument("--boot-timeout", type=float, default=180.0, help="boot limit, s")
    parser.add_argument("--mode", choices=("auto", "host", "vm"), default="auto")
    parser.add_argument("--memory", default="1G")
    parser.add_argument("--cpus", type=int, default=2)
    parser.add_argument("--env", action="append", default=[], metavar="K=V")
    parser.add_argument("--no-pyimages", action="store_true", help="import over 9p (slow)")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD...")
    args = parser.parse_args(argv)
    if args.cmd[:1] == ["--"]:
        args.cmd = args.cmd[1:]
    if not args.cmd:
        parser.error("give the command after --")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    env = dict(kv.split("=", 1) for kv in args.env)
    try:
        result = run(
            args.cmd, args.outdir, timeout_s=args.timeout, boot_timeout_s=args.boot_timeout,
            mode=args.mode, memory=args.memory, cpus=args.cpus, env=env,
            pyimages=not args.no_pyimages,
        )
    except HilSetupError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    print(report(result))
    print(explain(result, args.timeout, args.boot_timeout))
    return result.status


if __name__ == "__main__":
    sys.exit(main())

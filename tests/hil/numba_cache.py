"""numba's cache for the HIL guest: built once in a VM, copied into each run's guest.

The plant's kernels (sim/terramechanics.py, ``@njit(cache=True)``) compile in ~100 s under
TCG emulation and load from a cache in ~5 s. numba's cache is only good for the CPU it was
built for (the guest's emulated CPU is not the host's) and for the source file's mtime and
size, so ``tests/hil/setup_vm.sh --with-numba-cache`` (``make hil``) builds it in a guest,
into ``.hil-cache/numba/cache``, under a stamp of what it depends on; it is rebuilt when the
stamp changes. The guest sees the repo
read-only and numba only uses a writable cache folder, so a run copies the cache to its
/tmp and points NUMBA_CACHE_DIR there (``seed``).

    python tests/hil/numba_cache.py --stamp       # the key of a cache built now
    python tests/hil/numba_cache.py --build DIR   # compile the plant into DIR (in the guest)
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CACHE = REPO / ".hil-cache" / "numba" / "cache"
KERNELS = REPO / "sim" / "terramechanics.py"


def stamp() -> str:
    """What a guest-built cache depends on: numba, the kernel source as numba checks it
    (mtime and size), the emulator, and the guest kernel."""
    import numba

    st = KERNELS.stat()
    qemu = shutil.which("qemu-system-x86_64")
    version = subprocess.run([qemu, "--version"], capture_output=True, text=True).stdout \
        if qemu else "no qemu"
    kernels = sorted(p.name for p in (REPO / ".hil-cache" / "kernel" / "boot").glob("vmlinuz-*"))
    return (f"numba {numba.__version__}; {KERNELS.name} {st.st_mtime_ns} {st.st_size}; "
            f"{version.splitlines()[0] if version else 'qemu ?'}; {' '.join(kernels)}")


def build(cache_dir: Path) -> float:
    """Compile the plant's kernels into cache_dir (NUMBA_CACHE_DIR must name it already:
    numba reads it at import); returns the seconds it took."""
    if Path(os.environ.get("NUMBA_CACHE_DIR", "")).resolve() != cache_dir.resolve():
        raise SystemExit(f"set NUMBA_CACHE_DIR={cache_dir} for the build")
    start = time.monotonic()
    from sim.hardware import compile_plant
    from sim.scenario import load_scenario

    scenario = load_scenario(REPO / "config" / "hil-scenario.yaml")
    compile_plant(scenario.vehicle, scenario.soil)
    return time.monotonic() - start


def seed(env: dict[str, str], cache_dir: Path = CACHE) -> dict[str, str]:
    """`env` with NUMBA_CACHE_DIR at a writable copy of cache_dir (unchanged if it is absent
    or NUMBA_CACHE_DIR is set already)."""
    if "NUMBA_CACHE_DIR" in env or not cache_dir.is_dir():
        return env
    copy = Path(tempfile.mkdtemp(prefix="hil-numba-")) / "cache"
    shutil.copytree(cache_dir, copy)
    return {**env, "NUMBA_CACHE_DIR": str(copy)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--stamp", action="store_true", help="print the cache's key")
    group.add_argument("--build", type=Path, metavar="DIR", help="compile into DIR")
    args = parser.parse_args(argv)
    if args.stamp:
        print(stamp())
    else:
        print(f"numba cache: plant compiled into {args.build} in {build(args.build):.1f} s")
    return 0


if __name__ == "__main__":
    if not __package__:  # run as a script: the repo's packages import from the checkout
        sys.path.insert(0, str(REPO))
    sys.exit(main())

"""numba's cache for the HIL guest: built on the host for a generic CPU, loaded in the guest.

The plant's kernels (sim/plant/terramechanics.py, ``@njit(cache=True)``) compile in 100-170 s
under TCG emulation. numba keys its cache on the CPU it compiles for, and the guest's
emulated CPU is not the host's, but with ``NUMBA_CPU_NAME=generic`` on both sides the key is
the same: ``tests/hil/setup_vm.sh`` compiles the plant on the host in ~10 s into
``.hil-cache/numba/cache`` under a stamp of what it depends on (numba, and the kernel source
as numba checks it: mtime and size), and rebuilds it when the stamp changes. The guest sees
the repo read-only and numba only uses a writable cache folder, so a run copies the cache to
its /tmp and points NUMBA_CACHE_DIR there (``seed``), with the same NUMBA_CPU_NAME.

    python tests/hil/numba_cache.py --stamp       # the key of a cache built now
    python tests/hil/numba_cache.py --build DIR   # compile the plant into DIR
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CPU = {"NUMBA_CPU_NAME": "generic"}  # code, and so a cache key, that any x86-64 CPU runs
CACHE = REPO / ".hil-cache" / "numba" / "cache"
KERNELS = REPO / "sim" / "plant" / "terramechanics.py"


def stamp() -> str:
    """What the cache depends on: numba, its target CPU, and the kernel source as numba
    checks it (mtime and size)."""
    import numba

    st = KERNELS.stat()
    return (f"numba {numba.__version__}; cpu {CPU['NUMBA_CPU_NAME']}; "
            f"{KERNELS.name} {st.st_mtime_ns} {st.st_size}")


def build(cache_dir: Path) -> float:
    """Compile the plant's kernels into cache_dir (NUMBA_CACHE_DIR must name it and
    NUMBA_CPU_NAME be generic already: numba reads both at import); returns the seconds."""
    if Path(os.environ.get("NUMBA_CACHE_DIR", "")).resolve() != cache_dir.resolve():
        raise SystemExit(f"set NUMBA_CACHE_DIR={cache_dir} for the build")
    if os.environ.get("NUMBA_CPU_NAME") != CPU["NUMBA_CPU_NAME"]:
        raise SystemExit(f"set NUMBA_CPU_NAME={CPU['NUMBA_CPU_NAME']} for the build")
    start = time.monotonic()
    from sim.hardware.simulated import compile_plant
    from sim.scenario.files import load_scenario

    scenario = load_scenario(REPO / "config" / "hil-scenario.yaml")
    compile_plant(scenario.vehicle, scenario.soil)
    return time.monotonic() - start


def seed(env: dict[str, str], cache_dir: Path = CACHE) -> dict[str, str]:
    """`env` with NUMBA_CACHE_DIR at a writable copy of cache_dir and the cache's CPU
    (unchanged if it is absent or NUMBA_CACHE_DIR is set already)."""
    if "NUMBA_CACHE_DIR" in env or not cache_dir.is_dir():
        return env
    copy = Path(tempfile.mkdtemp(prefix="hil-numba-")) / "cache"
    shutil.copytree(cache_dir, copy)
    return {**env, **CPU, "NUMBA_CACHE_DIR": str(copy)}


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

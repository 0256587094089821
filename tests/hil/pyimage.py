"""Disk images of the Python trees the guest imports from, so imports skip the slow 9p root.

Under TCG each 9p request costs milliseconds (a stat of numpy's 1,505 files took 16-26 s in
the guest, 0.8 s from an ext4 image), and ``import numpy, scipy, can, canopen, pymavlink,
numba`` touches thousands of files. So the runner attaches read-only ext4 images of the
interpreter's stdlib and the venv's site-packages (``vng --disk``, virtio-blk) and the guest
mounts each over the very path it was made from; every path stays as on the host.

Subdirectories left out of an image (the base interpreter's own site-packages, the stdlib
tests) are bind-mounted back from the 9p root, so nothing is hidden from any interpreter.
An image is rebuilt when its tree's top-level listing (names, sizes, mtimes) changes, which
a pip install or upgrade always does. Built from the interpreter that runs the runner
(the repo's ``.venv/bin/python`` in ``make hil`` and pytest).

    python -m tests.hil.pyimage      # build or refresh the images (make hil-setup does)
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
IMAGE_DIR = REPO / ".hil-cache" / "py"
SLACK_BYTES = 64 << 20  # free room on top of the files, for ext4's own metadata


@dataclass(frozen=True)
class Tree:
    """A host directory to ship as an image, minus top-level entries bound back from 9p."""

    label: str  # ext4 label (<= 16 chars): the guest mounts by it
    path: Path
    left_out: tuple[str, ...] = ()

    @property
    def image(self) -> Path:
        return IMAGE_DIR / f"{self.label}.img"

    @property
    def manifest(self) -> Path:
        return IMAGE_DIR / f"{self.label}.json"


def trees() -> list[Tree]:
    """The stdlib (without its site-packages and tests) and, in a venv, its site-packages."""
    stdlib = Path(sysconfig.get_paths()["stdlib"]).resolve()
    found = [Tree("hil-stdlib", stdlib, ("site-packages", "test"))]
    purelib = Path(sysconfig.get_paths()["purelib"]).resolve()
    if sys.prefix != sys.base_prefix and not purelib.is_relative_to(stdlib):
        found.append(Tree("hil-site", purelib))
    return [t for t in found if t.path.is_dir()]


def listing(tree: Tree) -> dict[str, list[int]]:
    """Top-level names with (size, mtime_ns): what a pip install or upgrade changes."""
    out = {}
    for entry in os.scandir(tree.path):
        if entry.name not in tree.left_out:
            st = entry.stat(follow_symlinks=False)
            out[entry.name] = [st.st_size, st.st_mtime_ns]
    return out


def is_fresh(tree: Tree) -> bool:
    try:
        saved = json.loads(tree.manifest.read_text())
    except (FileNotFoundError, ValueError):
        return False
    return tree.image.exists() and saved == {"path": str(tree.path), "top": listing(tree)}


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:  # another filesystem, or links not allowed: copy instead
        shutil.copy2(src, dst)


def _size_of(root: Path) -> tuple[int, int]:
    """Bytes (rounded up to 4 KiB blocks) and entries below ``root``."""
    blocks = entries = 0
    for _dirpath, dirnames, filenames in os.walk(root):
        entries += len(dirnames) + len(filenames)
        for name in filenames:
            path = os.path.join(_dirpath, name)
            if not os.path.islink(path):
                blocks += (os.path.getsize(path) + 4095) // 4096
    return blocks * 4096, entries


def build(tree: Tree) -> None:
    """(Re)build ``tree``'s image: stage (hard links) without the left-out parts, mkfs -d."""
    IMAGE_DIR.mkdir(parents=True, exist_ok=True)
    stage = IMAGE_DIR / f"{tree.label}.stage"
    shutil.rmtree(stage, ignore_errors=True)
    top = listing(tree)
    if tree.left_out:
        shutil.copytree(
            tree.path, stage, symlinks=True, copy_function=_link_or_copy,
            ignore=lambda d, _names: tree.left_out if Path(d) == tree.path else (),
        )
        for name in tree.left_out:  # empty mount points for the bind-back
            if (tree.path / name).is_dir():
                (stage / name).mkdir()
        source = stage
    else:
        source = tree.path
    size, entries = _size_of(source)
    tmp = tree.image.with_suffix(".tmp")
    tmp.unlink(missing_ok=True)
    cmd = [
        "mkfs.ext4", "-q", "-F", "-L", tree.label, "-m", "0", "-O", "^has_journal",
        "-N", str(entries + entries // 4 + 1024), "-d", str(source), str(tmp),
        f"{(size * 5 // 4 + SLACK_BYTES) >> 10}k",
    ]
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
    except FileNotFoundError as exc:
        raise RuntimeError("mkfs.ext4 not found: install e2fsprogs (make hil-setup)") from exc
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"{shlex.join(cmd)} failed: {exc.stderr.strip()}") from exc
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    os.replace(tmp, tree.image)
    tree.manifest.write_text(json.dumps({"path": str(tree.path), "top": top}))


def ensure() -> list[Tree]:
    """Fresh images for every tree, rebuilding the stale ones; returns the trees."""
    found = trees()
    for tree in found:
        if not is_fresh(tree):
            start = time.monotonic()
            build(tree)
            print(f"hil: built {tree.image.name} of {tree.path} in "
                  f"{time.monotonic() - start:.1f} s", file=sys.stderr)
    return found


def qemu_drives(found: list[Tree]) -> list[str]:
    """qemu arguments attaching each image read-only (so concurrent VMs may share it)."""
    args = []
    for i, tree in enumerate(found):
        args += ["-drive", f"if=none,id=hilpy{i},file={tree.image},format=raw,readonly=on",
                 "-device", f"virtio-blk-pci,drive=hilpy{i}"]
    return args


def guest_mounts(found: list[Tree]) -> str:
    """sh for the guest: mount each image over its path, bind the left-out parts back.

    Any failure leaves that tree on the 9p root (slower, still correct) and says so.
    """
    lines = ["modprobe -a virtio_blk ext4 || echo 'hil-guest: no virtio_blk/ext4 module'"]
    for i, tree in enumerate(found):
        path, keep = shlex.quote(str(tree.path)), f"/run/hil-orig/{i}"
        back = " && ".join(
            f"mount --bind {keep}/{shlex.quote(n)} {path}/{shlex.quote(n)}"
            for n in tree.left_out if (tree.path / n).is_dir()
        )
        lines.append(
            f"mkdir -p {keep} && mount --bind {path} {keep} && "
            f"mount -o ro,noatime -L {tree.label} {path}"
            + (f" && {{ {back} || {{ umount {path}; false; }}; }}" if back else "")
            + f" && echo 'hil-guest: {tree.label} mounted over {tree.path}'"
            + f" || echo 'hil-guest: {tree.label} not mounted, {tree.path} stays on 9p'"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    for t in ensure():
        print(f"hil: {t.image} ({t.image.stat().st_blocks * 512 >> 20} MiB) for {t.path}")

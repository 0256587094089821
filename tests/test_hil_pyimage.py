"""The HIL guest's Python images: built from the tree, rebuilt when the tree changes.

A stale image would run old packages in the VM while the host runs new ones.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.hil import pyimage
from tests.unavailable import unavailable


@pytest.fixture(autouse=True)
def _e2fsprogs() -> None:
    if shutil.which("mkfs.ext4") is None or shutil.which("debugfs") is None:
        unavailable("needs e2fsprogs (make hil-setup installs it)")


def image_names(image: Path, directory: str = "/") -> set[str]:
    """Names in one directory of an ext4 image, read with debugfs (no mount needed)."""
    out = subprocess.run(
        ["debugfs", "-R", f"ls -p {directory}", str(image)],
        capture_output=True, text=True, check=True,
    ).stdout
    return {line.split("/")[5] for line in out.splitlines() if line.count("/") >= 6} - {".", ".."}


@pytest.fixture
def tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> pyimage.Tree:
    monkeypatch.setattr(pyimage, "IMAGE_DIR", tmp_path / "images")
    src = tmp_path / "lib"
    (src / "pkg").mkdir(parents=True)
    (src / "pkg" / "__init__.py").write_text("VERSION = 1\n")
    (src / "site-packages").mkdir()
    (src / "site-packages" / "big.py").write_text("# left out of the image\n")
    return pyimage.Tree("hil-test", src, ("site-packages",))


def test_image_holds_the_tree_without_left_out_parts(tree: pyimage.Tree) -> None:
    pyimage.build(tree)
    assert pyimage.is_fresh(tree)
    assert {"pkg", "site-packages"} <= image_names(tree.image)
    assert image_names(tree.image, "/pkg") == {"__init__.py"}
    assert image_names(tree.image, "/site-packages") == set()  # a mount point, bound back


def test_installing_a_package_makes_the_image_stale(tree: pyimage.Tree) -> None:
    pyimage.build(tree)
    (tree.path / "newpkg").mkdir()
    assert not pyimage.is_fresh(tree)
    pyimage.build(tree)
    assert pyimage.is_fresh(tree)
    assert "newpkg" in image_names(tree.image)

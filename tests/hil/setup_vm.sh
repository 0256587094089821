#!/usr/bin/env bash
# Provision what the HIL runner (tests/hil/run_in_vm.py) needs to boot a VM with SocketCAN:
#   1. host packages: qemu (TCG emulation), busybox-static (vng's initramfs), kmod (depmod),
#      iproute2 (the guest runs the host's `ip` to create vcan0), e2fsprogs (mkfs.ext4);
#   2. a stock Debian kernel, the versioned package behind `linux-image-amd64`, extracted
#      into the cache (it has the vcan, can and can-raw modules our CI kernel lacks);
#   3. a check that virtme-ng (`vng`, a dev extra in pyproject.toml) runs from the venv;
#   4. ext4 images of the venv's Python trees (tests/hil/pyimage.py): imports in the guest
#      read them instead of the 9p root, several times faster under emulation;
#   5. numba's cache of the plant's kernels, compiled on the host for a generic CPU
#      (tests/hil/numba_cache.py, ~10 s): compiling them in the guest takes 100-170 s.
# Idempotent: each step is skipped when its result is already there. Prints each step's time.
# Env: HIL_CACHE (default <repo>/.hil-cache), VENV (default <repo>/.venv).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
CACHE=${HIL_CACHE:-$ROOT/.hil-cache}
VENV=${VENV:-$ROOT/.venv}
PACKAGES=(qemu-system-x86 busybox-static kmod iproute2 e2fsprogs)
export DEBIAN_FRONTEND=noninteractive

die() { echo "hil-setup: ERROR: $*" >&2; exit 1; }
now() { echo "$EPOCHREALTIME"; }
took() { awk -v s="$1" -v a="$2" -v b="$(now)" 'BEGIN { printf "hil-setup: %-40s %6.1f s\n", s, b - a }'; }

APT_UPDATED=0
apt_update() {
    # Once per run: a fresh Debian image has no package lists, a kept one may have stale ones.
    [[ $APT_UPDATED == 1 ]] && return 0
    local t; t=$(now)
    apt-get update -q >/dev/null || die "apt-get update failed (no route to the Debian mirror?)"
    APT_UPDATED=1
    took "apt-get update" "$t"
}

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'; }

install_packages() {
    local t missing=() p
    t=$(now)
    for p in "${PACKAGES[@]}"; do installed "$p" || missing+=("$p"); done
    if ((${#missing[@]})); then
        [[ $(id -u) == 0 ]] || die "missing packages ${missing[*]}; run as root to install them"
        apt_update
        apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null \
            || die "apt-get install ${missing[*]} failed"
    fi
    command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 not found after install"
    took "packages (${#missing[@]} installed)" "$t"
}

kernel_package() {
    # `linux-image-amd64` is a metapackage; its Depends names the versioned image package.
    { apt-cache depends linux-image-amd64 2>/dev/null || true; } \
        | awk '/Depends: linux-image-[0-9]/ {print $2; exit}'
}

kernel_ready() {
    compgen -G "$CACHE/kernel/boot/vmlinuz-*" >/dev/null \
        && [[ -n $(find "$CACHE/kernel/lib/modules" -name 'vcan.ko*' -print -quit 2>/dev/null) ]]
}

fetch_kernel() {
    local t pkg deb
    t=$(now)
    if kernel_ready; then took "kernel (cached)" "$t"; return; fi
    pkg=$(kernel_package)
    if [[ -z $pkg ]]; then apt_update; pkg=$(kernel_package); fi
    [[ -n $pkg ]] || die "apt-cache depends linux-image-amd64 names no linux-image-<ver> package (apt sources missing?)"
    mkdir -p "$CACHE/download"
    rm -f "$CACHE"/download/*.deb
    # apt-get download writes into the current directory; stale lists give a 404: update, retry.
    if ! (cd "$CACHE/download" && apt-get download -q "$pkg" >/dev/null 2>&1); then
        apt_update
        (cd "$CACHE/download" && apt-get download -q "$pkg" >/dev/null) \
            || die "apt-get download $pkg failed"
    fi
    deb=$(compgen -G "$CACHE/download/*.deb" | head -n1) || die "no .deb after downloading $pkg"
    rm -rf "$CACHE/kernel.tmp"
    dpkg-deb -x "$deb" "$CACHE/kernel.tmp" || die "dpkg-deb -x $deb failed"
    rm -rf "$CACHE/kernel"
    mv "$CACHE/kernel.tmp" "$CACHE/kernel"
    rm -f "$deb"
    kernel_ready || die "$pkg has no boot/vmlinuz-* or no vcan module"
    echo "$pkg" >"$CACHE/kernel/PACKAGE"
    took "kernel ($pkg)" "$t"
}

check_vng() {
    local t; t=$(now)
    [[ -x $VENV/bin/vng ]] || die "$VENV/bin/vng missing: run 'make venv' (virtme-ng is a dev extra)"
    "$VENV/bin/vng" --version >/dev/null || die "$VENV/bin/vng --version failed"
    took "virtme-ng ($("$VENV/bin/vng" --version 2>&1 | tail -n1))" "$t"
}

python_images() {
    local t; t=$(now)
    (cd "$ROOT" && "$VENV/bin/python" -m tests.hil.pyimage) || die "building the python images failed"
    took "python images" "$t"
}

numba_cache() {
    local t dir=$CACHE/numba key; t=$(now)
    key=$(cd "$ROOT" && "$VENV/bin/python" tests/hil/numba_cache.py --stamp) \
        || die "tests/hil/numba_cache.py --stamp failed"
    if [[ -f $dir/stamp && $(cat "$dir/stamp") == "$key" ]]; then
        took "numba cache (cached)" "$t"; return
    fi
    rm -rf "$dir"; mkdir -p "$dir"
    (cd "$ROOT" && NUMBA_CPU_NAME=generic NUMBA_CACHE_DIR="$dir/cache" \
        "$VENV/bin/python" tests/hil/numba_cache.py --build "$dir/cache" >"$dir/build.log") \
        || die "building the numba cache failed (log in $dir/build.log)"
    echo "$key" >"$dir/stamp"
    took "numba cache ($(tail -n1 "$dir/build.log"))" "$t"
}

main() {
    local t; t=$(now)
    mkdir -p "$CACHE"
    install_packages
    fetch_kernel
    check_vng
    python_images
    numba_cache
    took "total" "$t"
}

main "$@"

#!/usr/bin/env bash
# The BeagleBone's install route (docs/hardware.md, "ARM"), run in a Debian 13 armhf root under qemu-user:
# debootstrap, Debian's packages, numba 0.61.2 with Debian's LLVM 19 patch, cpgbot and its pure-Python
# dependencies, the loop's kernels compiled ahead of time, then the doctor and the kernels' tests on armhf.
# Needs root and the package registries; about 45 minutes on two cores (emulated ARM is slow).
#
#     sudo bash benchmarks/armhf_route.sh [ROOT_DIR]     # default /var/tmp/cpgbot-armhf
set -euo pipefail

ROOT=${1:-/var/tmp/cpgbot-armhf}
PROJECT=$(cd "$(dirname "$0")/.." && pwd)
step() { printf '\n== %s (%s)\n' "$1" "$(date +%T)"; }
in_root() { chroot "$ROOT" env -u PIP_FIND_LINKS NUMBA_CPU_NAME=cortex-a8 DEBIAN_FRONTEND=noninteractive bash -c "$1"; }

step "host: debootstrap and qemu-user"
apt-get install -y -qq debootstrap qemu-user-static binfmt-support >/dev/null
mountpoint -q /proc/sys/fs/binfmt_misc || mount -t binfmt_misc binfmt_misc /proc/sys/fs/binfmt_misc
update-binfmts --enable qemu-arm

if [ ! -x "$ROOT/usr/bin/python3" ]; then
    step "a Debian 13 armhf root in $ROOT"
    debootstrap --arch=armhf --include=ca-certificates trixie "$ROOT" http://deb.debian.org/debian
fi
cp /etc/resolv.conf "$ROOT/etc/resolv.conf"
# The host's certificate bundle: a machine behind a TLS proxy trusts it there, and pip in the root must too.
cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
for fs in proc sys dev; do mountpoint -q "$ROOT/$fs" || mount --bind "/$fs" "$ROOT/$fs"; done
trap 'for fs in dev sys proc; do umount "$ROOT/$fs" 2>/dev/null || true; done' EXIT
echo "deb-src http://deb.debian.org/debian trixie main" >"$ROOT/etc/apt/sources.list.d/cpgbot-src.list"

step "2. Debian's packages"
in_root "apt-get update -qq && apt-get install -y -qq python3-venv python3-dev python3-setuptools build-essential \
    python3-llvmlite python3-numpy python3-scipy python3-pandas python3-sklearn python3-opencv python3-matplotlib \
    python3-zstandard >/dev/null"

step "cpgbot into /opt/cpgbot (git archive of HEAD)"
rm -rf "$ROOT/opt/cpgbot" && mkdir -p "$ROOT/opt/cpgbot"
git -C "$PROJECT" archive HEAD | tar -x -C "$ROOT/opt/cpgbot"

step "3. numba 0.61.2 with Debian's LLVM 19 patch"
in_root "set -e; python3 -m venv --system-site-packages /opt/cpgbot/.venv; mkdir -p /tmp/numba-src && cd /tmp/numba-src
    apt-get source --download-only numba >/dev/null 2>&1 || true
    tar -xJf numba_*.debian.tar.xz
    /opt/cpgbot/.venv/bin/pip download -q --no-deps --no-binary :all: numba==0.61.2 -d .
    rm -rf numba-0.61.2 && tar -xzf numba-0.61.2.tar.gz
    (cd numba-0.61.2 && patch -p1 --quiet <../debian/patches/llvm-19-pr10011.patch)
    /opt/cpgbot/.venv/bin/pip install -q --no-build-isolation ./numba-0.61.2"

step "4. cpgbot and its pure-Python dependencies"
in_root "cd /opt/cpgbot && .venv/bin/pip install -q --no-deps -e . && .venv/bin/pip install -q fastapi uvicorn pydantic \
    pydantic-settings typer rich httpx websockets viser tomli-w python-multipart fastapi-offline pytest"

step "5. the loop's kernels compiled ahead of time (refused when they differ from the JIT, as on armhf in 2026-12)"
in_root "cd /opt/cpgbot && time .venv/bin/python -m snn.aot" || echo "the build was refused: the loop will use the JIT"

step "on armhf: what the doctor says of the kernels, and the kernels' tests"
in_root "cd /opt/cpgbot && uname -m && .venv/bin/cpgbot doctor | grep -A1 \"the loop's kernels\"" || true
in_root "cd /opt/cpgbot && .venv/bin/python -m pytest -q -p no:cacheprovider tests/snn/test_aot.py"

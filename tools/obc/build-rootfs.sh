#!/usr/bin/env bash
# Build a Debian arm64 root file system that holds the on-board distribution of vleo-hil
# (the FSW and drivers with their base dependencies only, no simulator or ground extras).
#
#   tools/obc/build-rootfs.sh        (PY=python to build the wheel with, default python3)
#
# Debian's own tools do the work: mmdebstrap makes the arm64 Debian (bookworm), the
# aarch64 binaries run under qemu-user-static through binfmt_misc (the "F" flag, so the
# chroot needs no copy of the emulator), and pip inside the rootfs installs the wheel built
# from this checkout into a venv at /opt/vleo-hil (its base dependencies come as aarch64
# wheels the host's pip downloads from the package index).
#
# Cached under ${VLEO_HIL_CACHE:-~/.cache/vleo-hil}/obc, each stage keyed by a hash of its
# inputs: base-<h>.tar (Debian + python3; inputs: suite, mirror, package list), deps-<h>.tar
# (base + venv with the base dependencies of pyproject.toml) and rootfs-<h>/ (deps + the
# project's wheel, keyed by the wheel's contents). The last line printed is the rootfs path.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT_DIR=$PWD

SUITE=${OBC_SUITE:-bookworm}
MIRROR=${OBC_MIRROR:-http://deb.debian.org/debian}
PACKAGES=python3,python3-venv,ca-certificates
CACHE=${VLEO_HIL_CACHE:-$HOME/.cache/vleo-hil}/obc
PY=${PY:-python3}
mkdir -p "$CACHE"
# One build at a time per cache: two runs building or pruning the same stages at once would
# take each other's directories away.
exec 9>"$CACHE/.lock"
flock 9

log() { echo "obc-build: $*" >&2; }
die() { echo "obc-build: error: $*" >&2; exit 2; }

[ "$(id -u)" -eq 0 ] || die "needs root (mmdebstrap root mode, chroot)"

need_pkgs=()
command -v mmdebstrap >/dev/null || need_pkgs+=(mmdebstrap)
[ -x /usr/bin/qemu-aarch64-static ] || need_pkgs+=(qemu-user-static)
command -v update-binfmts >/dev/null || need_pkgs+=(binfmt-support)
if [ ${#need_pkgs[@]} -gt 0 ]; then
    log "installing Debian packages: ${need_pkgs[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >/dev/null
fi

# binfmt_misc: mount it if the kernel has it unmounted, then register qemu-aarch64.
if [ ! -e /proc/sys/fs/binfmt_misc/register ]; then
    mount -t binfmt_misc none /proc/sys/fs/binfmt_misc || die "cannot mount binfmt_misc"
fi
if [ ! -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ]; then
    update-binfmts --enable qemu-aarch64 >/dev/null 2>&1 || true
fi
[ -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ] || die "qemu-aarch64 is not registered in binfmt_misc"

# ---- stage 1: Debian arm64 + python3 ------------------------------------------------
base_key=$(printf '%s\n' "$SUITE" "$MIRROR" "$PACKAGES" "arm64" "v1" | sha256sum | cut -c1-16)
BASE=$CACHE/base-$base_key.tar
if [ ! -s "$BASE" ]; then
    log "stage 1: mmdebstrap $SUITE arm64 ($PACKAGES) -> $BASE"
    mmdebstrap --quiet --arch=arm64 --variant=minbase --include="$PACKAGES" \
        "$SUITE" "$BASE.tmp" "$MIRROR"
    mv "$BASE.tmp" "$BASE"
else
    log "stage 1: cached $BASE"
fi

# ---- stage 2: a venv with the base dependencies (the on-board install's, pyproject) ----
DEPS=$("$PY" -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))')
deps_key=$(printf '%s\n' "$base_key" "$DEPS" "deps-v1" | sha256sum | cut -c1-16)
DEPS_TAR=$CACHE/deps-$deps_key.tar

in_chroot() {  # in_chroot DIR CMD: run CMD under /bin/sh -ec in the arm64 rootfs DIR
    local dir=$1
    shift
    mount -t proc proc "$dir/proc"
    mount --bind /dev "$dir/dev"
    local rc=0
    # Only the package index: the host's pip configuration (local x86 wheel folders)
    # does not exist inside the rootfs.
    chroot "$dir" /usr/bin/env -i PATH=/usr/bin:/bin HOME=/root \
        PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_DEFAULT_TIMEOUT=180 /bin/sh -ec "$1" || rc=$?
    umount "$dir/dev" || true
    umount "$dir/proc" || true
    return $rc
}

if [ ! -s "$DEPS_TAR" ]; then
    log "stage 2: venv + base dependencies (aarch64 wheels) -> $DEPS_TAR"
    WORK=$CACHE/work-deps-$deps_key
    rm -rf "$WORK"
    mkdir -p "$WORK"
    tar -C "$WORK" -xf "$BASE"
    PYVER=$(chroot "$WORK" /usr/bin/python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')
    # The host's pip fetches the aarch64 wheels (native speed); pip inside the rootfs
    # installs them from that folder only, under emulation.
    mkdir -p "$WORK/tmp/wheels"
    printf '%s\n' "$DEPS" > "$WORK/tmp/requirements.txt"
    "$PY" -m pip download --quiet --only-binary=:all: --python-version "$PYVER" \
        --implementation cp --abi "cp${PYVER/./}" --abi abi3 --abi none \
        --platform manylinux_2_28_aarch64 --platform manylinux_2_17_aarch64 \
        --platform manylinux2014_aarch64 --platform linux_aarch64 --platform any \
        -d "$WORK/tmp/wheels" -r "$WORK/tmp/requirements.txt" >&2
    in_chroot "$WORK" "
        python3 -m venv /opt/vleo-hil
        /opt/vleo-hil/bin/pip install --quiet --no-index --find-links /tmp/wheels \
            -r /tmp/requirements.txt
        rm -rf /root/.cache/pip /tmp/requirements.txt /tmp/wheels"
    tar -C "$WORK" -cf "$DEPS_TAR.tmp" .
    mv "$DEPS_TAR.tmp" "$DEPS_TAR"
    rm -rf "$WORK"
else
    log "stage 2: cached $DEPS_TAR"
fi

# ---- stage 3: the project's wheel (no dependencies: stage 2 has them) ----------------
WHEEL_DIR=$(mktemp -d)
trap 'rm -rf "$WHEEL_DIR"' EXIT
log "building the wheel from $ROOT_DIR"
"$PY" -m pip wheel --quiet --no-deps --no-build-isolation -w "$WHEEL_DIR" "$ROOT_DIR" >&2
WHEEL=$(ls "$WHEEL_DIR"/vleo_hil-*.whl)
script_hash=$(sha256sum "$0" | cut -c1-64)
wheel_hash=$(cd "$WHEEL_DIR" && mkdir x && cd x && "$PY" -m zipfile -e "$WHEEL" . && \
    find . -type f ! -name RECORD -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -c1-64)
obc_key=$(printf '%s\n' "$deps_key" "$wheel_hash" "$script_hash" | sha256sum | cut -c1-16)
ROOTFS=$CACHE/rootfs-$obc_key

if [ ! -x "$ROOTFS/opt/vleo-hil/bin/vleo-hil" ]; then
    log "stage 3: $(basename "$WHEEL") -> $ROOTFS"
    rm -rf "$ROOTFS.tmp"
    mkdir -p "$ROOTFS.tmp"
    tar -C "$ROOTFS.tmp" -xf "$DEPS_TAR"
    cp "$WHEEL" "$ROOTFS.tmp/tmp/"
    in_chroot "$ROOTFS.tmp" "
        /opt/vleo-hil/bin/pip install --quiet --no-deps --no-index /tmp/$(basename "$WHEEL")
        /opt/vleo-hil/bin/vleo-hil fsw --help >/dev/null
        rm -f /tmp/*.whl"
    rm -rf "$ROOTFS"
    mv "$ROOTFS.tmp" "$ROOTFS"
else
    log "stage 3: cached $ROOTFS"
fi
# Keep the newest three project rootfs (each a few hundred MB), and any used in the last six
# hours: another checkout's run may be inside it now (the touch marks this one as used).
touch "$ROOTFS"
ls -1dt "$CACHE"/rootfs-* 2>/dev/null | grep -v '\.tmp$' | tail -n +4 | while read -r old; do
    if [ -n "$(find "$old" -maxdepth 0 -mmin +360)" ]; then rm -rf "$old"; fi
done
log "rootfs ready ($(chroot "$ROOTFS" /usr/bin/uname -m) under emulation)"
echo "$ROOTFS"

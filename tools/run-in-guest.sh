#!/usr/bin/env bash
# tools/run-in-guest.sh - run one command where SocketCAN exists: in a throwaway QEMU guest.
#
#   usage: tools/run-in-guest.sh [--] COMMAND [ARG...]
#
# Why: the socketcan tests (pytest -m socketcan) need a real AF_CAN socket on vcan0, and
# the CI host's kernel is built without SocketCAN (`ip link add vcan0 type vcan` fails).
# Debian's stock kernel has can/can_raw/vcan as modules, so we boot it under QEMU with the
# host's / as the guest's root (read-only 9p plus a RAM overlay): the guest runs the very
# checkout and .venv of the host, unchanged, and nothing is downloaded at run time.
#
# The command runs as root in the guest, in the host's current directory, with the host's
# exported environment and stdin = /dev/null. Its stdout/stderr are streamed back to this
# script's stdout/stderr, and its exit status becomes this script's exit status:
#   the command's own (128+N if signal N killed it); 124 on RIG_TIMEOUT;
#   125 when the guest itself failed (the tail of the guest console is printed).
#
# Settings (environment, all optional):
#   RIG_TIMEOUT   seconds before the guest is killed (exit 124); 0 = none (default 0)
#   RIG_RW        colon-separated host directories the guest may write to (writes reach the
#                 host); every other write in the guest lands in RAM and is thrown away
#   RIG_VCAN      vcan interfaces to create and bring up (default "vcan0")
#   RIG_VCAN_MTU  MTU for them: 72 = classic CAN + CAN FD (kernel default), 16 = classic only
#   RIG_MEM       guest RAM in MiB (default 1024)     RIG_SMP  vCPUs (default 2)
#   RIG_ACCEL     auto | kvm | tcg (auto: kvm only if /dev/kvm is usable and the CPU shows
#                 vmx/svm, else software emulation, about 30x slower than the host)
#   RIG_KERNEL    kernel image (default: newest /boot/vmlinuz-* whose modules have vcan)
#   RIG_CACHE     where the generated initramfs is kept between runs
#   RIG_KEEP      1: keep the per-run directory (console.log, job.sh) for debugging
#
# Needs on the host (Debian packages): qemu-system-x86, linux-image-amd64, busybox-static,
# kmod, cpio; and iproute2 (the guest runs the host's `ip`). .ci/run installs them.
#
# Output comes through files, not a tty: set PYTHONUNBUFFERED=1 for live output.
set -euo pipefail

die() { echo "run-in-guest: $*" >&2; exit 125; }
if [ $# -ge 1 ] && [ "$1" = "--" ]; then shift; fi
if [ $# -eq 0 ]; then sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; fi

TIMEOUT=${RIG_TIMEOUT:-0}
MEM=${RIG_MEM:-1024}
SMP=${RIG_SMP:-2}
VCAN=${RIG_VCAN:-vcan0}
VCAN_MTU=${RIG_VCAN_MTU:-}
QEMU=qemu-system-x86_64
PATH=$PATH:/usr/sbin:/sbin
command -v "$QEMU" >/dev/null || die "$QEMU not found (apt-get install qemu-system-x86)"
command -v modprobe >/dev/null || die "modprobe not found (apt-get install kmod)"
command -v cpio >/dev/null || die "cpio not found (apt-get install cpio)"
case $TIMEOUT in *[!0-9]*|'') die "RIG_TIMEOUT must be a whole number of seconds" ;; esac

# ---- kernel: the modules must match it exactly, so pick one whose /lib/modules has vcan.
if [ -n "${RIG_KERNEL:-}" ]; then
    KERNEL=$RIG_KERNEL
else
    KERNEL=
    for k in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V -r); do
        if modprobe -S "${k#/boot/vmlinuz-}" --show-depends vcan >/dev/null 2>&1; then
            KERNEL=$k; break
        fi
    done
    [ -n "$KERNEL" ] || die "no /boot/vmlinuz-* with the vcan module (apt-get install linux-image-amd64)"
fi
[ -r "$KERNEL" ] || die "cannot read kernel $KERNEL"
KVER=${KERNEL##*/vmlinuz-}
[ -d "/lib/modules/$KVER" ] || die "no /lib/modules/$KVER for $KERNEL"

# ---- acceleration: a /dev/kvm without vmx/svm (nested paravirtual KVM) cannot run a stock
# kernel, so it is not enough to test that the device exists.
ACCEL=${RIG_ACCEL:-auto}
if [ "$ACCEL" = auto ]; then
    ACCEL=tcg
    if [ -r /dev/kvm ] && [ -w /dev/kvm ] && grep -qwE 'vmx|svm' /proc/cpuinfo; then ACCEL=kvm; fi
fi
case $ACCEL in
    kvm) ACCEL_ARGS=(-accel kvm -cpu host) ;;
    tcg) ACCEL_ARGS=(-accel tcg,thread=multi -cpu max) ;;
    *) die "RIG_ACCEL must be auto, kvm or tcg" ;;
esac

# ---- the guest's /init (busybox sh). It loads the modules that mounting the root needs,
# builds the root (host / read-only over 9p, tmpfs overlay on top so tests may write
# anywhere), mounts the RIG_RW directories writable, brings up the vcan interfaces, runs
# the job in a chroot with its output on two virtio-serial ports, writes the exit status
# into the per-run directory and powers off.
read -r -d '' GUEST_INIT <<'INIT_EOF' || true
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
say() { echo "guest-init: $*" > /dev/console; }
fail() { say "FAILED: $*"; sync; poweroff -f; sleep 10; }
for m in $(cat /modules.order); do insmod "/lib/modules/$m" || say "insmod $m failed"; done
# modules asked for later (can_bcm, ...) come from the host's /lib/modules via the chroot
echo /bin/guest-modprobe > /proc/sys/kernel/modprobe
P9="trans=virtio,version=9p2000.L,msize=262144"
mkdir -p /run9 /lower /upper /newroot
mount -t 9p -o "$P9,cache=none" rigrun /run9 || fail "mount of the run directory"
. /run9/conf
mount -t 9p -o "$P9,ro,cache=loose" rigroot /lower || fail "mount of the host root"
mount -t tmpfs -o mode=0755 upper /upper
mkdir -p /upper/u /upper/w
mount -t overlay overlay -o lowerdir=/lower,upperdir=/upper/u,workdir=/upper/w /newroot \
    || fail "overlay"
R=/newroot
mount -t proc proc $R/proc
mount -t sysfs sys $R/sys
mount -t devtmpfs dev $R/dev
mkdir -p $R/dev/pts $R/dev/shm
mount -t devpts -o newinstance,ptmxmode=0666 devpts $R/dev/pts
# Python multiprocessing and Zenoh need a real /dev/shm; a private /run and /tmp keep the
# host's sockets and other processes' files out of the tests' sight
mount -t tmpfs -o mode=1777 shm $R/dev/shm
mount -t tmpfs -o mode=0755 run $R/run
mount -t tmpfs -o mode=1777 tmp $R/tmp
mkdir -p "$R$RUNDIR" && mount --bind /run9 "$R$RUNDIR" || fail "bind of the run directory"
i=0
while [ "$i" -lt "$NRW" ]; do
    eval "d=\$RW_$i"
    mkdir -p "$R$d"
    mount -t 9p -o "$P9,cache=none" "rigrw$i" "$R$d" || fail "mount of $d"
    i=$((i+1))
done
hostname guest
IP="chroot $R env PATH=/usr/sbin:/usr/bin:/sbin:/bin ip"
$IP link set lo up
for c in $VCAN; do
    $IP link add dev "$c" type vcan || fail "ip link add $c type vcan"
    if [ -n "$VCAN_MTU" ]; then $IP link set "$c" mtu "$VCAN_MTU" || fail "mtu on $c"; fi
    $IP link set "$c" up || fail "ip link set $c up"
done
out=; err=; n=0
while [ $n -lt 100 ] && { [ -z "$out" ] || [ -z "$err" ]; }; do
    for p in /sys/class/virtio-ports/*; do
        [ -e "$p/name" ] || continue
        case "$(cat "$p/name")" in
            job.stdout) out=/dev/${p##*/} ;;
            job.stderr) err=/dev/${p##*/} ;;
        esac
    done
    n=$((n+1)); usleep 50000
done
[ -c "$out" ] && [ -c "$err" ] || fail "no output ports"
# the subshell keeps the shell's own "Killed" messages on the console, out of the job's stderr
( chroot $R /bin/bash "$RUNDIR/job.sh" < /dev/null > "$out" 2> "$err" )
echo $? > /run9/rc.tmp && mv /run9/rc.tmp /run9/rc
sync
poweroff -f
sleep 10
INIT_EOF

# The kernel's usermode-helper calls this for on-demand modules; it runs the host's modprobe
# inside the root, where /lib/modules matches the booted kernel.
MODPROBE_HELPER='#!/bin/sh
exec /bin/chroot /newroot /sbin/modprobe "$@"'
# Only what must exist before the root is mounted, plus CAN itself.
MODULES="virtio_pci virtio_console 9pnet_virtio 9p overlay can can_raw vcan"

# ---- initramfs, cached: rebuilding it costs seconds, and it only changes with the kernel,
# busybox or this script.
BUSYBOX=$(command -v busybox || true)
[ -n "$BUSYBOX" ] || die "busybox not found (apt-get install busybox-static)"
if ldd "$BUSYBOX" >/dev/null 2>&1; then die "$BUSYBOX is dynamically linked; busybox-static is needed"; fi
CACHE=${RIG_CACHE:-${XDG_CACHE_HOME:-${HOME:-/nonexistent}/.cache}/vleo-hil-guest}
if ! { mkdir -p "$CACHE" 2>/dev/null && [ -w "$CACHE" ]; }; then
    CACHE=${TMPDIR:-/tmp}/vleo-hil-guest-$(id -u)
    mkdir -p "$CACHE" || die "cannot create a cache directory"
fi
key=$( { echo "$KVER $MODULES"; stat -L -c '%s %Y' "$KERNEL" "$BUSYBOX" \
         "/lib/modules/$KVER/modules.dep"; echo "$GUEST_INIT$MODPROBE_HELPER"; } \
       | md5sum | cut -c1-12)
INITRD=$CACHE/initrd-$KVER-$key.cpio.gz
if [ ! -s "$INITRD" ]; then
    b=$(mktemp -d "$CACHE/build.XXXXXX")
    trap 'rm -rf "$b"' EXIT
    mkdir -p "$b/root/bin" "$b/root/proc" "$b/root/sys" "$b/root/dev" "$b/root/lib/modules"
    cp "$BUSYBOX" "$b/root/bin/busybox"
    printf '%s\n' "$GUEST_INIT" > "$b/root/init"
    printf '%s\n' "$MODPROBE_HELPER" > "$b/root/bin/guest-modprobe"
    chmod 755 "$b/root/init" "$b/root/bin/guest-modprobe"
    # modprobe --show-depends lists the files in load order ("insmod PATH"); built-in
    # modules show as "builtin NAME" and need nothing.
    for m in $MODULES; do
        modprobe -S "$KVER" --show-depends "$m" 2>/dev/null | awk '$1 == "insmod" {print $2}' \
            || die "module $m not found for $KVER"
    done | awk '!seen[$0]++' > "$b/list"
    : > "$b/root/modules.order"
    while read -r f; do
        n=${f##*/}; n=${n%.xz}; n=${n%.zst}; n=${n%.gz}
        # busybox insmod loads uncompressed modules only
        case $f in
            *.xz) xz -dc "$f" ;; *.zst) zstd -qdc "$f" ;; *.gz) gzip -dc "$f" ;; *) cat "$f" ;;
        esac > "$b/root/lib/modules/$n"
        echo "$n" >> "$b/root/modules.order"
    done < "$b/list"
    [ -s "$b/root/modules.order" ] || die "no module files found for $KVER"
    (cd "$b/root" && find . | cpio -o -H newc --quiet | gzip -1) > "$b/initrd"
    mv "$b/initrd" "$INITRD"
    rm -rf "$b"; trap - EXIT
fi

# ---- the per-run directory, shared with the guest: job script, settings, exit status and
# the two output files.
RUN=$(mktemp -d "${TMPDIR:-/tmp}/guest-run.XXXXXX")
case $RUN in *[!A-Za-z0-9._/-]*) die "run directory path $RUN has unusual characters" ;; esac
QPID=; TAILS=
cleanup() {
    if [ -n "$QPID" ]; then kill "$QPID" 2>/dev/null || true; wait "$QPID" 2>/dev/null || true; fi
    for p in $TAILS; do kill "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; done
    if [ "${RIG_KEEP:-0}" = 1 ]; then echo "run-in-guest: kept $RUN" >&2; else rm -rf "$RUN"; fi
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# The job sees the host's environment (the venv, PYTHONUNBUFFERED, VLEO_* settings); bash's
# own `declare -x` quoting is read back by bash in the guest.
{
    export -p | grep -vE '^declare -x (PWD|OLDPWD|SHLVL|_|BASHOPTS|SHELLOPTS)(=|$)' || true
    printf 'cd %q || { echo "run-in-guest: no directory %q in the guest" >&2; exit 125; }\n' \
        "$PWD" "$PWD"
    printf 'exec'; printf ' %q' "$@"; printf '\n'
} > "$RUN/job.sh"

RW_ARGS=()
{
    printf 'RUNDIR=%s\n' "$RUN"
    printf "VCAN='%s'\n" "$VCAN"
    printf "VCAN_MTU='%s'\n" "$VCAN_MTU"
    i=0
    IFS=: read -r -a rws <<< "${RIG_RW:-}"
    for d in "${rws[@]}"; do
        [ -n "$d" ] || continue
        real=$(cd "$d" 2>/dev/null && pwd -P) || die "RIG_RW: no directory $d"
        case $real in *[!A-Za-z0-9._/-]*) die "RIG_RW: path $real has unusual characters" ;; esac
        printf 'RW_%d=%s\n' "$i" "$real"
        RW_ARGS+=(-virtfs "local,path=$real,mount_tag=rigrw$i,security_model=none,multidevs=remap")
        i=$((i+1))
    done
    printf 'NRW=%d\n' "$i"
} > "$RUN/conf"
case "$VCAN$VCAN_MTU" in *[!A-Za-z0-9\ ]*) die "RIG_VCAN / RIG_VCAN_MTU: letters, digits, spaces only" ;; esac

TO=()
[ "$TIMEOUT" = 0 ] || TO=(timeout "$TIMEOUT")
: > "$RUN/stdout"; : > "$RUN/stderr"; : > "$RUN/console.log"
"${TO[@]}" "$QEMU" "${ACCEL_ARGS[@]}" -m "$MEM" -smp "$SMP" \
    -nodefaults -no-user-config -display none -no-reboot \
    -kernel "$KERNEL" -initrd "$INITRD" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 random.trust_cpu=on" \
    -chardev "file,id=con,path=$RUN/console.log" -serial chardev:con \
    -virtfs "local,path=/,mount_tag=rigroot,security_model=none,readonly=on,multidevs=remap" \
    -virtfs "local,path=$RUN,mount_tag=rigrun,security_model=none" \
    "${RW_ARGS[@]}" \
    -device virtio-serial-pci \
    -chardev "file,id=jo,path=$RUN/stdout" -device virtserialport,chardev=jo,name=job.stdout \
    -chardev "file,id=je,path=$RUN/stderr" -device virtserialport,chardev=je,name=job.stderr \
    < /dev/null > "$RUN/qemu.log" 2>&1 &
QPID=$!
# Stream the output files while QEMU runs; `tail --pid` reads what is left once it exits.
tail -n +1 --pid="$QPID" -f "$RUN/stdout" & TAILS="$TAILS $!"
tail -n +1 --pid="$QPID" -f "$RUN/stderr" >&2 & TAILS="$TAILS $!"
qrc=0; wait "$QPID" || qrc=$?
QPID=
for p in $TAILS; do wait "$p" 2>/dev/null || true; done
TAILS=

if [ "$TIMEOUT" != 0 ] && [ "$qrc" = 124 ]; then
    echo "run-in-guest: timed out after ${TIMEOUT}s" >&2; exit 124
fi
if [ -s "$RUN/rc" ]; then exit "$(cat "$RUN/rc")"; fi
{
    echo "run-in-guest: the guest reported no exit status (qemu exit $qrc)"
    cat "$RUN/qemu.log"
    echo "--- last lines of the guest console:"
    tail -n 30 "$RUN/console.log"
} >&2
exit 125

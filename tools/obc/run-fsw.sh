#!/usr/bin/env bash
# The flight software on an emulated ARM OBC against the x86 simulator and ground.
#
#   tools/obc/run-fsw.sh [--duration S] [--realtime --speed X] [--run-dir DIR]
#
# Builds (or takes from the cache) the arm64 rootfs of tools/obc/build-rootfs.sh, then runs
# on this machine: `vleo-hil sim` (x86, the checkout's .venv, Zenoh router on a free
# 127.0.0.1 port), `vleo-hil ground` (x86) and `vleo-hil fsw` inside the rootfs (chroot;
# aarch64 under qemu-user via binfmt_misc), lockstep by default. The rootfs shares this
# machine's loopback, so the FSW reaches the simulator over Zenoh TCP and the ground over
# MAVLink UDP on 127.0.0.1. The UARTs ride on Zenoh (interface "zenoh"): the simulator's
# pseudo-terminals are not visible inside the rootfs, as a real OBC's would not be.
# At the end the summaries are checked (tools/obc/check_run.py): the FSW ran on aarch64,
# reached ACQUIRE or NOMINAL, accepted frames from every device, nothing rejected or lost.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
DURATION=180
MODE=(--lockstep)
RUN_DIR=runs/obc
while [ $# -gt 0 ]; do
    case "$1" in
        --duration) DURATION=$2; shift 2 ;;
        --realtime) MODE=(--realtime); shift ;;
        --speed) MODE+=(--speed "$2"); shift 2 ;;
        --run-dir) RUN_DIR=$2; shift 2 ;;
        *) echo "run-fsw: unknown argument $1" >&2; exit 2 ;;
    esac
done
VENV=${VENV:-$ROOT/.venv}
[ -x "$VENV/bin/vleo-hil" ] || { echo "run-fsw: no $VENV/bin/vleo-hil (README install)" >&2; exit 2; }

ROOTFS=$(PY="$VENV/bin/python" bash tools/obc/build-rootfs.sh | tail -1)
rm -rf "$RUN_DIR"
mkdir -p "$RUN_DIR"
RUN_DIR=$(cd "$RUN_DIR" && pwd)
PORT=$("$VENV/bin/python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
MAV=$("$VENV/bin/python" -c 'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
CMD=$((MAV + 1))
HARNESS=$RUN_DIR/harness.toml
sed -e 's/^interface = "pty"/interface = "zenoh"/' \
    "$("$VENV/bin/python" -c 'from vleo_hil.harness import default_harness_path as p; print(p())')" \
    > "$HARNESS"
# what the OBC gets: the harness and the uplink key (the ground creates it first)
OBC_DIR=$ROOTFS/tmp/vleo-obc
rm -rf "$OBC_DIR"
mkdir -p "$OBC_DIR/store"
cp "$HARNESS" "$OBC_DIR/harness.toml"
mkdir -p "$RUN_DIR/secrets"
chmod 700 "$RUN_DIR/secrets"

PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill -INT "$p" 2>/dev/null || true; done
    for p in "${PIDS[@]}"; do
        for _ in $(seq 1 100); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
        kill -KILL "$p" 2>/dev/null || true
    done
    umount "$ROOTFS/dev" 2>/dev/null || true
    umount "$ROOTFS/proc" 2>/dev/null || true
}
trap cleanup EXIT

"$VENV/bin/vleo-hil" ground --harness "$HARNESS" --mavlink-port "$MAV" --command-port "$CMD" \
    --key-file "$RUN_DIR/secrets/link.key" --archive "sqlite:///$RUN_DIR/ground.sqlite" \
    --no-console > "$RUN_DIR/ground.log" 2>&1 &
PIDS+=($!)
for _ in $(seq 1 300); do [ -s "$RUN_DIR/secrets/link.key" ] && break; sleep 0.1; done
[ -s "$RUN_DIR/secrets/link.key" ] || { echo "run-fsw: the ground made no key" >&2; cat "$RUN_DIR/ground.log" >&2; exit 1; }
install -m 600 "$RUN_DIR/secrets/link.key" "$OBC_DIR/link.key"

"$VENV/bin/vleo-hil" sim --harness "$HARNESS" --zenoh-listen "tcp/127.0.0.1:$PORT" "${MODE[@]}" \
    --duration "$DURATION" --fidelity fast --fsw-timeout 120 > "$RUN_DIR/sim.log" 2>&1 &
SIM=$!
PIDS+=($SIM)

mount -t proc proc "$ROOTFS/proc"
mount --bind /dev "$ROOTFS/dev"
echo "run-fsw: FSW on $(chroot "$ROOTFS" /usr/bin/uname -m) (emulated), sim + ground on $(uname -m), $DURATION s ${MODE[*]}" >&2
set +e
chroot "$ROOTFS" /usr/bin/env -i PATH=/usr/bin:/bin HOME=/root PYTHONUNBUFFERED=1 \
    /opt/vleo-hil/bin/vleo-hil fsw --harness /tmp/vleo-obc/harness.toml \
    --zenoh-connect "tcp/127.0.0.1:$PORT" "${MODE[@]}" --duration "$DURATION" \
    --mavlink-port "$MAV" --command-port "$CMD" --key-file /tmp/vleo-obc/link.key \
    --store /tmp/vleo-obc/store --tick-timeout 120 > "$RUN_DIR/fsw.log" 2>&1
FSW_RC=$?
wait "$SIM"
SIM_RC=$?
set -e
sleep 2  # the ground's last telemetry datagrams (UDP, already sent) reach the archive
kill -INT "${PIDS[0]}" 2>/dev/null || true
wait "${PIDS[0]}" 2>/dev/null || true
echo "run-fsw: fsw exit $FSW_RC, sim exit $SIM_RC" >&2
"$VENV/bin/python" tools/obc/check_run.py "$RUN_DIR" aarch64

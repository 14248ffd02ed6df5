#!/usr/bin/env bash
# Two hosts on one machine: the simulator + ground in one network namespace, the FSW in
# another, joined by a veth pair whose addresses exist only inside those namespaces.
#
#   tools/obc/two-hosts.sh [--duration S] [--run-dir DIR]      (root: ip netns)
#
#   namespace vleo-sim-<pid>  veth 10.203.0.1/30   vleo-hil sim (Zenoh router on
#                                                   tcp/10.203.0.1:7447), vleo-hil ground
#   namespace vleo-obc-<pid>  veth 10.203.0.2/30   vleo-hil fsw (Zenoh client, MAVLink)
#
# The FSW reaches the simulator over Zenoh TCP and the ground over MAVLink UDP across the
# veth only (nothing is added to this machine's own interfaces; the harness names only
# these two addresses). The CAN bus crosses "hosts" as a bench's CAN-over-Ethernet gateway
# does it: the Zenoh-carried bus (interface "zenoh"), the UARTs as bytes on Zenoh keys.
# Zenoh authenticates as soon as it leaves loopback: per-run user/password credentials
# (vleo_hil.zenoh_session.make_run_credentials, RUN_DIR/zenoh, 0700/0600); the router
# (the simulator) takes the dictionary with --zenoh-users and refuses anyone else, each
# process joins with its own identity (--zenoh-credentials; the FSW's file is "loaded
# onto the OBC" like its link key).
# The namespaces are deleted at the end; tools/obc/check_run.py checks the summaries.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
DURATION=120
RUN_DIR=runs/two-hosts
while [ $# -gt 0 ]; do
    case "$1" in
        --duration) DURATION=$2; shift 2 ;;
        --run-dir) RUN_DIR=$2; shift 2 ;;
        *) echo "two-hosts: unknown argument $1" >&2; exit 2 ;;
    esac
done
VENV=${VENV:-$ROOT/.venv}
SIM_IP=10.203.0.1
OBC_IP=10.203.0.2
NS_SIM=vleo-sim-$$
NS_OBC=vleo-obc-$$
rm -rf "$RUN_DIR"
mkdir -p "$RUN_DIR/secrets"
chmod 700 "$RUN_DIR/secrets"
RUN_DIR=$(cd "$RUN_DIR" && pwd)

PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill -INT "$p" 2>/dev/null || true; done
    for p in "${PIDS[@]}"; do
        for _ in $(seq 1 100); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
        kill -KILL "$p" 2>/dev/null || true
    done
    ip netns del "$NS_SIM" 2>/dev/null || true
    ip netns del "$NS_OBC" 2>/dev/null || true
}
trap cleanup EXIT

ip netns add "$NS_SIM"
ip netns add "$NS_OBC"
ip link add "vs$$" netns "$NS_SIM" type veth peer name "vo$$" netns "$NS_OBC"
ip -n "$NS_SIM" addr add "$SIM_IP/30" dev "vs$$"
ip -n "$NS_OBC" addr add "$OBC_IP/30" dev "vo$$"
for ns in "$NS_SIM" "$NS_OBC"; do
    ip -n "$ns" link set lo up
done
ip -n "$NS_SIM" link set "vs$$" up
ip -n "$NS_OBC" link set "vo$$" up

HARNESS=$RUN_DIR/harness.toml
"$VENV/bin/python" - "$HARNESS" "$SIM_IP" "$OBC_IP" <<'PY'
import re, sys
from vleo_hil.harness import default_harness_path, load_harness
out, sim_ip, obc_ip = sys.argv[1:]
text = default_harness_path().read_text()
text = re.sub(r'^interface = "pty"', 'interface = "zenoh"', text, flags=re.M)
text = re.sub(r'^endpoint = ".*"', f'endpoint = "tcp/{sim_ip}:7447"', text, flags=re.M)
text = text.replace("[ground]\n", f'[ground]\nhost = "{sim_ip}"\nfsw_host = "{obc_ip}"\n', 1)
open(out, "w").write(text)
load_harness(out)  # checked before anything starts
PY

ZDIR=$("$VENV/bin/python" -c 'import sys; from pathlib import Path
from vleo_hil.zenoh_session import make_run_credentials
print(make_run_credentials(Path(sys.argv[1]), sys.argv[2]))' "$RUN_DIR" "tcp/$SIM_IP:7447")

ip netns exec "$NS_SIM" "$VENV/bin/vleo-hil" ground --harness "$HARNESS" \
    --zenoh-connect "tcp/$SIM_IP:7447" --zenoh-credentials "$ZDIR/ground.json" --key-file "$RUN_DIR/secrets/link.key" \
    --archive "sqlite:///$RUN_DIR/ground.sqlite" --no-console > "$RUN_DIR/ground.log" 2>&1 &
PIDS+=($!)
for _ in $(seq 1 300); do [ -s "$RUN_DIR/secrets/link.key" ] && break; sleep 0.1; done
[ -s "$RUN_DIR/secrets/link.key" ] || { echo "two-hosts: the ground made no key" >&2; cat "$RUN_DIR/ground.log" >&2; exit 1; }
mkdir -p "$RUN_DIR/obc"
chmod 700 "$RUN_DIR/obc"
install -m 600 "$RUN_DIR/secrets/link.key" "$RUN_DIR/obc/link.key"  # loaded onto the OBC
install -m 600 "$ZDIR/fsw.json" "$RUN_DIR/obc/zenoh.json"

ip netns exec "$NS_SIM" "$VENV/bin/vleo-hil" sim --harness "$HARNESS" \
    --zenoh-listen "tcp/$SIM_IP:7447" --zenoh-users "$ZDIR/users.txt" \
    --zenoh-credentials "$ZDIR/sim.json" --lockstep --duration "$DURATION" --fidelity fast \
    > "$RUN_DIR/sim.log" 2>&1 &
SIM=$!
PIDS+=($SIM)
echo "two-hosts: sim + ground in $NS_SIM ($SIM_IP), fsw in $NS_OBC ($OBC_IP), $DURATION s lockstep" >&2
# An anonymous client on the OBC side must be refused by the router (authentication on).
ip netns exec "$NS_OBC" "$VENV/bin/python" - "tcp/$SIM_IP:7447" > "$RUN_DIR/anonymous.log" 2>&1 <<'PY' &
import sys
from vleo_hil.zenoh_session import ZenohSettings, open_session
try:
    open_session(ZenohSettings("client", (sys.argv[1],))).close()
    print("anonymous session: ACCEPTED")
except Exception as exc:  # zenoh raises its own error type
    print(f"anonymous session: refused ({type(exc).__name__})")
PY
ANON=$!
set +e
ip netns exec "$NS_OBC" env PYTHONUNBUFFERED=1 "$VENV/bin/vleo-hil" fsw --harness "$HARNESS" \
    --zenoh-connect "tcp/$SIM_IP:7447" --zenoh-credentials "$RUN_DIR/obc/zenoh.json" \
    --lockstep --duration "$DURATION" --key-file "$RUN_DIR/obc/link.key" --store "$RUN_DIR/obc/store" > "$RUN_DIR/fsw.log" 2>&1
FSW_RC=$?
wait "$ANON"
cat "$RUN_DIR/anonymous.log"
wait "$SIM"
SIM_RC=$?
set -e
sleep 2  # the last telemetry datagrams (already sent) reach the ground's archive
kill -INT "${PIDS[0]}" 2>/dev/null || true
wait "${PIDS[0]}" 2>/dev/null || true
echo "two-hosts: fsw exit $FSW_RC, sim exit $SIM_RC" >&2
"$VENV/bin/python" tools/obc/check_run.py "$RUN_DIR" "$(uname -m)"

#!/usr/bin/env bash
# Two "hosts" on one machine: the paper case with the simulator in one network namespace
# and the alignment node in another, joined by a veth pair that drops 0, 10 and 30 % of
# the packets.  Not part of CI: it needs root (network namespaces, nftables).
#
#   sudo scripts/two_hosts.sh                       # loss 0 10 30, 300 s at 20x
#   sudo LOSSES="0 30" RTF=10 DURATION=200 scripts/two_hosts.sh
#
# Packet loss: this kernel has no netem (tc qdisc ... netem loss), so every packet that
# enters a namespace through the veth is dropped with probability LOSS % by an nftables
# rule (numgen random mod 100 < LOSS drop), both directions.  nftables is installed with
# apt-get when `nft` is missing.  Addresses: 10.213.0.1 and 10.213.0.2 on the veth pair,
# which exists only between the two namespaces (and each namespace's own loopback);
# nothing reaches the machine's other interfaces.  DDS runs over UDP only
# (FASTDDS_BUILTIN_TRANSPORTS=UDPv4: shared memory would bypass the link), discovery by
# multicast on the veth plus ROS_STATIC_PEERS.
#
# Per loss rate it prints: messages the simulator published and the second host
# received per topic, when the alignment commanded the turn (and how many calls it took)
# and when the turn was made (gimbal rate), the heading error against sim/truth and the
# published sigma at the end, and the alignment's final status.  Every process runs
# under `timeout`; the namespaces are removed on exit.
set -euo pipefail

[ "$(id -u)" -eq 0 ] || { echo "two_hosts.sh: needs root (network namespaces, nftables)" >&2; exit 1; }
GC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
LOSSES="${LOSSES:-0 10 30}"
RTF="${RTF:-20.0}"
DURATION="${DURATION:-300.0}"
STEP=0.5                                   # step_s of config/paper.yaml
PARAMS="$GC_ROOT/config/paper.yaml"
OUT="${OUT:-$(mktemp -d /tmp/two_hosts.XXXXXX)}"
NS_A=gc_host_a NS_B=gc_host_b
IP_A=10.213.0.1 IP_B=10.213.0.2
WALL_LIMIT=$(python3 -c "print(int(60 + 3 * $DURATION / $RTF))")   # seconds per run, at most

if ! command -v nft >/dev/null; then
  echo "[two_hosts] nft missing: installing nftables with apt-get" >&2
  apt-get install -y nftables >/dev/null 2>&1 || { apt-get update >/dev/null && apt-get install -y nftables >/dev/null; }
fi
# shellcheck disable=SC1091
source "$GC_ROOT/scripts/bootstrap.sh"
PY="$GC_VENV/bin/python"

cleanup() {
  for ns in "$NS_A" "$NS_B"; do
    ip netns pids "$ns" 2>/dev/null | xargs -r kill -TERM 2>/dev/null || true
  done
  sleep 0.5
  for ns in "$NS_A" "$NS_B"; do
    ip netns pids "$ns" 2>/dev/null | xargs -r kill -KILL 2>/dev/null || true
    ip netns del "$ns" 2>/dev/null || true
  done
}
trap cleanup EXIT

setup() {   # setup LOSS
  cleanup
  ip netns add "$NS_A"
  ip netns add "$NS_B"
  ip link add gc_veth_a type veth peer name gc_veth_b
  ip link set gc_veth_a netns "$NS_A"
  ip link set gc_veth_b netns "$NS_B"
  local ns dev ip
  for spec in "$NS_A gc_veth_a $IP_A" "$NS_B gc_veth_b $IP_B"; do
    read -r ns dev ip <<<"$spec"
    ip -n "$ns" link set lo up
    ip -n "$ns" addr add "$ip/24" dev "$dev"
    ip -n "$ns" link set "$dev" up multicast on
    ip -n "$ns" route add 224.0.0.0/4 dev "$dev"
    if [ "$1" -gt 0 ]; then
      ip netns exec "$ns" nft add table inet gc_loss
      ip netns exec "$ns" nft add chain inet gc_loss input '{ type filter hook input priority 0; policy accept; }'
      ip netns exec "$ns" nft add rule inet gc_loss input iifname "$dev" numgen random mod 100 lt "$1" drop
    fi
  done
}

run() {   # run LOSS -> one table row
  local loss=$1 dir="$OUT/loss_$1"
  mkdir -p "$dir"
  setup "$loss"
  local common=(env ROS_DOMAIN_ID=77 ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
                FASTDDS_BUILTIN_TRANSPORTS=UDPv4 PYTHONUNBUFFERED=1)
  ip netns exec "$NS_B" "${common[@]}" ROS_STATIC_PEERS="$IP_A" timeout "$WALL_LIMIT" \
    "$PY" -m gyrocompass_ros.nodes.alignment --ros-args --params-file "$PARAMS" \
    -p use_sim_time:=true -p method:=kalman_two_position -p index_attempts:=10 \
    -p stale_wall_timeout_s:=30.0 >"$dir/alignment.log" 2>&1 &
  local align=$!
  ip netns exec "$NS_B" "${common[@]}" ROS_STATIC_PEERS="$IP_A" timeout "$WALL_LIMIT" \
    "$PY" "$GC_ROOT/scripts/two_hosts_monitor.py" --duration "$DURATION" \
    --timeout "$((WALL_LIMIT - 10))" >"$dir/monitor.json" 2>"$dir/monitor.log" &
  local monitor=$!
  ip netns exec "$NS_A" "${common[@]}" ROS_STATIC_PEERS="$IP_B" timeout "$WALL_LIMIT" \
    "$PY" -m gyrocompass_ros.nodes.platform_simulator --ros-args --params-file "$PARAMS" \
    -p real_time_factor:="$RTF" -p duration_s:="$DURATION" -p wait_for_subscribers:=2 \
    -p wait_settle_s:=2.0 >"$dir/simulator.log" 2>&1 &
  local sim=$!
  wait "$monitor" || true
  kill -INT "$align" "$sim" 2>/dev/null || true
  wait "$align" "$sim" 2>/dev/null || true
  "$PY" - "$loss" "$dir" "$DURATION" "$STEP" <<'EOF'
import json, re, sys
from pathlib import Path
loss, d, duration, step = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
published = int(round(duration / step)) + 1
try:
    m = json.loads((d / 'monitor.json').read_text().strip().splitlines()[-1])
except (IndexError, ValueError):
    print(f'{loss:>4}%  monitor produced nothing (logs in {d})')
    sys.exit(0)
align = (d / 'alignment.log').read_text()
calls = re.findall(r'commanding the 180 deg turn at t = ([\d.]+) s', align)
lost = len(re.findall(r'no reply within', align))
sim_log = (d / 'simulator.log').read_text()
served = re.findall(r'platform/index: turning to position \d at t = ([\d.]+) s', sim_log)
topics = ['/clock', 'platform/tilt', 'platform/integrator_velocity', 'platform/gimbal',
          'sim/truth/heading', 'sim/truth/gyro_drift']
rx = ' '.join(str(m['received'].get(t, 0)) for t in topics)
diag = m.get('diagnostics', {})
fmt = lambda v, f: 'n/a' if v is None else format(v, f)
print(f"{loss:>4}%  published {published}/topic  received [{rx}]  heading msgs "
      f"{m['received'].get('alignment/heading', 0)}  turn commanded at "
      f"{calls[0] if calls else 'n/a'} s ({len(calls)} call(s), {lost} reply timeout(s)), "
      f"served at {served[0] if served else 'n/a'} s, made at {fmt(m['turn_made_s'], '.1f')} s  "
      f"error {fmt(m['error_deg'], '+.3f')} deg  sigma {fmt(m['sigma_deg'], '.3f')} deg  "
      f"at {fmt(m['error_stamp_s'], '.1f')} s  result {diag.get('result', '?')}  "
      f"samples {diag.get('samples', '?')} unmatched {diag.get('unmatched_samples', '?')}"
      + ('  TIMED OUT' if m['timed_out'] else ''))
EOF
}

echo "two hosts: paper case, kalman_two_position, ${DURATION} s at ${RTF}x; logs in $OUT"
echo "received = /clock tilt velocity gimbal truth/heading truth/gyro_drift on the second host"
for loss in $LOSSES; do
  run "$loss"
done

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
# published sigma at the end, the alignment's final status, and how the two nodes ended
# (their exit status after the SIGINT that ends the run: 0, or 1 if one died before;
# "alive" means it still ran when stopped; any traceback in their logs is counted).
# Every process runs under `timeout`; the namespaces (named after this script's pid, so
# two runs on one machine do not meet) are removed on exit.
set -euo pipefail

[ "$(id -u)" -eq 0 ] || { echo "two_hosts.sh: needs root (network namespaces, nftables)" >&2; exit 1; }
GC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
LOSSES="${LOSSES:-0 10 30}"
RTF="${RTF:-20.0}"
DURATION="${DURATION:-300.0}"
STEP=0.5                                   # step_s of config/paper.yaml
PARAMS="$GC_ROOT/config/paper.yaml"
OUT="${OUT:-$(mktemp -d /tmp/two_hosts.XXXXXX)}"
NS_A="gc_host_a_$$" NS_B="gc_host_b_$$"
VETH_A="gcva$$" VETH_B="gcvb$$"             # interface names: at most 15 characters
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
  ip link add "$VETH_A" type veth peer name "$VETH_B"
  ip link set "$VETH_A" netns "$NS_A"
  ip link set "$VETH_B" netns "$NS_B"
  local ns dev ip
  for spec in "$NS_A $VETH_A $IP_A" "$NS_B $VETH_B $IP_B"; do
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
    "$PY" "$GC_ROOT/scripts/two_hosts_monitor.py" --duration "$DURATION" --step "$STEP" \
    --timeout "$((WALL_LIMIT - 30))" --drain 20 >"$dir/monitor.json" 2>"$dir/monitor.log" &
  local monitor=$!
  ip netns exec "$NS_A" "${common[@]}" ROS_STATIC_PEERS="$IP_B" timeout "$WALL_LIMIT" \
    "$PY" -m gyrocompass_ros.nodes.platform_simulator --ros-args --params-file "$PARAMS" \
    -p real_time_factor:="$RTF" -p duration_s:="$DURATION" -p wait_for_subscribers:=2 \
    -p wait_settle_s:=2.0 >"$dir/simulator.log" 2>&1 &
  local sim=$!
  wait "$monitor" || true
  local align_end=alive sim_end=alive status
  kill -0 "$align" 2>/dev/null || align_end=dead
  kill -0 "$sim" 2>/dev/null || sim_end=dead
  kill -INT "$align" "$sim" 2>/dev/null || true
  status=0; wait "$align" || status=$?; align_end="$align_end, exit $status"
  status=0; wait "$sim" || status=$?; sim_end="$sim_end, exit $status"
  "$PY" - "$loss" "$dir" "$DURATION" "$STEP" "$align_end" "$sim_end" <<'EOF'
import json, re, sys
from pathlib import Path
loss, d, duration, step = sys.argv[1], Path(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
align_end, sim_end = sys.argv[5], sys.argv[6]
tracebacks = sum((d / f).read_text().count('Traceback') for f in ('alignment.log', 'simulator.log'))
ended = f'  alignment {align_end}, simulator {sim_end}, tracebacks {tracebacks}'
published = int(round(duration / step)) + 1
try:
    m = json.loads((d / 'monitor.json').read_text().strip().splitlines()[-1])
except (IndexError, ValueError):
    print(f'{loss:>4}%  monitor produced nothing (logs in {d}){ended}')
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
      f"samples {diag.get('samples', '?')} unmatched {diag.get('unmatched_samples', '?')} "
      f"restarts {diag.get('restarts', '?')}" + ('  TIMED OUT' if m['timed_out'] else '')
      + ('' if m.get('drained') else '  (not drained: late messages missing)') + ended)
EOF
}

echo "two hosts: paper case, kalman_two_position, ${DURATION} s at ${RTF}x; logs in $OUT"
echo "received = /clock tilt velocity gimbal truth/heading truth/gyro_drift on the second host"
for loss in $LOSSES; do
  run "$loss"
done

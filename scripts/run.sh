#!/usr/bin/env bash
# Run a triflex scenario: the simulator, three agents and the monitor, each
# in its own process, on a fresh ROS domain with discovery on this machine.
# Stops when the monitor reports convergence or its time limit, then stops
# every process it started and prints the summary, the CSV's path and a
# picture of the run (formation.png, like the paper's Figs. 2-4).
#
#   scripts/run.sh [SCENARIO] [--timeout SECONDS] [--out DIR]
#
# SCENARIO is a name from ros_ws/src/triflex_sim/scenarios (default
# fig4_triangle) or the path of a ROS 2 parameter YAML file.  Set
# ROS_DOMAIN_ID to choose the domain; ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
# to be seen from other hosts.  While it runs, `ros2 topic echo /metrics`
# (or any topic in the README) in another shell on the same domain shows it.
set -euo pipefail

usage() { sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; }

scenario=fig4_triangle
timeout=900
out=
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) usage; exit 0 ;;
        --timeout) timeout="${2:?--timeout needs seconds}"; shift 2 ;;
        --out) out="${2:?--out needs a folder}"; shift 2 ;;
        -*) echo "unknown option $1" >&2; usage >&2; exit 2 ;;
        *) scenario="$1"; shift ;;
    esac
done
case "$timeout" in ''|*[!0-9]*) echo "--timeout takes whole seconds, got '$timeout'" >&2; exit 2 ;; esac

# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"

if [ -f "$scenario" ]; then
    yaml="$(cd "$(dirname "$scenario")" && pwd)/$(basename "$scenario")"
    name="$(basename "$scenario" .yaml)"
else
    name="$scenario"
    yaml="$TRIFLEX_ROOT/ros_ws/src/triflex_sim/scenarios/$name.yaml"
    if [ ! -f "$yaml" ]; then
        echo "no scenario '$name'; available:" >&2
        (cd "$TRIFLEX_ROOT/ros_ws/src/triflex_sim/scenarios" && ls ./*.yaml | sed 's|^\./|  |; s|\.yaml$||') >&2
        exit 2
    fi
fi

export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$("$TRIFLEX_PY" -m triflex_agents.domain)}"
run_dir="${out:-$TRIFLEX_ROOT/runs/$name-$(date +%Y%m%d-%H%M%S)-$$}"
mkdir -p "$run_dir"
run_dir="$(cd "$run_dir" && pwd)"
export ROS_LOG_DIR="$run_dir/ros_log"
cp "$yaml" "$run_dir/scenario.yaml"

install="$TRIFLEX_ROOT/ros_ws/install"
sim_bin="$install/triflex_sim/lib/triflex_sim/simulator"
mon_bin="$install/triflex_sim/lib/triflex_sim/monitor"
agent_bin="$install/triflex_agents/lib/triflex_agents/agent"

pids=()
names=()
cleanup() {
    local status=$?
    trap - EXIT INT TERM
    if [ ${#pids[@]} -gt 0 ]; then
        kill -TERM "${pids[@]}" 2>/dev/null || true
        local waited=0
        while [ $waited -lt 50 ] && kill -0 "${pids[@]}" 2>/dev/null; do
            sleep 0.1; waited=$((waited + 1))
        done
        kill -KILL "${pids[@]}" 2>/dev/null || true
        wait "${pids[@]}" 2>/dev/null || true
    fi
    exit "$status"
}
trap cleanup EXIT
trap 'echo "[triflex] interrupted: stopping every node" >&2; exit 130' INT TERM

start() {  # start NAME BINARY ARGS...: a node in its own process, logged to the run folder
    local node="$1" bin="$2"; shift 2
    "$bin" --ros-args -r __node:="$node" --params-file "$run_dir/scenario.yaml" "$@" \
        >"$run_dir/$node.log" 2>&1 &
    pids+=($!)
    names+=("$node")
    echo "$! $node" >>"$run_dir/pids"
}

echo "[triflex] scenario $name ($yaml)"
echo "[triflex] ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"
echo "[triflex] run folder $run_dir"
start simulator "$sim_bin"
for i in 1 2 3; do
    start "agent$i" "$agent_bin" -p agent_id:=$i -p use_sim_time:=true
done
start monitor "$mon_bin" -p use_sim_time:=true -p output_dir:="$run_dir"
mon_pid=${pids[-1]}

# Show the monitor's progress while waiting for it to finish.
tail -n +1 -F --pid="$mon_pid" "$run_dir/monitor.log" 2>/dev/null &
tail_pid=$!
t0=$SECONDS
status=0
while kill -0 "$mon_pid" 2>/dev/null; do
    for k in "${!pids[@]}"; do
        if ! kill -0 "${pids[$k]}" 2>/dev/null && [ "${pids[$k]}" != "$mon_pid" ]; then
            echo "[triflex] error: ${names[$k]} exited early; its log:" >&2
            tail -n 20 "$run_dir/${names[$k]}.log" >&2
            status=1
            break 2
        fi
    done
    if [ $((SECONDS - t0)) -ge "$timeout" ]; then
        echo "[triflex] error: no summary after $timeout s of wall time" >&2
        status=1
        break
    fi
    sleep 0.2
done
if [ $status -eq 0 ]; then
    wait "$mon_pid" || status=$?
fi
sleep 0.3
kill "$tail_pid" 2>/dev/null || true
wait "$tail_pid" 2>/dev/null || true
wall=$((SECONDS - t0))

summary="$run_dir/summary.json"
if [ -f "$summary" ]; then
    "$TRIFLEX_PY" - "$summary" "$wall" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
f = s['final']
print(f"[triflex] summary of {s['scenario'] or 'run'}: "
      + (f"converged, within tolerance from t = {s['settling_time']:.2f} s" if s['converged']
         else f"NOT converged by t = {s['t_end']:.2f} s"))
print(f"  final e1 = {f['e1']:+.6f} m, e2 = {f['e2']:+.6f} m, third side = {f['d3']:.6f} m")
print(f"  final inter-angle = {f['angle_deg']:+.4f} deg, speed = {f['speed']:.6f} m/s")
print(f"  {s['samples']} samples over {s['t_end']:.2f} s simulated, {sys.argv[2]} s wall")
print(f"  CSV: {s['csv']}")
EOF
    if png=$("$TRIFLEX_PY" -m triflex_sim.plotting "$run_dir/metrics.csv" -o "$run_dir/formation.png" \
            2>"$run_dir/plot.log"); then
        echo "  picture: $png"
    else
        echo "[triflex] warning: no picture ($(tail -n 1 "$run_dir/plot.log"))" >&2
    fi
else
    echo "[triflex] error: the monitor wrote no summary (log: $run_dir/monitor.log)" >&2
    [ $status -ne 0 ] || status=1
fi
exit "$status"

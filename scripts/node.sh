#!/usr/bin/env bash
# Run one triflex node in the foreground, for a formation spread over
# several machines (one line on each; docs/hosts.md).
#
#   scripts/node.sh ROLE [SCENARIO] [--network local|lan|peers|secure]
#                   [--peers IP;IP;...] [--domain D] [--out DIR]
#                   [--certs HOSTDIR] [--hub IP[:PORT]] [--listen PORT]
#                   [--remap FROM:=TO]... [--clock sim|wall] [--allow-unstable]
#                   [--start-timeout S]
#
# ROLE is simulator, agent 1|2|3 (or agent1..agent3), monitor, or relay 1|2|3
# (agent i's TwistStamped commands as a Twist on base_cmd_vel, for a robot base
# that takes Twist: --remap base_cmd_vel:=/cmd_vel; docs/robots.md).  SCENARIO is
# a name from ros_ws/src/triflex_bringup/scenarios (default fig4_triangle) or a
# parameter file, checked first as scripts/run.sh checks it (exit 2, nothing
# started).  --network: local (default: this machine only, as scripts/run.sh),
# lan (multicast discovery on the subnet, UDPv4 only: no shared memory),
# peers (unicast to the hosts of --peers or ROS_STATIC_PEERS only, for
# networks without multicast), secure (TCPv4 with mutual TLS only: --certs
# HOSTDIR from scripts/certs.sh; the simulator is the hub, behind a gate that
# listens, the others connect to --hub IP[:PORT]; docs/security.md).
# --domain D sets ROS_DOMAIN_ID (default: the environment's, else 0): the
# same on every machine.  --out DIR is the monitor's run folder (default a new
# runs/<scenario>-<time>-<pid>).  Prints what it joined; Ctrl-C stops the
# node (exit 130); a node that ends by itself (the monitor at its end)
# gives its own exit status.  --remap passes a ROS remapping to the node.
# --clock: an agent's or the monitor's clock, sim (the simulator's /clock,
# default) or wall (real robots whose drivers stamp in wall time).
# --allow-unstable starts it even if the scenario's desired shape is not stable.
# --start-timeout S (the simulator or the monitor): when the formation has not
# started after S wall seconds, the node names who it still waits for and
# exits with status 4 (default: it waits as long as it takes).
set -euo pipefail

usage() { sed -n '2,32p' "$0" | sed 's/^# \{0,1\}//'; }

args=("$@")
i=0
while [ $i -lt ${#args[@]} ]; do
    a="${args[$i]}"
    next="${args[$((i + 1))]:-}"
    case "$a" in
        -h|--help) usage; exit 0 ;;
        --network) TRIFLEX_NETWORK="$next"; i=$((i + 1)) ;;
        --network=*) TRIFLEX_NETWORK="${a#*=}" ;;
        --peers) ROS_STATIC_PEERS="$next"; i=$((i + 1)) ;;
        --peers=*) ROS_STATIC_PEERS="${a#*=}" ;;
        --domain) ROS_DOMAIN_ID="$next"; i=$((i + 1)) ;;
        --domain=*) ROS_DOMAIN_ID="${a#*=}" ;;
        --certs) TRIFLEX_CERTS="$next"; i=$((i + 1)) ;;
        --certs=*) TRIFLEX_CERTS="${a#*=}" ;;
        --hub) TRIFLEX_HUB="$next"; i=$((i + 1)) ;;
        --hub=*) TRIFLEX_HUB="${a#*=}" ;;
        --listen) TRIFLEX_LISTEN="$next"; i=$((i + 1)) ;;
        --listen=*) TRIFLEX_LISTEN="${a#*=}" ;;
    esac
    i=$((i + 1))
done
case "${TRIFLEX_NETWORK:-local}" in
    local|lan|peers|secure) ;;
    *) printf '[triflex] error: --network takes local, lan, peers or secure, got %s\n' \
           "'${TRIFLEX_NETWORK}'" >&2; exit 2 ;;
esac
if [ "${TRIFLEX_NETWORK:-local}" = peers ] && [ -z "${ROS_STATIC_PEERS:-}" ]; then
    printf '[triflex] error: --network peers needs --peers IP;IP;... (or ROS_STATIC_PEERS)\n' >&2
    exit 2
fi
[ -n "${TRIFLEX_NETWORK:-}" ] && export TRIFLEX_NETWORK
[ -n "${ROS_STATIC_PEERS:-}" ] && export ROS_STATIC_PEERS
[ -n "${ROS_DOMAIN_ID:-}" ] && export ROS_DOMAIN_ID
[ -n "${TRIFLEX_CERTS:-}" ] && export TRIFLEX_CERTS
[ -n "${TRIFLEX_HUB:-}" ] && export TRIFLEX_HUB
[ -n "${TRIFLEX_LISTEN:-}" ] && export TRIFLEX_LISTEN

# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"

triflex_exec node "$@"

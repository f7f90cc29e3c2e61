#!/usr/bin/env bash
# Play a recorded run again on a ROS domain (printed), so that ros2 topic echo,
# RViz2 or Foxglove can watch it:
#   scripts/replay.sh runs/<run>/bag [--rate R | --fast] [--no-wait]
# --rate R scales the recorded timing (2: twice as fast), --fast sends as fast
# as the subscribers take it; it waits for a first subscriber unless --no-wait.
# ROS_DOMAIN_ID chooses the domain (default: a free one).
set -euo pipefail
for arg in "$@"; do
    case "$arg" in -h|--help) sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
done
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
triflex_exec replay "$@"

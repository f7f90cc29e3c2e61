#!/usr/bin/env bash
# Look at a formation that runs (scripts/run.sh) or is replayed (scripts/replay.sh) in
# another shell: starts the markers node (visualization_msgs/MarkerArray on markers, frame
# world, for RViz2 or Foxglove) and with --live a Foxglove WebSocket server, on the domain
# the run or replay printed, until Ctrl-C (docs/viewing.md).
#
#   ROS_DOMAIN_ID=<id> scripts/view.sh [SCENARIO | RUN_FOLDER] [--live] [--port P] [--host H]
#                                              [--no-markers]
#
# SCENARIO (default fig4_triangle) or the run folder's scenario.yaml gives d1, d2 and the
# target angle of the target triangle.
set -euo pipefail
for arg in "$@"; do
    case "$arg" in -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
done
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
triflex_exec view "$@"

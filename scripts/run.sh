#!/usr/bin/env bash
# Run a triflex scenario: the simulator, the agents and the monitor, each in its
# own process (or all in one: --one-process), on a fresh ROS domain with
# discovery on this machine.
# Stops when the monitor reports convergence or its time limit, then stops
# every process it started and prints the summary, the CSV's path and a
# picture of the run (formation.png, like the paper's Figs. 2-4), and records
# every topic into a rosbag2 bag (MCAP) in the run folder's bag/.
#
#   scripts/run.sh [SCENARIO] [--timeout SECONDS] [--out DIR] [--no-bag] [--markers]
#                  [--live [PORT]] [--allow-unstable] [--one-process] [--start-timeout S]
#
# SCENARIO is a name from ros_ws/src/triflex_bringup/scenarios (default
# fig4_triangle) or the path of a ROS 2 parameter YAML file; it is checked
# first (scripts/check.sh), and nothing starts if it has a problem.
# --out DIR must be a new or empty folder: one folder holds one run.  Set
# ROS_DOMAIN_ID to choose the domain; ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
# to be seen from other hosts.  While it runs, `ros2 topic echo /metrics`
# (or any topic of docs/architecture.md) in another shell on the same domain
# shows it; scripts/replay.sh RUN/bag plays a recorded run again.  --markers publishes
# markers for RViz2 and Foxglove, --live (with the markers) serves the run to the Foxglove
# app on ws://127.0.0.1:8765 or PORT (docs/viewing.md).  A desired shape that is not
# locally exponentially stable is refused (docs/inputs.md); --allow-unstable runs it anyway.
# --one-process runs every node in one process on one executor (docs/performance.md):
# faster, and in lockstep the same CSV.  --start-timeout S (default 120): a
# formation not started after S wall seconds ends the run with status 4, the
# simulator naming who it still waited for (docs/faults.md).
set -euo pipefail

usage() { sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; }

for arg in "$@"; do
    case "$arg" in -h|--help) usage; exit 0 ;; esac
done

# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"

# The installed run command (triflex_bringup.run) checks the inputs, then starts, watches and stops the nodes; the
# working directory stays the caller's, so a relative SCENARIO path works.
triflex_exec run "$@"

#!/usr/bin/env bash
# Check scenario files without running them, as scripts/run.sh checks them:
#   scripts/check.sh FILE|NAME... [--by-hand]
# one line per problem (<file>:<line>: <node>: <message>) on stderr, exit 2
# if any; --by-hand leaves out the rules of a scripts/run.sh run (nodes started
# one per robot, docs/hosts.md).  docs/inputs.md lists what is checked.
set -euo pipefail
for arg in "$@"; do
    case "$arg" in -h|--help) sed -n '2,6p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
done
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
triflex_exec check "$@"

#!/usr/bin/env bash
# Check scenario files without running them, as scripts/run.sh checks them:
#   scripts/check.sh FILE|NAME... [--by-hand] [--allow-unstable]
# one line per problem (<file>:<line>: <node>: <message>) on stderr, exit 2
# if any; for a good file, "ok" and the desired shape's stability verdict.
# --by-hand leaves out the rules of a scripts/run.sh run (nodes started one
# per robot, docs/hosts.md); --allow-unstable passes an unstable shape.
set -euo pipefail
for arg in "$@"; do
    case "$arg" in -h|--help) sed -n '2,7p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;; esac
done
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
triflex_exec check "$@"

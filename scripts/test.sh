#!/usr/bin/env bash
# Run the triflex test suite: sets up the environment on first use (see
# scripts/lib/env.sh), builds ros_ws, then runs pytest on tests/.
# Extra arguments go to pytest, e.g. scripts/test.sh -k lemma -x
set -euo pipefail
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
cd "$TRIFLEX_ROOT"
exec "$TRIFLEX_PY" -m pytest "$@"

#!/usr/bin/env bash
# The paper's stability analysis and the studies beyond it (tools/analysis_cli.py
# over the pure functions of triflex_core.studies.analysis):
#   scripts/analysis.sh [report] [--d1 30 --d2 10 --c 1 --theta 60]
#       equilibria, Jacobians, eigenvalues
#   scripts/analysis.sh map [--csv F --png F ...]   stability map over c and theta
#   scripts/analysis.sh basin [--n 1000 ...]        basins of the paper's three laws
#   scripts/analysis.sh drift [--biases ...]        drift of a biased flexible formation
set -euo pipefail
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
# tools/ is not installed: import it from the repository root, whatever the working directory.
export PYTHONPATH="$TRIFLEX_ROOT${PYTHONPATH:+:$PYTHONPATH}"
exec "$TRIFLEX_PY" -m tools.analysis_cli "$@"

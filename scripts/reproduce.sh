#!/usr/bin/env bash
# Reproduce the paper (tools/reproduce.py): runs Figs. 2-4 and the bias-drift
# scenario through scripts/run.sh, draws them, checks each against the
# centralised reference, computes the stability map, basins and drift time
# scale, and writes docs/reproduction.md with docs/figures/*.png; the study of
# speed limits and unicycles (tools/limits_study.py) writes docs/limits.md.
#   Options: --out DIR, --basin-n N, --limits-n N (0: skip), --only limits
set -euo pipefail
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
# tools/ is not installed: import it from the repository root, whatever the working directory.
export PYTHONPATH="$TRIFLEX_ROOT${PYTHONPATH:+:$PYTHONPATH}"
exec "$TRIFLEX_PY" -m tools.reproduce "$@"

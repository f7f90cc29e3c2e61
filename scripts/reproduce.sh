#!/usr/bin/env bash
# Reproduce the paper: runs Figs. 2-4 and the bias-drift scenario through
# scripts/run.sh, draws them, checks each against the centralised reference,
# computes the stability map, basins and drift time scale, and writes
# docs/reproduction.md with docs/figures/*.png.   Options: --out DIR, --basin-n N
set -euo pipefail
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
exec "$TRIFLEX_PY" -m triflex_sim.reproduce "$@"

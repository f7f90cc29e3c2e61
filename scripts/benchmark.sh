#!/usr/bin/env bash
# Benchmarks (tools/benchmark): transport limit, lockstep throughput,
# free-running jitter and command age, reference and batch integrators,
# scale, memory.  Writes docs/benchmark.md and docs/benchmark.json.
#   scripts/benchmark.sh [--steps N --round-trips N --memory-steps N --out DIR ...]
set -euo pipefail
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
# tools/ is not installed: import it from the repository root, whatever the working directory.
export PYTHONPATH="$TRIFLEX_ROOT${PYTHONPATH:+:$PYTHONPATH}"
exec "$TRIFLEX_PY" -m tools.benchmark "$@"

#!/usr/bin/env bash
# Benchmarks (triflex_sim.benchmark): transport limit, lockstep throughput,
# free-running jitter and command age, reference and batch integrators,
# scale, memory.  Writes docs/benchmark.md and docs/benchmark.json.
#   scripts/benchmark.sh [--steps N --round-trips N --memory-steps N --out DIR ...]
set -euo pipefail
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
exec "$TRIFLEX_PY" -m triflex_sim.benchmark "$@"

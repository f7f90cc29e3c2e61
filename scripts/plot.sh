#!/usr/bin/env bash
# Draw a run (its CSV, or its bag) as a PNG in the style of the paper's Figs. 2-4:
#   scripts/plot.sh runs/<run>/metrics.csv|runs/<run>/bag [-o picture.png] [--title T]
# or, with --animate, as an animation (formation.gif beside it; -o x.mp4 needs ffmpeg):
#   scripts/plot.sh runs/<run>/metrics.csv --animate [-o movie.gif] [--frames N]
set -euo pipefail
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
triflex_exec plot "$@"

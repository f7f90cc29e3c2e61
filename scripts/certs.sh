#!/usr/bin/env bash
# A secure formation's certificates (docs/security.md):
#
#   scripts/certs.sh ca DIR [--name NAME] [--days N]   the formation's CA
#   scripts/certs.sh host DIR NAME ROLE... [--days N]  DIR/NAME: one host's folder
#   scripts/certs.sh check HOSTDIR                     fit to join? (exit 2 if not)
#   scripts/certs.sh profile HOSTDIR --hub IP[:PORT]   the Fast DDS profile (ros2 CLI)
#
# ROLE is what the host may write: simulator, monitor, agentK (agent K and
# relay K), operator (parameter changes), viewer (read only); the hub's gate
# takes nothing else from it.  Copy DIR/NAME (key.pem, cert.pem, ca.cert.pem)
# to host NAME and start its nodes with scripts/node.sh ... --network secure
# --certs DIR/NAME.  Keep DIR/ca.key.pem off the robots.
set -euo pipefail
case "${1:-}" in
    ""|-h|--help) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
# shellcheck source=lib/env.sh
. "$(dirname "${BASH_SOURCE[0]}")/lib/env.sh"
triflex_exec certs "$@"

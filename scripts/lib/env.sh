# shellcheck shell=bash
# Sourced by the triflex scripts: sets up (on first use) and enters the
# environment, then builds ros_ws if its sources changed.
#
# * A sourced ROS 2 Jazzy (ROS_DISTRO=jazzy with rclpy importable) is used
#   as it is; numpy, pytest and colcon must then come from that system.
# * Otherwise a virtual environment ($TRIFLEX_VENV, default <repo>/.venv) is
#   created with the pinned packages of requirements.txt (the ROS 2 Jazzy
#   wheels from PyPI), and reused while requirements.txt is unchanged.
#
# Exports TRIFLEX_ROOT and TRIFLEX_PY and the ROS variables the nodes need.
# Discovery stays on this machine unless ROS_AUTOMATIC_DISCOVERY_RANGE is set.

TRIFLEX_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
export TRIFLEX_ROOT

triflex_log() { printf '[triflex] %s\n' "$*" >&2; }
triflex_die() { triflex_log "error: $*"; exit 1; }

_triflex_lock() {
    # One set-up at a time: two scripts started together must not both pip install.
    exec 9>"$TRIFLEX_ROOT/.triflex-setup.lock"
    command -v flock >/dev/null 2>&1 && flock 9
}

_triflex_system_ros() {
    # Not our own venv: the ros2 CLI installed into it sets ROS_DISTRO too (its ros2-env.sh).
    [ "${ROS_DISTRO:-}" = jazzy ] || return 1
    local prefix
    prefix=$(python3 -c 'import os, sys, rclpy; print(os.path.realpath(sys.prefix))' 2>/dev/null) \
        || return 1
    [ "$prefix" != "$(cd "${TRIFLEX_VENV:-$TRIFLEX_ROOT/.venv}" 2>/dev/null && pwd -P)" ]
}

_triflex_venv() {
    local venv="${TRIFLEX_VENV:-$TRIFLEX_ROOT/.venv}"
    local req="$TRIFLEX_ROOT/requirements.txt"
    local stamp="$venv/.triflex-requirements"
    if ! cmp -s "$req" "$stamp" 2>/dev/null; then
        local py="${TRIFLEX_PYTHON:-}"
        if [ -z "$py" ]; then
            py=$(command -v python3.11 || command -v python3) || triflex_die "python3 not found"
        fi
        triflex_log "setting up $venv with $("$py" --version 2>&1) (first use; a few minutes)"
        [ -x "$venv/bin/python" ] || "$py" -m venv "$venv" || triflex_die "cannot create $venv"
        "$venv/bin/python" -m pip install --disable-pip-version-check -q -r "$req" \
            || triflex_die "pip install -r requirements.txt failed"
        cp "$req" "$stamp"
    fi
    export VIRTUAL_ENV="$venv"
    export PATH="$venv/bin:$PATH"
    export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
    # The wheels' bootstrapper re-executes Python with LD_LIBRARY_PATH set;
    # do that once here so every node starts directly with the right path.
    LD_LIBRARY_PATH="$(env -u _ROS_WHEELS_BOOTSTRAP_COMPLETE "$venv/bin/python" -c \
        'import os; print(os.environ.get("LD_LIBRARY_PATH", ""))')" \
        || triflex_die "the ROS wheels in $venv do not start"
    export LD_LIBRARY_PATH
    export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
    TRIFLEX_PY="$venv/bin/python"
}

_triflex_build() {
    local ws="$TRIFLEX_ROOT/ros_ws"
    local stamp="$ws/install/.triflex-build"
    local want="$TRIFLEX_PY"
    if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
        && [ -z "$(find "$ws/src" -newer "$stamp" -print -quit)" ] \
        && { [ -z "${VIRTUAL_ENV:-}" ] || [ "$VIRTUAL_ENV/.triflex-requirements" -ot "$stamp" ]; }; then
        return 0
    fi
    triflex_log "building ros_ws (colcon)"
    (cd "$ws" && "$TRIFLEX_PY" -m colcon build --event-handlers console_cohesion- \
        >"$ws/colcon-build.log" 2>&1) \
        || { cat "$ws/colcon-build.log" >&2; triflex_die "colcon build failed (log: $ws/colcon-build.log)"; }
    printf '%s' "$want" >"$stamp"
}

_triflex_lock
if _triflex_system_ros; then
    TRIFLEX_PY=python3
    for mod in numpy scipy matplotlib yaml pytest pytest_timeout hypothesis colcon ament_flake8 ament_pep257; do
        python3 -c "import $mod" >/dev/null 2>&1 || triflex_die \
            "ROS 2 Jazzy is sourced but python3 has no $mod (apt install python3-numpy python3-scipy" \
            "python3-matplotlib python3-yaml python3-pytest python3-pytest-timeout python3-hypothesis" \
            "python3-colcon-common-extensions ros-jazzy-ament-flake8 ros-jazzy-ament-pep257)"
    done
    triflex_log "using the sourced ROS 2 Jazzy"
else
    _triflex_venv
fi
export TRIFLEX_PY
_triflex_build
flock -u 9 2>/dev/null || true
exec 9>&-

# colcon's setup scripts read unset variables: source them leniently.
case $- in *u*) set +u; _triflex_u=1 ;; *) _triflex_u= ;; esac
# shellcheck disable=SC1091
. "$TRIFLEX_ROOT/ros_ws/install/setup.bash"
[ -n "$_triflex_u" ] && set -u
unset _triflex_u

export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# TRIFLEX_NETWORK (scripts/node.sh --network) picks a set-up across hosts
# (docs/hosts.md): lan = multicast discovery on the subnet, peers = unicast to
# ROS_STATIC_PEERS only; both UDPv4 without shared memory.  A profile of your
# own in FASTRTPS_DEFAULT_PROFILES_FILE wins (not one of triflex's, which an
# earlier sourcing of this file may have exported).  Unset or local: below.
case "${TRIFLEX_NETWORK:-local}" in
    lan|peers)
        export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
        case "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" in
            ""|"$TRIFLEX_ROOT"/scripts/lib/fastdds_*.xml)
                export FASTRTPS_DEFAULT_PROFILES_FILE="$TRIFLEX_ROOT/scripts/lib/fastdds_$TRIFLEX_NETWORK.xml" ;;
        esac ;;
    secure)
        # TCPv4 with mutual TLS only (docs/security.md): triflex_bringup.node writes the
        # profile for the node's role.  LOCALHOST would make the RMW add shared
        # memory and UDP, which bypass TLS; OPENSSL_CONF makes the listening
        # side require a client certificate.
        export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
        export OPENSSL_CONF="$TRIFLEX_ROOT/ros_ws/install/triflex_bringup/share/triflex_bringup/config/openssl_mutual.cnf" ;;
esac
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# On this machine only, Fast DDS also binds its sockets to the loopback
# interface (scripts/lib/fastdds_localhost.xml), so nothing from another host
# reaches the nodes either.  Another range, or a profile of your own, lifts it.
if [ "$ROS_AUTOMATIC_DISCOVERY_RANGE" = LOCALHOST ] && [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ]; then
    export FASTRTPS_DEFAULT_PROFILES_FILE="$TRIFLEX_ROOT/scripts/lib/fastdds_localhost.xml"
fi
export PYTHONUNBUFFERED=1

# Run one of the user's commands that triflex_bringup installs (run, node, replay, view,
# check, certs, plot: what `ros2 run triflex_bringup CMD` runs) with this environment's Python.
triflex_exec() {
    local cmd="$TRIFLEX_ROOT/ros_ws/install/triflex_bringup/lib/triflex_bringup/$1"
    shift
    [ -f "$cmd" ] || triflex_die "$cmd is not installed (colcon build of ros_ws)"
    exec "$TRIFLEX_PY" "$cmd" "$@"
}

# shellcheck shell=bash
# Enter the ROS 2 environment of this workspace (venv + colcon install tree).
#
#   source scripts/env.sh [kilted|jazzy]     # default: $GEAR_DYNAMICS_DISTRO, else kilted
#
# Needs a prior `scripts/setup.sh --distro <distro>`. Bash only. This file is
# *sourced*, so it deliberately does not `set -euo pipefail` (that would leak
# into the caller's shell); it works in callers that use `set -u` and returns
# non-zero, without exiting, on errors. Sourcing it again, with the same or the
# other distro, replaces what an earlier sourcing added.
#
# What it sets:
#   VIRTUAL_ENV, PATH           the distro's venv (.venv or .venv-jazzy) first
#   AMENT_PREFIX_PATH           install/<pkg> prefixes + the venv (ament_index_python)
#   CMAKE_PREFIX_PATH           same, for building further packages in this env
#   PYTHONPATH                  generated gear_dynamics_msgs Python package, and
#                               build/gear_dynamics_ros (symlinked sources)
#   LD_LIBRARY_PATH             gear_dynamics_msgs typesupport libraries + venv/lib
#   RMW_IMPLEMENTATION          rmw_fastrtps_cpp (the only RMW wheel installed)
#   ROS_DISTRO, ROS_VERSION, ROS_PYTHON_VERSION
#   ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST  only if unset: keep DDS traffic on
#                               the loopback interface by default
#   GEAR_DYNAMICS_DISTRO, GEAR_DYNAMICS_VENV, GEAR_DYNAMICS_INSTALL (for scripts/tests)
# It sources colcon's generated <install>/setup.bash for the install-tree part.
#
# Isolation of ROS tests (set these per test process / per test session):
#   ROS_DOMAIN_ID=<0..232>        a domain of its own, so parallel runs and other
#                                 users' nodes never meet (e.g. 100 + pid % 100)
#   ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   Jazzy/Kilted: discovery on localhost only
#   ROS_STATIC_PEERS=             (leave empty) no extra peers
#   ROS_LOCALHOST_ONLY=1          Humble (and older) equivalent of the line above;
#                                 deprecated in Jazzy, do not combine the two there
#   ROS_LOG_DIR=<tmp dir>         rclpy/rcl log files (default ~/.ros/log)
#   ROS_HOME=<tmp dir>            optional: everything else under ~/.ros
# A SIGKILLed process leaves /dev/shm/fastdds_* (Fast DDS shared memory) behind.
#
# Do not mix with a sourced /opt/ros: the wheels' Python bootstrapper
# (ros_wheels_bootstrapper.pth) re-executes every venv Python once, with the
# wheels' ros_*.libs folders on LD_LIBRARY_PATH and a guard variable
# (_ROS_WHEELS_BOOTSTRAP_COMPLETE) set. This file puts those folders on
# LD_LIBRARY_PATH itself and sets the guard, so that no Python started from
# this shell pays that second interpreter start (~0.1 s of every process, of the
# node's start-up too); a second sourcing replaces both.

_gd_env_main() {
  local distro="${1:-${GEAR_DYNAMICS_DISTRO:-kilted}}"
  local suffix
  case "$distro" in
    kilted) suffix="" ;;
    jazzy)  suffix="-jazzy" ;;
    *) echo "env.sh: unsupported distro '$distro' (kilted or jazzy)" >&2; return 2 ;;
  esac

  local root
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || return 1
  local venv="$root/.venv$suffix" install="$root/install$suffix"

  if [[ ! -x "$venv/bin/python" || ! -f "$install/setup.bash" ]]; then
    echo "env.sh: no $distro environment yet; run: bash $root/scripts/setup.sh --distro $distro" >&2
    return 1
  fi
  if [[ "${AMENT_PREFIX_PATH:-}" == */opt/ros/* || "${ROS_DISTRO:-}" != "" && -z "${GEAR_DYNAMICS_DISTRO:-}" ]]; then
    echo "env.sh: a system ROS 2 (/opt/ros, ROS_DISTRO=${ROS_DISTRO:-?}) is sourced in this shell;" \
         "use a fresh shell for the PyPI-wheel environment" >&2
    return 1
  fi

  # Remove what an earlier sourcing (either distro) put into the path lists.
  local var part kept
  local -a parts
  for var in PATH AMENT_PREFIX_PATH CMAKE_PREFIX_PATH COLCON_PREFIX_PATH PYTHONPATH LD_LIBRARY_PATH; do
    kept=""
    IFS=: read -r -a parts <<< "${!var:-}"
    for part in "${parts[@]}"; do
      case "$part" in
        ""|"$root"/.venv*|"$root"/install*|"$root"/build*) ;;
        *) kept="${kept:+$kept:}$part" ;;
      esac
    done
    if [[ -n "$kept" ]]; then export "$var=$kept"; else unset "$var"; fi
  done
  unset _ROS_WHEELS_BOOTSTRAP_COMPLETE PYTHONHOME

  # The venv, like `activate` (without the prompt change).
  export VIRTUAL_ENV="$venv"
  export PATH="$venv/bin${PATH:+:$PATH}"
  export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export LD_LIBRARY_PATH="$venv/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"

  # colcon's setup.bash prepends install/<pkg> to the lists above and PYTHONPATH.
  # It reads unset variables, so relax `set -u` around it if the caller uses it.
  local had_nounset=0
  [[ $- == *u* ]] && had_nounset=1 && set +u
  # shellcheck disable=SC1091
  source "$install/setup.bash"
  local rc=$?
  [[ $had_nounset == 1 ]] && set -u
  if [[ $rc -ne 0 ]]; then
    echo "env.sh: sourcing $install/setup.bash failed ($rc)" >&2
    return "$rc"
  fi

  # What the wheels' bootstrapper would do at every Python start, done once here (see above).
  local libs
  for libs in "$venv"/lib/python3*/site-packages/ros_*.libs; do
    [[ -d "$libs" ]] && LD_LIBRARY_PATH="$libs:$LD_LIBRARY_PATH"
  done
  export LD_LIBRARY_PATH _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

  export RMW_IMPLEMENTATION=rmw_fastrtps_cpp   # the only RMW wheel installed
  export ROS_DISTRO="$distro" ROS_VERSION=2 ROS_PYTHON_VERSION=3
  export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
  export GEAR_DYNAMICS_DISTRO="$distro" GEAR_DYNAMICS_VENV="$venv" GEAR_DYNAMICS_INSTALL="$install"
  hash -r 2>/dev/null || true
}

_gd_env_main "$@"
_gd_env_rc=$?
unset -f _gd_env_main
# shellcheck disable=SC2317  # (exit) is reached only if this file is executed
return "$_gd_env_rc" 2>/dev/null || (exit "$_gd_env_rc")

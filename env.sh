# Enter heli's environment: `source env.sh` (bash). Needs `make` to have run once.
# Puts the venv, the built workspace and the `heli` command on PATH, and keeps DDS
# discovery on this machine unless ROS_AUTOMATIC_DISCOVERY_RANGE is already set.
_heli_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
if [ ! -f "$_heli_root/install/setup.bash" ]; then
  echo "env.sh: $_heli_root/install/setup.bash is missing; run 'make' in $_heli_root first" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_heli_root/.venv/bin/activate"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$VIRTUAL_ENV}"
export CMAKE_PREFIX_PATH="${CMAKE_PREFIX_PATH:-$VIRTUAL_ENV}"
# colcon's setup scripts are not `set -u` clean.
_heli_u=$(set +o | grep nounset); set +u
# shellcheck disable=SC1091
source "$_heli_root/install/setup.bash"
eval "$_heli_u"; unset _heli_u
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export HELI_ROOT="$_heli_root"
unset _heli_root

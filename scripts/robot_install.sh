#!/usr/bin/env bash
# The robot side alone, as a lab installs it on the machine wired to a real Khepera II:
# a virtual environment with requirements-robot.txt only (ROS 2 Jazzy wheels, numpy, PyYAML,
# rosbags, mcap, OpenCV, pyserial: no numba, no pymunk) and a colcon install (copied, not
# symlinked) of the packages that drive the robot and record demonstrations:
#   khepera_msgs tf2_msgs khepera_protocol khepera_common khepera_driver lbd_recorder
#
#   bash scripts/robot_install.sh [DIR]     # default: .robot in the repository
#   source DIR/activate.sh                   # then: ros2 run khepera_driver driver ...
#
# Idempotent: a second run skips the pip install when requirements-robot.txt is unchanged.
# tests/test_robot_install.py runs it and drives the emulated robot from the result.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DIR="$(mkdir -p "${1:-$ROOT/.robot}" && cd "${1:-$ROOT/.robot}" && pwd)"
VENV="$DIR/venv"
ROBOT_PACKAGES=(khepera_msgs tf2_msgs khepera_protocol khepera_common khepera_driver lbd_recorder)

# Nothing of another environment may leak into this one (a shell that sourced activate.sh).
unset PYTHONPATH AMENT_PREFIX_PATH COLCON_PREFIX_PATH CMAKE_PREFIX_PATH LD_LIBRARY_PATH VIRTUAL_ENV
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
# shellcheck disable=SC1091
. "$VENV/bin/activate"
STAMP="$VENV/.requirements-robot.sha256"
want="$(sha256sum "$ROOT/requirements-robot.txt" | cut -d' ' -f1)"
if [ "$(cat "$STAMP" 2>/dev/null || true)" != "$want" ]; then
  echo "[robot] installing requirements-robot.txt into $VENV"
  python -m pip install --quiet --upgrade "pip<25"
  python -m pip install --quiet -r "$ROOT/requirements-robot.txt"
  python "$ROOT/scripts/fix_wheel_cmake.py" "$VENV"     # doc/ros_pip.md, "Known wheel defect"
  echo "$want" > "$STAMP"
else
  python "$ROOT/scripts/fix_wheel_cmake.py" "$VENV" --quiet
fi
install -m 0755 "$ROOT/scripts/ros2" "$VENV/bin/ros2"
install -m 0755 "$ROOT/scripts/lbd_recorder" "$VENV/bin/lbd_recorder"

echo "[robot] building ${ROBOT_PACKAGES[*]} into $DIR/install"
export AMENT_PREFIX_PATH="$VENV"
cd "$ROOT/ros2_ws"
colcon --log-base "$DIR/log" build --base-paths src --packages-select "${ROBOT_PACKAGES[@]}" \
  --build-base "$DIR/build" --install-base "$DIR/install" \
  --event-handlers console_direct- console_cohesion- status- summary+ \
  --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VENV/bin/python" \
  > "$DIR/colcon_build.out" 2>&1 || {
    cat "$DIR/colcon_build.out"; echo "[robot] colcon build failed" >&2; exit 1; }

cat > "$DIR/activate.sh" <<ACTIVATE
# The robot-side environment made by scripts/robot_install.sh (source it in a fresh shell).
unset PYTHONPATH AMENT_PREFIX_PATH COLCON_PREFIX_PATH CMAKE_PREFIX_PATH LD_LIBRARY_PATH
. "$VENV/bin/activate"
export AMENT_PREFIX_PATH="\$VIRTUAL_ENV"
_robot_nounset=0; case \$- in *u*) _robot_nounset=1; set +u;; esac
. "$DIR/install/setup.bash"
[ "\$_robot_nounset" = 1 ] && set -u; unset _robot_nounset
export ROS_AUTOMATIC_DISCOVERY_RANGE="\${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
ACTIVATE
echo "[robot] done: source $DIR/activate.sh"

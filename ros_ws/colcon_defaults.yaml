# colcon's defaults for this workspace: `colcon build` as typed, with the venv active (scripts/setup.sh makes
# .venv/bin/activate export COLCON_DEFAULTS_FILE=<this file>, and the venv as AMENT_PREFIX_PATH and
# CMAKE_PREFIX_PATH: the PyPI ROS wheels install their CMake configs and ament index under it). CMake finds the
# venv's Python by itself (FindPython3 looks in $VIRTUAL_ENV first).
build:
  # install/ points at src/: an edited node runs without a rebuild (ROS's usual development build)
  symlink-install: true
  # moma_interfaces and tf2_msgs have no tests of their own; skips ament's test targets
  cmake-args: ["-DBUILD_TESTING=OFF"]

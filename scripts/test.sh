#!/usr/bin/env bash
# Set everything up, then run the whole test suite (unit, learning, ROS graph, end-to-end).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
. .venv/bin/activate
[ -f ros_ws/install/setup.bash ] && { set +u; . ros_ws/install/setup.bash; set -u; }
exec python -m pytest tests -q -p no:cacheprovider --timeout=900 -ra --durations=25 "$@"

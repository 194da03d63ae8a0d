#!/usr/bin/env bash
# Set everything up, then run the ROS stack (one sim process + one policy process per limb group, lockstep)
# on the shipped HalfCheetah-2x3 bundle, switch omega (0.9, 0.1) -> (0.1, 0.9) at runtime through the
# preference topic, print each episode's vector return, plot the live episodes on the offline front and
# record every topic of the run to runs/demo/demo.mcap (readable by ros2 bag / Foxglove / mcap-ros2-support).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
. .venv/bin/activate
mkdir -p runs/demo
python scripts/demo_live.py bundles/HalfCheetah-2x3 2 1000 runs/demo/live_front.png runs/demo/demo.mcap

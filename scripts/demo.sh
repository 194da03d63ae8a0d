#!/usr/bin/env bash
# Set everything up, then: a short MOMA-TD3 training run, its evaluation and bundle export, then the ROS
# stack on that bundle with omega switched live.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
. .venv/bin/activate
RUN=runs/demo-halfcheetah-2x3
rm -rf "$RUN" "$RUN-bundle"
moma-train --task HalfCheetah-2x3 --algo moma-td3 --steps 15000 --learning-starts 3000 \
  --max-episode-steps 250 --eval-every-episodes 20 --eval-weights 11 --eval-episodes 2 --seed 0 --out "$RUN"
moma-eval "$RUN" --weights 21 --episodes 2
moma-export "$RUN" --out "$RUN-bundle"
# The ROS stack on that bundle: one sim process + one policy process per agent (lockstep), omega changed
# at runtime through the preference topic; each episode's vector return is printed.
python scripts/demo_live.py "$RUN-bundle" HalfCheetah-2x3 2 300

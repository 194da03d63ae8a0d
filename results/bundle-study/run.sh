#!/usr/bin/env bash
# Issue 16 section 3: training runs for shipped bundles that behave at every omega. Each run is the shipped
# configuration of its task plus the one change under test; `run.sh NAME` starts or resumes one (lowest CPU
# priority, its own autogroup), `run.sh` lists them. Runs live in runs/ (not committed); `run.sh pack` writes
# their resume capsules into capsules/ (committed). STATUS.md says where each stands and what it showed.
set -euo pipefail
cd "$(dirname "$0")/../.."
declare -A RUNS=(
  # the discount horizon: with gamma 0.99 falling at step ~250 keeps 92% of the discounted value (STATUS.md)
  [w23-g0.999-s0]="--task Walker2d-2x3 --preference-relabel 0.5 --objective-norm reward-std --gamma 0.999"
  # the envelope target in the shipped configuration (gamma 0.99): an A/B against the shipped run of each task, same
  # seed and options (STATUS.md says why the gamma 0.999 runs stopped; K = 2: the update at 0.82 of K = 1's speed,
  # K = 4 at 0.52: bench/target_omegas.py)
  [w23-env2-s0]="--task Walker2d-2x3 --preference-relabel 0.5 --objective-norm reward-std --target-omegas 2"
  [hop31-env2-s0]="--task Hopper-3x1 --preference-relabel 0.5 --objective-norm reward-std --target-omegas 2"
  [hc23-env2-s0]="--task HalfCheetah-2x3 --preference-relabel 0.5 --preference-alpha 2 4 --objective-norm reward-std --actor-partner-actions policy --target-omegas 2 --eval-every-episodes 100"
  [hop31-g0.999-s0]="--task Hopper-3x1 --preference-relabel 0.5 --objective-norm reward-std --gamma 0.999"
  # a second Hopper teacher, the shipped options at another seed (the last --seed wins): distilling the first alone
  # is bounded at consistency 0.939 by hops that fall at omega_forward 0.1-0.35 (STATUS.md, session 18)
  [hop31-s1]="--task Hopper-3x1 --preference-relabel 0.5 --objective-norm reward-std --seed 1"
  # a third Walker2d teacher: its two (seed 0, K = 1 and K = 2) bound GPI at 0.938, both falling at the fast gaits
  # most omegas want (STATUS.md, session 18); another seed of the shipped options is the cheapest new gait
  [w23-s1]="--task Walker2d-2x3 --preference-relabel 0.5 --objective-norm reward-std --seed 1"
  # HalfCheetah loses at omega_0 >= 0.85, where Dirichlet(2, 4) hardly trains: keep the episodes' prior (the HV's
  # source) and relabel from the whole simplex (fp32: this machine has no AMX; the shipped run was bf16)
  [hc23-relabel-uniform-s0]="--task HalfCheetah-2x3 --preference-relabel 0.5 --preference-alpha 2 4 --relabel-prior uniform --objective-norm reward-std --actor-partner-actions policy --eval-every-episodes 100"
  # second candidate: its omega_0 = 1 policy scores 0.90 of the best discounted but 0.45 undiscounted (STATUS.md),
  # so part of that extreme's shortfall is the horizon too
  [hc23-g0.999-s0]="--task HalfCheetah-2x3 --preference-relabel 0.5 --preference-alpha 2 4 --objective-norm reward-std --actor-partner-actions policy --gamma 0.999 --eval-every-episodes 100"
)
if [ $# = 0 ]; then for name in "${!RUNS[@]}"; do echo "$name: ${RUNS[$name]}"; done; exit 0; fi
. .venv/bin/activate
CAPSULES=results/bundle-study/capsules
# `run.sh pack` before a session ends: the unfinished runs' resume capsules, small enough to commit
if [ "$1" = pack ]; then exec moma-capsule pack runs/bundle-study "$CAPSULES"; fi
# `run.sh check NAME`: export the run's latest checkpoint (mid-run too) and show it per omega, with the discount
# scores and the full evaluation protocol; the run's config and metrics are copied to runs/NAME here (committed)
if [ "$1" = check ]; then
  name=${2:?usage: run.sh check NAME}; run=runs/bundle-study/$name; keep=results/bundle-study/runs/$name
  [ -d "$run/checkpoint" ] || { echo "run.sh: error: no checkpoint in $run" >&2; exit 2; }
  mkdir -p "$keep"; cp "$run"/config.json "$run"/metrics.csv "$run"/metrics.json "$keep"/
  moma-export "$run" --out "runs/bundle-study/$name-bundle" --force  # the previous check's bundle, if any
  python scripts/episodes_per_omega.py "runs/bundle-study/$name-bundle" --gammas 0.99 0.995 0.999 1 \
    | tee "$keep/episodes_per_omega.txt"
  # the selection protocol: a check decides (which run to ship, when to stop), never on the reported figures
  exec moma-eval "runs/bundle-study/$name-bundle" --protocol select --threads 1 --json "$keep/eval.json"
fi
name=$1; opts=${RUNS[$name]:?unknown run $name (run.sh lists them)}
renice -n 19 $$ >/dev/null
echo 19 > /proc/self/autogroup 2>/dev/null || true  # nice alone does not yield to another session's shell
out=runs/bundle-study/$name
# a fresh checkout: rebuild the run from its committed capsule (replays its actions; refuses if they differ)
# (this run's only: two runs started together must not both unpack the other's)
if [ ! -d "$out/checkpoint" ] && [ -d "$CAPSULES/$name" ]; then moma-capsule unpack "$CAPSULES/$name" "$out"; fi
resume=(); [ -d "$out/checkpoint" ] && resume=(--resume)
# shellcheck disable=SC2086
exec moma-train --algo moma-td3 --steps 500000 --seed 0 --checkpoint-every 50000 --threads 1 \
  --eval-every-episodes 250 --no-progress $opts --out "$out" "${resume[@]}"

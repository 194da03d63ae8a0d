#!/usr/bin/env bash
# The paper's comparison (issue 16) at the paper's budget: HalfCheetah-2x3, 500k steps per run, the full
# evaluation protocol, two runs at a time (one CPU each), with moma-sweep. Runs live in $RUNS (not committed:
# checkpoints hold the replay buffer); `results/paper-study/run.sh collect` copies each finished run's
# config.json, metrics.csv/json, overestimation.json and done.json into results/paper-study/runs/, where
# `moma-report results/paper-study/runs --out results/paper-study` reads them. Rerun after a stop: finished runs
# are skipped (done.json, here or in runs/), interrupted ones resume from their last checkpoint when $RUNS
# still holds it. STATUS.md says what is done, running and left.
set -euo pipefail
cd "$(dirname "$0")/../.."
. .venv/bin/activate
RUNS=${RUNS:-runs/paper-study}
KEEP=${KEEP:-results/paper-study/runs}
RECOVERED=${RECOVERED:-results/paper-study/recovered}

collect() {
  [ -d "$RUNS" ] || return 0
  find "$RUNS" -name done.json | while read -r done; do
    run=$(dirname "$done"); rel=${run#"$RUNS"/}; dest="$KEEP/$rel"
    # the rerun of a recovered record (issue 40): the recovered record moves to $RECOVERED, kept for comparison
    if [ -f "$dest/done.json" ] && grep -q '"recovered"' "$dest/done.json" && ! grep -q '"recovered"' "$done"; then
      mkdir -p "$RECOVERED/$(dirname "$rel")"; mv "$dest" "$RECOVERED/$rel"
    fi
    mkdir -p "$dest"; abs=$(realpath "$dest")
    (cd "$run" && find . \( -name config.json -o -name 'metrics.*' -o -name overestimation.json -o -name done.json \) \
       -not -path '*/checkpoint/*' -print0 | xargs -0 -I{} cp --parents {} "$abs/")
    # the final shared actor of each MOMA run as a bundle (~0.7 MB): a teacher for moma-distill in later sessions
    if [[ $run == */moma-* && -d $run/checkpoint && ! -d $dest/bundle ]]; then
      moma-export "$run" --out "$dest/bundle" >/dev/null
    fi
  done
}
if [ "${1:-}" = collect ]; then collect; exit 0; fi
# `run.sh extend`: step 4 below (stopped by issue 40 to give the reruns the CPU; run it once they are collected)
EXTEND=0; [ "${1:-}" = extend ] && EXTEND=1
# `run.sh pack` before a session ends: the unfinished runs' resume capsules (committed; checkpoints are not)
CAPSULES=results/paper-study/capsules
if [ "${1:-}" = pack ]; then exec moma-capsule pack "$RUNS" "$CAPSULES"; fi
# training from here on, at the lowest CPU priority (inherited by Ray and its workers): tests and benchmarks run
# beside it get the CPU first. Not for `collect` and `pack` above: the autogroup is the caller's whole session
# (a test suite that runs `collect` would lower itself). Never SIGSTOP the Ray workers: after a pause of minutes
# the raylet's keepalive watchdog kills them (seen in session 7: "RPC error: keepalive watchdog timeout").
renice -n 19 $$ >/dev/null
# with autogroup scheduling (the default here) nice only orders processes within one session: lower the
# session's group too, so the runs yield to a test suite started from another shell
echo 19 > /proc/self/autogroup 2>/dev/null || true
# a fresh checkout: rebuild each unfinished run from its capsule (replays its actions; keeps local checkpoints)
[ -d "$CAPSULES" ] && moma-capsule unpack "$CAPSULES" "$RUNS"

# a run committed as finished is not run again in a fresh checkout
# (but a recovered record, rebuilt without its front and returns, is run again: issue 40)
[ -d "$KEEP" ] && find "$KEEP" -name done.json | while read -r d; do
  grep -q '"recovered"' "$d" && continue
  rel=${d#"$KEEP"/}; mkdir -p "$RUNS/$(dirname "$rel")"; [ -f "$RUNS/$rel" ] || cp "$d" "$RUNS/$rel"; done

# CPUS=1 when one core is busy with another study (results/bundle-study): one run at a time then
common=(--tasks HalfCheetah-2x3 --steps 500000 --cpus "${CPUS:-2}" --threads 1 --out "$RUNS")
# 0. issue 40, first: rerun the three seed-0 runs whose records were rebuilt without front and returns
#    ("recovered" in done.json), so that every record carries config, front and returns
moma-sweep "${common[@]}" --algos moma-td3,moma-ddpg,outer-td3 --grid-size 5 --seeds 1; collect
# 1. the paper's four methods with their defaults (the paper's update), seed-major: seeds 0-2
moma-sweep "${common[@]}" --algos moma-td3,moma-ddpg,ind-td3,outer-td3 --grid-size 5 --seeds 3; collect
# 2. MOMA-TD3 with the defaults: seeds 3-4
moma-sweep "${common[@]}" --algos moma-td3 --seeds 5; collect
# 3. MOMA-TD3 with the shipped configuration's options, seeds 0-4, in fp32 (the shipped run was bf16 on an AMX
#    machine; sessions get AMX and AVX2-only machines, where bf16 is emulated at ~1/100 of fp32's speed:
#    docs/performance.md), so every seed runs the same update wherever its session lands
moma-sweep "${common[@]}" --algos moma-td3 --name moma-td3-shipped --seeds 5 --preference-relabel 0.5 \
  --preference-alpha 2 4 --objective-norm reward-std --actor-partner-actions policy
collect
[ "$EXTEND" = 1 ] || exit 0
# 4. beyond what issue 16 requires ("extend to 0-4 if CPU allows"): the baselines' seeds 3-4, MOMA-DDPG and
#    Outer-loop first (MOMA-TD3 > each is not significant on a metric at 3 seeds), IND last (4-5 h a run)
moma-sweep "${common[@]}" --algos moma-ddpg,outer-td3 --grid-size 5 --seeds 5; collect
moma-sweep "${common[@]}" --algos ind-td3 --seeds 5; collect

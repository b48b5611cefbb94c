#!/usr/bin/env bash
# The phase-two runs behind the README's tables, one after another (each takes both cores):
#   results/run-phase2.sh laptop toilet
# For each task: dex train from the grasp prior and from the fixed start (seed 0, 100 k env
# steps; bucket and faucet 400 k), then dex evaluate on the test placements (and on those of the
# 16x area where results/TASK/inits-test-big.zarr exists). An interrupted run
# resumes from its checkpoint when the script is started again. Inputs: results/TASK/ from
# results/build-priors.sh (PointNet1's inits, the pretrained backbone).
set -euo pipefail
cd "$(dirname "$0")/.."
DEX=${DEX:-.venv/bin/dex}
SEEDS=${SEEDS:-0}
MODES=${MODES:-grasp fixed}
MAX_MINUTES=${MAX_MINUTES:-0}
for task in "$@"; do
  r=results/$task
  case $task in bucket|faucet) steps=${STEPS:-400000} ;; *) steps=${STEPS:-100000} ;; esac
  extra=()  # per-task dex train flags (none now)
  for mode in $MODES; do
    for seed in $SEEDS; do
      out=$r/runs/$mode-$seed.zarr
      resume=""
      if [ -e "$out" ] || [ -e "$r/runs/.$mode-$seed.zarr.ckpt" ]; then resume="--resume"; fi
      if [ -e "$out" ] && .venv/bin/python -c "import sys; from stages.rl.runs import read_run; s, _ = read_run('$out'); sys.exit(0 if s.meta['complete'] and s.steps >= $steps else 1)"; then
        echo "$out: done"; continue
      fi
      $DEX train --task $task --init $mode --inits $r/inits-train.zarr --test-inits $r/inits-test.zarr \
        --backbone $r/backbone.zarr --steps $steps --seed $seed --eval-every 10000 --eval-episodes 2 \
        --max-minutes $MAX_MINUTES $resume "${extra[@]}" --out $out
    done
  done
done
for task in "$@"; do
  r=results/$task
  for mode in $MODES; do
    for seed in $SEEDS; do
      out=$r/runs/$mode-$seed.zarr ev=$r/evals/$mode-$seed.zarr
      [ -e "$out" ] && [ ! -e "$ev" ] && $DEX evaluate $out --test-inits $r/inits-test.zarr \
        --episodes-per-object 10 --workers 2 --out $ev
      # The 16x area, where its test inits exist (results/build-priors.sh plans them).
      ev=$r/evals/$mode-$seed-big.zarr
      [ -e "$out" ] && [ -e $r/inits-test-big.zarr ] && [ ! -e "$ev" ] && $DEX evaluate $out \
        --test-inits $r/inits-test-big.zarr --workspace big --episodes-per-object 10 --workers 2 --out $ev
    done
  done
done
exit 0

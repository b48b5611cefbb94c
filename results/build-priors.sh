#!/usr/bin/env bash
# The trained PointNets and planned inits that the runs under results/ used, per task:
#   results/build-priors.sh laptop toilet
# PointNet1 (functional-part segmentation) from dex gen-data + dex train-seg, the smallpn
# backbone from dex gen-data --kind pretrain + dex pretrain, then the grasp prior planned with
# that PointNet1 (not the ground-truth mask) for train placements (training starts) and test
# placements (the learning curve's and dex evaluate's episodes), in the normal and the 16x area.
# Datasets go to out/ (not committed); models and inits to results/TASK/ (committed, a few MB).
set -euo pipefail
cd "$(dirname "$0")/.."
DEX=${DEX:-.venv/bin/dex}
SEG_N=${SEG_N:-1500} SEG_TEST_N=${SEG_TEST_N:-240} SEG_MIN=${SEG_MIN:-8}
PRE_N=${PRE_N:-2000} PRE_TEST_N=${PRE_TEST_N:-320} PRE_EPOCHS=${PRE_EPOCHS:-10}
INITS_N=${INITS_N:-400} TEST_INITS_N=${TEST_INITS_N:-120}
for task in "$@"; do
  d=out/$task r=results/$task
  # The winning grasp, per task: pipeline.toml's plan_flags (the goal rule on toilet and laptop,
  # whose "grasped" needs the palm near the goal point; power wraps preferred on the bucket's bail;
  # the paper's camera rule elsewhere), so the pipeline and this script plan the same priors.
  read -r -a plan <<< "$(.venv/bin/python -c 'import sys, tomllib; print(tomllib.load(open("pipeline.toml", "rb"))["params"]["plan_flags"][sys.argv[1]])' "$task")"
  mkdir -p "$d" "$r"
  # The datasets are made only where the model they train is missing.
  if [ ! -e $r/seg.zarr ]; then
    [ -e $d/seg-train.zarr ] || $DEX gen-data --task $task --kind seg --split train --n $SEG_N --out $d/seg-train.zarr
    [ -e $d/seg-test.zarr ] || $DEX gen-data --task $task --kind seg --split test --n $SEG_TEST_N --out $d/seg-test.zarr
  fi
  [ -e $r/seg.zarr ] || $DEX train-seg $d/seg-train.zarr --val $d/seg-test.zarr --time-limit-min $SEG_MIN --threads 1 --out $r/seg.zarr
  [ -e $r/inits-train.zarr ] || $DEX plan-inits --task $task --split train --n $INITS_N --model $r/seg.zarr "${plan[@]}" --workers 2 --out $r/inits-train.zarr
  [ -e $r/inits-test.zarr ] || $DEX plan-inits --task $task --split test --n $TEST_INITS_N --model $r/seg.zarr "${plan[@]}" --workers 2 --out $r/inits-test.zarr
  # The same test placements drawn from the 16x area (the paper's hard setting; dex evaluate --workspace big).
  [ -e $r/inits-test-big.zarr ] || $DEX plan-inits --task $task --split test --n $TEST_INITS_N --big --model $r/seg.zarr "${plan[@]}" --workers 2 --out $r/inits-test-big.zarr
  if [ ! -e $r/backbone.zarr ]; then
    [ -e $d/pretrain-train.zarr ] || $DEX gen-data --task $task --kind pretrain --split train --n $PRE_N --out $d/pretrain-train.zarr
    [ -e $d/pretrain-test.zarr ] || $DEX gen-data --task $task --kind pretrain --split test --n $PRE_TEST_N --out $d/pretrain-test.zarr
  fi
  [ -e $r/backbone.zarr ] || $DEX pretrain $d/pretrain-train.zarr --val $d/pretrain-test.zarr --epochs $PRE_EPOCHS --threads 1 --out $r/backbone.zarr
done

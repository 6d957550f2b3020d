#!/usr/bin/env bash
# The IDM's oracle check per input set (issue 31, item 1): what must the inverse-dynamics model
# read to reach the expert's true goals on the paper's Table 4 tasks? Per task: a clean expert
# collection (DEMOS demonstrations, FlexiTac, 64x64 camera, the visible state), as in
# benchmarks/tables345_cpu.sh; per input set (INPUTS, each `camera[+touch][+proprio]`) one IDM
# trained with `tacbench wm train --model idm --preset cpu --idm-inputs ...`, then measured with
# the oracle goals (the expert's true frames k steps ahead) and random goals (the floor) over
# 3 seeds x EPS episodes. The small result files go to RESULTS/<task>/idm_<inputs>[_dart<noise>].json;
# runs, stores and logs stay in OUT. ACTION_NOISE > 0 collects DART-noised demonstrations (as Table 2's
# stores) into their own store. Resumable: finished collections, trainings and results are kept.
# Usage: bash benchmarks/investigations/idm_inputs.sh [OUT] [RESULTS] [EPS]
set -euo pipefail
OUT=${1:-runs/wm_idm}
RESULTS=${2:-benchmarks/results/worldmodels/idm_oracle}
EPS=${3:-10}
TASKS=${TASKS:-"peg_insertion usb_insertion plug_insertion gears_assembly bulb_assembly"}
INPUTS=${INPUTS:-"camera camera+touch camera+proprio camera+touch+proprio"}
DEMOS=${DEMOS:-100}
ACTION_NOISE=${ACTION_NOISE:-0}
export OMP_NUM_THREADS=1

suffix=$([ "$ACTION_NOISE" = 0 ] || echo "_dart$ACTION_NOISE")
for task in $TASKS; do
  dir=$OUT/$task
  mkdir -p "$dir" "$RESULTS/$task"
  data=$dir/data$suffix
  if [ ! -s "$data.collect.json" ]; then
    tacbench collect --task "$task" --sensor flexitac --episodes "$DEMOS" --workers 1 --action-noise "$ACTION_NOISE" \
      --env-option "camera_size=(64,64)" --env-option obs_state=True --out "$data" --no-progress \
      > "$data.collect.json" 2> "$data.collect.log"
  fi
  for inputs in $INPUTS; do
    res=$RESULTS/$task/idm_${inputs//+/_}$suffix.json
    [ -f "$res" ] && continue
    run=$dir/idm_${inputs//+/_}$suffix
    tacbench wm train --model idm --preset cpu --idm-inputs "${inputs//+/,}" --data "$data" --out "$run" \
      --device cpu --no-progress > "$run.train.log" 2>&1
    tacbench wm eval --idm "$run" --metrics clrs --clrs-goals oracle,random --episodes "$EPS" --seeds 3 \
      --out "$res" --no-progress > "$run.eval.log" 2>&1 || echo "wm eval $task $inputs failed (see $run.eval.log)" >&2
  done
done

#!/usr/bin/env bash
# First CPU Tables 3-5: smoke preset world models (visual_only, vt_concat, vt_crossattn) and the
# inverse-dynamics model on the Table 2 datasets, evaluated with FVD, CLRS and reachability gain
# (the Table 2 transformer policy as the proposal). Usage:
#   bash benchmarks/tables345_cpu.sh [TABLE2_DIR] [OUT_DIR] [EPISODES]
set -euo pipefail
T2=${1:-runs/table2}
OUT=${2:-runs/wm}
EPS=${3:-10}
TASKS=${TASKS:-"stack_cube peg_insertion"}
MODELS=${MODELS:-"visual_only vt_concat vt_crossattn"}
POLICY=${POLICY:-transformer}
export OMP_NUM_THREADS=1
mkdir -p "$OUT"

stream() {
  local task=$1 dir=$OUT/$1 data=$T2/$1/data
  mkdir -p "$dir"
  tacbench wm train --model idm --data "$data" --out "$dir/idm" --no-progress > "$dir/train_idm.log" 2>&1
  for m in $MODELS; do
    tacbench wm train --model "$m" --data "$data" --out "$dir/$m" --no-progress > "$dir/train_$m.log" 2>&1
  done
  while [ ! -f "$T2/$task/$POLICY/checkpoints/latest" ] || ! grep -q '"step": 2000' "$T2/$task/train_$POLICY.log" 2>/dev/null; do
    sleep 30  # the policy of Table 2 is still training
  done
  for m in $MODELS; do
    tacbench wm eval --model "$dir/$m" --idm "$dir/idm" --policy "$T2/$task/$POLICY" --episodes "$EPS" \
      --out "$dir/wm_eval_$m.json" --no-progress > "$dir/eval_$m.log" 2>&1
  done
}

pids=()
for t in $TASKS; do stream "$t" & pids+=($!); done
for pid in "${pids[@]}"; do wait "$pid"; done
tacbench report "$OUT" --out-md "$OUT/tables345.md" --out-csv "$OUT/tables345.csv"

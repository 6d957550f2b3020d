#!/usr/bin/env bash
# First CPU Table 2: smoke preset, two tasks, the four architectures, 3 evaluation seeds.
# Usage: bash benchmarks/table2_cpu.sh [OUT_DIR] [EPISODES_PER_SEED]
# Each task runs as its own stream (collect -> train x4 -> eval x4); the two streams run side by
# side, one torch thread each. Writes OUT/table2.md and OUT/table2.csv.
set -euo pipefail
OUT=${1:-runs/table2}
EPS=${2:-10}
DEMOS=${DEMOS:-50}
SENSOR=${SENSOR:-flexitac}
TASKS=${TASKS:-"stack_cube peg_insertion"}
POLICIES=${POLICIES:-"transformer early_fusion cp cma"}
export OMP_NUM_THREADS=1
mkdir -p "$OUT"

stream() {
  local task=$1 dir=$OUT/$1
  mkdir -p "$dir"
  tacbench collect --task "$task" --sensor "$SENSOR" --episodes "$DEMOS" --workers 1 \
    --env-option "camera_size=(64,64)" --out "$dir/data" --no-progress > "$dir/collect.log" 2>&1
  for p in $POLICIES; do
    tacbench train --policy "$p" --data "$dir/data" --preset smoke --out "$dir/$p" --device cpu \
      --no-progress > "$dir/train_$p.log" 2>&1
    tacbench eval --run "$dir/$p" --episodes "$EPS" --seeds 3 --video-episodes 1 \
      --out "$dir/eval_$p.json" --no-progress > "$dir/eval_$p.log" 2>&1
  done
}

pids=()
for t in $TASKS; do stream "$t" & pids+=($!); done
for pid in "${pids[@]}"; do wait "$pid"; done
tacbench report "$OUT"/*/eval_*.json --out-md "$OUT/table2.md" --out-csv "$OUT/table2.csv"
cat "$OUT/table2.md"

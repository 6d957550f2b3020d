#!/usr/bin/env bash
# GPU readiness in one prepared script (under 10 minutes on one GPU; run from the repository root
# on a machine with a CUDA build of torch installed, e.g. `pip install -e '.[train]' torch==<cuda build>`):
#   1. the torch tactile renderer on CUDA against the CPU (numpy) path, and its images/s;
#   2. the paper preset's training steps/s and inference latency per architecture (synthetic inputs);
#   3. a short paper-preset training on real data (5 GelSight Mini episodes, 224x224 camera).
# Usage: bash benchmarks/gpu_check.sh [OUT_DIR]   (default runs/gpu_check); figures go to OUT_DIR/*.jsonl
set -euo pipefail
OUT=${1:-runs/gpu_check}
mkdir -p "$OUT"
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.__version__, torch.cuda.get_device_name())"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
echo "== 1. tactile renderer on CUDA"
timeout 120 python benchmarks/gpu_check.py | tee "$OUT/render.jsonl"
echo "== 2. paper preset training steps/s (synthetic, batch 64)"
timeout 240 python benchmarks/bench_policies.py --preset paper --device cuda --steps 10 --sensor gelsight | tee "$OUT/paper_speed.jsonl"
echo "== 3. short paper training on collected data"
timeout 60 tacbench collect --task stack_cube --sensor gelsight_mini --episodes 5 --workers 4 --out "$OUT/data" --no-progress > "$OUT/collect.json"
timeout 150 tacbench train --policy early_fusion --preset paper --data "$OUT/data" --out "$OUT/run" --steps 200 \
  --device cuda --no-progress | tee "$OUT/train.json"
echo "done: $OUT"

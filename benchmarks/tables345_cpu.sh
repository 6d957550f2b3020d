#!/usr/bin/env bash
# CPU Tables 3-5 with the `cpu` world-model preset. Per task: a clean expert collection (DEMOS
# demonstrations, FlexiTac, 64x64 camera, the visible state for a state policy), the IDM and the
# three world models trained with `--preset cpu`. First the IDM alone is measured with oracle and
# random goals (its ceiling and floor on the task, wm_eval_idm.json; IDM_ONLY=1 stops there, to
# choose tasks before training world models). Each world model is then evaluated by `tacbench wm
# eval` over 3 seeds x EPS episodes: FVD (FVD_CLIPS held-out windows, with its bootstrap interval
# and real-vs-real floor), tactile FD, the phantom-contact metric and CLRS. With POLICY_ROOT set, the reachability
# gain uses POLICY_ROOT/TASK/POLICY (a `tacbench train` run, e.g. from `tacbench table2 run`) as the proposal,
# measured by a second evaluation per goal in R_GOALS into wm_eval_MODEL_reach[_GOAL].json (the
# report merges them); SIM_REACH=1 also measures R with the simulator as the predictor
# (wm_eval_simulator_reach[_GOAL].json, R's ceiling for that policy and planner; H = 8, the `cpu`
# world models' horizon).
# Resumable: finished collections are reopened, trainings resume or return at once, evaluations
# whose results file exists are skipped; rerun the same command in a later session to continue.
# Usage: bash benchmarks/tables345_cpu.sh [OUT_DIR] [EPISODES_PER_SEED]
set -euo pipefail
OUT=${1:-runs/wm_cpu}
EPS=${2:-10}
# The three tasks whose IDM passes its oracle check (gears_assembly's does not: RESULTS.md, session f).
TASKS=${TASKS:-"sliding_door_open pulling_door_open hinge_door_open"}
MODELS=${MODELS:-"vt_crossattn vt_concat visual_only"}
DEMOS=${DEMOS:-100}
# I3D costs about 1.1 s a clip on one loaded EPYC core and FVD runs it on three sets (real,
# imagined, the real floor): 128 clips keep an evaluation near 10 minutes; fvd_ci reports the spread.
FVD_CLIPS=${FVD_CLIPS:-128}
POLICY=${POLICY:-transformer_image}
POLICY_ROOT=${POLICY_ROOT:-}
# Goals for R: held_success (the paper's v*), progress (a sub-goal along the expert's path), final.
R_GOALS=${R_GOALS:-"held_success progress"}
goal_suffix() { [ "$1" = held_success ] || echo "_$1"; }
export OMP_NUM_THREADS=1
mkdir -p "$OUT"

for task in $TASKS; do
  dir=$OUT/$task
  mkdir -p "$dir"
  tacbench collect --task "$task" --sensor flexitac --episodes "$DEMOS" --workers 1 \
    --env-option "camera_size=(64,64)" --env-option obs_state=True --out "$dir/data" --no-progress \
    > "$dir/collect.json" 2> "$dir/collect.log"
  tacbench wm train --model idm --preset cpu --data "$dir/data" --out "$dir/idm" --device cpu --no-progress \
    > "$dir/train_idm.log" 2>&1
  if [ ! -f "$dir/wm_eval_idm.json" ]; then
    tacbench wm eval --idm "$dir/idm" --metrics clrs --clrs-goals oracle,random --episodes "$EPS" --seeds 3 \
      --out "$dir/wm_eval_idm.json" --no-progress > "$dir/eval_idm.log" 2>&1 \
      || echo "wm eval $task idm failed (see $dir/eval_idm.log)" >&2
  fi
  # R's ceiling (SIM_REACH=1; about an hour a task): the simulator itself ranks the policy's candidates.
  for goal in $R_GOALS; do
    res=$dir/wm_eval_simulator_reach$(goal_suffix "$goal").json
    if [ -n "${SIM_REACH:-}" ] && [ -n "$POLICY_ROOT" ] && [ -d "$POLICY_ROOT/$task/$POLICY" ] && [ ! -f "$res" ]; then
      tacbench wm eval --idm "$dir/idm" --predictor simulator --metrics reachability --horizon 8 --goal-frame "$goal" \
        --policy "$POLICY_ROOT/$task/$POLICY" --episodes "$EPS" --seeds 3 --out "$res" --no-progress \
        > "${res%.json}.log" 2>&1 || echo "wm eval $task simulator reachability ($goal) failed" >&2
    fi
  done
  [ -n "${IDM_ONLY:-}" ] && continue
  for m in $MODELS; do  # each model is evaluated as soon as it is trained
    tacbench wm train --model "$m" --preset cpu --data "$dir/data" --out "$dir/$m" --device cpu --no-progress \
      > "$dir/train_$m.log" 2>&1
    res=$dir/wm_eval_$m.json
    if [ ! -f "$res" ]; then
      tacbench wm eval --model "$dir/$m" --idm "$dir/idm" --metrics fvd,clrs --clrs-goals model --episodes "$EPS" \
        --seeds 3 --fvd-clips "$FVD_CLIPS" --out "$res" --no-progress > "$dir/eval_$m.log" 2>&1 \
        || echo "wm eval $task $m failed (see $dir/eval_$m.log)" >&2
    fi
    # The reachability gain (the slowest metric) in its own file per goal; the report merges them.
    for goal in $R_GOALS; do
      res=$dir/wm_eval_${m}_reach$(goal_suffix "$goal").json
      if [ -n "$POLICY_ROOT" ] && [ -d "$POLICY_ROOT/$task/$POLICY" ] && [ ! -f "$res" ]; then
        tacbench wm eval --model "$dir/$m" --metrics reachability --policy "$POLICY_ROOT/$task/$POLICY" \
          --goal-frame "$goal" --episodes "$EPS" --seeds 3 --out "$res" --no-progress > "${res%.json}.log" 2>&1 \
          || echo "wm eval $task $m reachability ($goal) failed (see ${res%.json}.log)" >&2
      fi
    done
  done
done
shopt -s nullglob
results=("$OUT"/*/wm_eval_*.json)
[ ${#results[@]} -gt 0 ] || { echo "no evaluations yet" >&2; exit 1; }
tacbench report "${results[@]}" --out-md "$OUT/tables345.md" --out-csv "$OUT/tables345.csv"
cat "$OUT/tables345.md"

#!/usr/bin/env bash
# Train the four RL methods of the paper concurrently (each run resumable with --resume).
#   scripts/train_all.sh STEPS [RUN_ROOT]
# Each run writes RUN_ROOT/<method>/ (checkpoints, curves.csv, evaluation.csv, tb/, policy.zip)
# and its log to RUN_ROOT/<method>.log. Re-running the script resumes every unfinished run.
set -euo pipefail
STEPS=${1:?usage: train_all.sh STEPS [RUN_ROOT]}
ROOT=${2:-runs}
shift $(( $# > 1 ? 2 : 1 )) || true
mkdir -p "$ROOT"
for m in ours ours-no-cbf thakkar e2e; do
  extra=()
  if [ -f "$ROOT/$m/checkpoints/latest.json" ]; then extra+=(--resume); fi
  nohup mjrace train --method "$m" --steps "$STEPS" --out "$ROOT/$m" --no-progress "${extra[@]}" "$@" \
    > "$ROOT/$m.log" 2>&1 &
  echo "$m: pid $!"
done

#!/usr/bin/env bash
# Train the addition and the deletion model at the same time, one core each, in the background.
#
#   training/train_both.sh DATA_DIR MINUTES RUNS_DIR --total-tokens N [extra train.py args...]
#
# DATA_DIR holds train/ and val/ (each a `meshpad dataset` directory). On this two-core machine
# one thread per model beats two threads per model run one after the other: decode-sized and
# training-sized ops scale poorly past one thread, and neither job waits for the other. Logs go
# to RUNS_DIR/{addition,deletion}/train.log. MINUTES is this working period; add --resume to the
# same command to continue both runs in the next one (each run's schedule is in its checkpoint).
set -euo pipefail
data=${1:?usage: train_both.sh DATA_DIR MINUTES RUNS_DIR --total-tokens N [train.py args...]}
minutes=${2:-60}
runs=${3:-runs}
shift $(( $# < 3 ? $# : 3 ))
here=$(cd "$(dirname "$0")" && pwd)
for model in addition deletion; do
  mkdir -p "$runs/$model"
  nohup python3 "$here/train.py" --model "$model" --data "$data/train" --val "$data/val" \
    --out "$runs/$model" --time-budget-min "$minutes" --threads 1 "$@" \
    >> "$runs/$model/train.log" 2>&1 &
  echo "$model: pid $! log $runs/$model/train.log"
done

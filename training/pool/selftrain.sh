#!/usr/bin/env bash
# Best-of-N self-training, one round, in the background: the pools' best candidates as
# training data (`meshpad pool-dataset`), a short fine-tune of the shipped addition model on
# them (`train.py --init-from`), then the shipped recipe's generation on 100 val samples with
# the new model, ready to pair against the shipped model's report (training/pool/paired.py).
#
#   RUN=/work/state/selftrain/best bash training/pool/selftrain.sh POOL.jsonl [POOL.jsonl ...]
#   EXPORT_ARGS="--with-truth" EPOCHS=3 LR=1e-4 ... (see below)
#
# State lives in $RUN (data/, train/, val-eval/ and a log); rerun it after a stop and train.py
# resumes, the export and the eval are redone only when missing.
set -euo pipefail

repo="$(cd "$(dirname "$0")/../.." && pwd)"
RUN="${RUN:?set RUN to the state directory of the round}"
BIN="${BIN:-$repo/target/release/meshpad}"
MODELS="${MODELS:-$repo/models}"
VAL="${VAL:-$RUN/../val}"
EPOCHS="${EPOCHS:-3}"
LR="${LR:-1e-4}"
THREADS="${THREADS:-2}"
MINUTES="${MINUTES:-90}"
EXPORT_ARGS="${EXPORT_ARGS:-}"
HOLD="${HOLD:-silhouette:2}"
[[ $# -ge 1 ]] || { echo "usage: RUN=DIR $0 POOL.jsonl..." >&2; exit 2; }

mkdir -p "$RUN"
exec > >(tee -a "$RUN/selftrain.log") 2>&1
echo "== $(date -u +%FT%TZ) round in $RUN (commit $(git -C "$repo" rev-parse --short HEAD))"

if [[ ! -f "$VAL/manifest.json" ]]; then
    nice "$BIN" dataset --split val --count 256 --seed 2 --out "$VAL" --threads 1
fi
if [[ ! -f "$RUN/data/manifest.json" ]]; then
    # shellcheck disable=SC2086
    nice "$BIN" pool-dataset "$@" --out "$RUN/data" --models "$MODELS" --threads 1 $EXPORT_ARGS
fi
supervised=$(python3 -c "
import json, sys
sys.path.insert(0, '$repo/training')
import numpy as np, shards
s = shards.Shards.load('$RUN/data')
print(int((np.diff(s.target[1]) + 1).sum()))")
total=$((supervised * EPOCHS))
echo "== $supervised supervised tokens a pass, $EPOCHS passes: $total"

train_args=(--model addition --data "$RUN/data" --val "$VAL" --out "$RUN/train"
    --time-budget-min "$MINUTES" --threads "$THREADS" --val-samples 256)
if [[ -f "$RUN/train/checkpoint.pt" ]]; then
    nice python3 "$repo/training/train.py" "${train_args[@]}" --resume
else
    nice python3 "$repo/training/train.py" "${train_args[@]}" --init-from "$MODELS/addition" \
        --total-tokens "$total" --lr "$LR" --warmup-tokens $((total / 20)) --no-curriculum
fi
[[ -f "$RUN/train/export/model.safetensors" ]] || { echo "no export yet: run again to resume"; exit 0; }

models="$RUN/models"
mkdir -p "$models"
rm -rf "$models/addition"
cp -r "$RUN/train/export" "$models/addition"
ln -sfn "$(cd "$MODELS" && pwd)/deletion" "$models/deletion"
if [[ ! -f "$RUN/val-eval/report.json" ]]; then
    nice "$BIN" eval --split val --json --limit 100 --generation-only --hold "$HOLD" \
        --models "$models" --out "$RUN/val-eval" --threads "$THREADS" -q > "$RUN/val-eval.log" 2>&1
fi
echo "== $(date -u +%FT%TZ) done: $RUN/val-eval/report.json"

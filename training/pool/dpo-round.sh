#!/usr/bin/env bash
# One preference (DPO) round, in the background: best-vs-worst pairs from the pools
# (`meshpad pool-dataset --pairs`), DPO from $INIT (its frozen copy is the reference), then
# the shipped recipe's generation on 100 val samples with the new model, ready to pair against
# the shipped model's report (training/pool/paired.py).
#
#   RUN=/work/state/selftrain/dpo2 INIT=DIR bash training/pool/dpo-round.sh POOL.jsonl [...]
#   EPOCHS=1 LR=2e-5 BETA=0.1 ... (see below)
#
# State lives in $RUN (data/, train/, models/, val-eval/ and a log); rerun it after a stop and
# dpo.py resumes from its checkpoint, the export and the eval are redone only when missing.
set -euo pipefail

repo="$(cd "$(dirname "$0")/../.." && pwd)"
RUN="${RUN:?set RUN to the state directory of the round}"
BIN="${BIN:-$repo/target/release/meshpad}"
MODELS="${MODELS:-$repo/models}"
INIT="${INIT:-$MODELS/addition}"
EPOCHS="${EPOCHS:-1}"
LR="${LR:-2e-5}"
BETA="${BETA:-0.1}"
THREADS="${THREADS:-2}"
HOLD="${HOLD:-silhouette:2}"
LIMIT="${LIMIT:-100}"
[[ $# -ge 1 ]] || { echo "usage: RUN=DIR $0 POOL.jsonl..." >&2; exit 2; }

mkdir -p "$RUN"
exec > >(tee -a "$RUN/round.log") 2>&1
echo "== $(date -u +%FT%TZ) DPO round in $RUN from $INIT (commit $(git -C "$repo" rev-parse --short HEAD))"

if [[ ! -f "$RUN/data/manifest.json" ]]; then
    nice "$BIN" pool-dataset "$@" --out "$RUN/data" --models "$MODELS" --threads 1 --pairs
fi
if [[ ! -f "$RUN/train/export/model.safetensors" ]]; then
    nice python3 "$repo/training/pool/dpo.py" --pairs "$RUN/data" --init-from "$INIT" \
        --out "$RUN/train" --epochs "$EPOCHS" --lr "$LR" --beta "$BETA" --threads "$THREADS"
fi

models="$RUN/models"
mkdir -p "$models"
rm -rf "$models/addition"
cp -r "$RUN/train/export" "$models/addition"
ln -sfn "$(cd "$MODELS" && pwd)/deletion" "$models/deletion"
if [[ ! -f "$RUN/val-eval/report.json" ]]; then
    nice "$BIN" eval --split val --json --limit "$LIMIT" --generation-only --hold "$HOLD" \
        --models "$models" --out "$RUN/val-eval" --threads "$THREADS" -q > "$RUN/val-eval.log" 2>&1
fi
echo "== $(date -u +%FT%TZ) done: $RUN/val-eval/report.json"

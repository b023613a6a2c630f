#!/usr/bin/env bash
# After the GPU run (training/gpu/README.md): lands each returned model into models/<kind> only
# if its validation loss beats the shipped model's (a deletion model: and its tuned vertex F1 is
# at least the shipped one's), and regenerates its model card.
#
#   training/gpu/land.sh FILES_DIR      FILES_DIR: the device reply's files_at (summary.json,
#                                       logs.tar.gz, addition/, deletion/)
#   LAND_CPU_VAL=1  measure before/after again here on the CPU even where the run's own figures
#                   apply (they apply when they were measured on exactly the shipped file and the
#                   returned one: sha256; otherwise, e.g. after a killed run, this happens anyway)
#   LAND_EVAL=1     also run the evaluation (test and test-novel, as README.md's commands) and
#                   refresh the landed cards' evaluation tables; otherwise the commands are printed
#   MESHPAD_BIN     the meshpad binary (default target/release/meshpad)
#   LAND_TUNE_LIMIT val samples for the deletion threshold (default 256, as the shipped one)
#
# Work files go to runs/gpu-land/ (ignored). Nothing is committed.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT"
F=$(cd "${1:?usage: training/gpu/land.sh FILES_DIR}" && pwd)
BIN=${MESHPAD_BIN:-target/release/meshpad}
[ -x "$BIN" ] || { echo "no $BIN (cargo build --release -p meshpad-cli, or MESHPAD_BIN=...)" >&2; exit 1; }
[ -f "$F/summary.json" ] || { echo "$F/summary.json missing" >&2; exit 1; }
L=runs/gpu-land
rm -rf "$L"
mkdir -p "$L"
[ -f "$F/logs.tar.gz" ] && tar xzf "$F/logs.tar.gz" -C "$L"
TOOLS="python3 training/gpu/gpu_tools.py"
cpu=()
[ "${LAND_CPU_VAL:-0}" = 1 ] && cpu=(--cpu)
landed=()
for kind in addition deletion; do
  if [ ! -f "$F/$kind/model.safetensors" ]; then echo "$kind: no model returned"; continue; fi
  R=$L/run-$kind
  if [ ! -f "$R/summary.json" ]; then
    # a run killed before its period ended: no summary.json, so no model card from it
    echo "$kind: the run wrote no summary.json (killed?): not landed automatically; its" \
         "last checkpoint's export is $F/$kind"
    continue
  fi
  mkdir -p "$R/export"
  cp "$F/$kind/config.json" "$F/$kind/model.safetensors" "$R/export/"
  chmod 644 "$R/export/"*
  $TOOLS compare "$kind" "$F" "$L" --bin "$BIN" "${cpu[@]}" --out "$L/compare-$kind.json" > /dev/null
  read -r improved text < <(python3 -c "
import json, sys
c = json.load(open(sys.argv[1]))
print(int(c['improved']), f\"val {c['key']} {c['before']:.5f} (shipped) -> {c['after']:.5f} (new); {c['basis']}\")
" "$L/compare-$kind.json")
  echo "$kind: $text"
  if [ "$improved" != 1 ]; then echo "$kind: NOT landed (no better than the shipped model)"; continue; fi
  if [ "$kind" = deletion ]; then
    # the warm start's config has the default threshold: tune it as the shipped one was, and
    # land only if the tuned vertex F1 is at least the shipped model's on the same samples
    "$BIN" dataset --split val --count 256 --seed 2 --no-augment --scratch-fraction 0 \
      --out "$L/val-del-tune" > /dev/null
    TL=${LAND_TUNE_LIMIT:-256}
    python3 training/tune_threshold.py "models/deletion" --data "$L/val-del-tune" --limit "$TL" \
      --threads "$(nproc)" > "$L/tune-shipped.log"
    grep '^{' "$L/tune-shipped.log" | tail -1 > "$L/threshold-shipped.json"
    python3 training/tune_threshold.py "$R/export" --data "$L/val-del-tune" --limit "$TL" \
      --threads "$(nproc)" --write > "$L/tune.log"
    grep '^{' "$L/tune.log" | tail -1 > "$R/threshold.json"
    read -r f1ok f1text < <(python3 -c "
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
print(int(b['val_vertex_f1'] >= a['val_vertex_f1']), f\"tuned vertex F1 {a['val_vertex_f1']} (shipped, threshold {a['best_threshold']}) -> {b['val_vertex_f1']} (new, threshold {b['best_threshold']}) on $TL clean edit val samples\")
" "$L/threshold-shipped.json" "$R/threshold.json")
    echo "deletion: $f1text"
    if [ "$f1ok" != 1 ]; then echo "deletion: NOT landed (vertex F1 below the shipped model's)"; continue; fi
  fi
  note=$($TOOLS note "$kind" "$F" "$L")
  python3 training/model_card.py "$R" "models/$kind" --data-note "$note"
  chmod 644 "models/$kind/"*
  landed+=("$kind")
done
if [ ${#landed[@]} -eq 0 ]; then echo "nothing landed"; exit 0; fi
echo "landed: ${landed[*]} (models/<kind>: weights, config, loss.png, MODEL_CARD.md without its evaluation table)"
evals=(
  "$BIN eval --split test --json --limit 30 --addition-limit 100 --out eval-report --threads $(nproc)"
  "$BIN eval --split test-novel --json --limit 30 --addition-limit 100 --out eval-report-novel --threads $(nproc)"
)
cards=()
for kind in "${landed[@]}"; do
  cards+=("python3 training/model_card.py $L/run-$kind models/$kind --data-note \"\$($TOOLS note $kind $F $L)\" --report eval-report/report.json")
done
if [ "${LAND_EVAL:-0}" = 1 ]; then
  for c in "${evals[@]}"; do echo "+ $c"; $c > /dev/null; done
  for kind in "${landed[@]}"; do
    python3 training/model_card.py "$L/run-$kind" "models/$kind" \
      --data-note "$($TOOLS note "$kind" "$F" "$L")" --report eval-report/report.json
  done
else
  echo "next: the evaluation on the new weights, then the cards with it:"
  printf '  %s\n' "${evals[@]}" "${cards[@]}"
fi
echo "then: git add models/ eval-report/ eval-report-novel/ and update the figures README.md quotes"

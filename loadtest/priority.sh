#!/usr/bin/env bash
# The priority figures of docs/performance.md: one interactive client editing alone, then the
# same client beside a storm of batch clients, against the same three services in one run.
#
#   cargo build --release -p meshpad-cli -p meshpad-addition -p meshpad-deletion \
#       -p meshpad-orchestrator -p meshpad-loadtest
#   bash loadtest/priority.sh OUT_DIR [SECONDS_PER_PHASE] [BATCH_CLIENTS] [BIN_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: priority.sh OUT_DIR [SECONDS_PER_PHASE] [BATCH_CLIENTS] [BIN_DIR]}
secs=${2:-60}
batch=${3:-16}
bin=${4:-target/release}
mkdir -p "$out"
pids=()
stop() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; pids=(); }
trap stop EXIT

# Batch and interactive tenants by token, as the deploy manifests run it.
itok=interactive-$RANDOM$RANDOM
btok=batch-$RANDOM$RANDOM
hash() { printf '%s' "$1" | sha256sum | cut -d' ' -f1; }
printf 'artists %s\nfarm %s batch-only\n' "$(hash "$itok")" "$(hash "$btok")" >"$out/tenants"

RUST_LOG=warn $bin/meshpad-addition --listen 127.0.0.1:50071 >"$out/addition.log" 2>&1 &
pids+=($!)
RUST_LOG=warn $bin/meshpad-deletion --listen 127.0.0.1:50072 >"$out/deletion.log" 2>&1 &
pids+=($!)
RUST_LOG=warn $bin/meshpad-orchestrator --listen 127.0.0.1:50070 \
  --addition http://127.0.0.1:50071 --deletion http://127.0.0.1:50072 \
  --tenants "$out/tenants" "${@:5}" >"$out/orchestrator.log" 2>&1 &
pids+=($!)
for _ in $(seq 300); do
  $bin/meshpad health --server http://127.0.0.1:50070 --timeout 1 >/dev/null 2>&1 && break
  sleep 0.5
done

lt() { $bin/meshpad-loadtest --target http://127.0.0.1:50070 --json "$@"; }
lscpu | grep -E '^Model name|^CPU\(s\)|^Flags' | sed 's/^Flags:.*avx512f.*/Flags: ... avx512f .../' >"$out/cpu.txt"
git rev-parse --short HEAD >"$out/commit.txt"

echo "== interactive Edit alone, ${secs} s" >&2
lt --token "$itok" --mix edit=1 --concurrency 1 --duration "$secs" >"$out/alone.json"

echo "== interactive Edit beside $batch batch clients, ${secs} s" >&2
# Batch calls get a batch job's deadline (meshpad batch: 600 s), not an artist's 30 s: they
# are meant to wait behind interactive work.
lt --token "$btok" --priority batch --mix generate=1,edit=1 --concurrency "$batch" \
  --deadline-ms 300000 --duration "$((secs + 20))" >"$out/storm-batch.json" &
storm=$!
sleep 10   # the storm is under way
lt --token "$itok" --mix edit=1 --concurrency 1 --duration "$secs" >"$out/storm-interactive.json"
wait "$storm"
echo "wrote $out" >&2

#!/usr/bin/env bash
# Starts (or resumes) a candidate pool in the background: `meshpad pool` on the training split
# with the shipped settings, niced, one JSONL line per item in $POOL_DIR. Running it again
# while the pool runs does nothing; after it stopped (killed, machine restarted) it goes on
# where it stopped.
#
# The first start pins the generator: the release binary and models/ are copied into
# $POOL_DIR, so every item of a pool comes from one model and one recipe, whatever is rebuilt
# or trained meanwhile. To pool another model, use another POOL_DIR.
#
#   bash training/pool/run.sh            # then: cat /work/state/pool/progress.json
#   POOL_DIR=... THREADS=1 COUNT=20000 CANDIDATES=8 SHARD=0/1 bash training/pool/run.sh
set -euo pipefail

repo="$(cd "$(dirname "$0")/../.." && pwd)"
POOL_DIR="${POOL_DIR:-/work/state/pool}"
THREADS="${THREADS:-1}"
COUNT="${COUNT:-20000}"
START="${START:-0}"
CANDIDATES="${CANDIDATES:-8}"
SHARD="${SHARD:-0/1}"
MODELS="${MODELS:-$repo/models}"
BIN="${BIN:-$repo/target/release/meshpad}"

mkdir -p "$POOL_DIR"
pidfile="$POOL_DIR/pool-${SHARD/\//-of-}.pid"
if [[ -f "$pidfile" ]] && kill -0 "$(cat "$pidfile")" 2>/dev/null; then
    echo "pool already running (pid $(cat "$pidfile")); progress in $POOL_DIR"
    exit 0
fi

if [[ ! -x "$POOL_DIR/bin/meshpad" ]]; then
    [[ -x "$BIN" ]] || { echo "no $BIN: cargo build --release -p meshpad-cli" >&2; exit 1; }
    mkdir -p "$POOL_DIR/bin"
    cp "$BIN" "$POOL_DIR/bin/meshpad"
    rm -rf "$POOL_DIR/models"
    cp -r "$MODELS" "$POOL_DIR/models"
    {
        echo "{"
        echo "  \"started\": \"$(date -u +%FT%TZ)\","
        echo "  \"commit\": \"$(git -C "$repo" rev-parse HEAD)\","
        echo "  \"worktree_dirty\": $(git -C "$repo" diff --quiet && echo false || echo true),"
        echo "  \"binary_sha256\": \"$(sha256sum "$POOL_DIR/bin/meshpad" | cut -d' ' -f1)\","
        echo "  \"addition_sha256\": \"$(sha256sum "$POOL_DIR"/models/addition/*.safetensors | head -1 | cut -d' ' -f1)\","
        echo "  \"candidates\": $CANDIDATES,"
        echo "  \"cpu\": \"$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)\""
        echo "}"
    } > "$POOL_DIR/pool.json"
fi

cd "$POOL_DIR"
nohup nice -n 10 "$POOL_DIR/bin/meshpad" pool \
    --models "$POOL_DIR/models" --out "$POOL_DIR" --shard "$SHARD" \
    --start "$START" --count "$COUNT" --candidates "$CANDIDATES" --threads "$THREADS" \
    >> "$POOL_DIR/pool.log" 2>&1 &
echo $! > "$pidfile"
echo "pool started (pid $!): log $POOL_DIR/pool.log, progress $POOL_DIR/progress.json"

#!/usr/bin/env bash
# The load-test figures of docs/performance.md: the three release services as separate
# processes on loopback, meshpad-loadtest closed loop at 1, 4 and 16 clients, then an overload
# run against an orchestrator with a small admission bound, with each process's peak memory.
#
#   cargo build --release -p meshpad-cli -p meshpad-addition -p meshpad-deletion \
#       -p meshpad-orchestrator -p meshpad-loadtest
#   bash loadtest/measure.sh OUT_DIR [SECONDS_PER_RUN]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: measure.sh OUT_DIR [SECONDS_PER_RUN]}
secs=${2:-60}
mkdir -p "$out"
bin=target/release
pids=()
stop() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; pids=(); }
trap stop EXIT

# The peak resident memory of a process, MiB.
peak() { awk '/VmHWM/ {printf "%.0f", $2 / 1024}' "/proc/$1/status"; }
# The three services' peaks as JSON (pids in start order).
peaks() {
  printf '{"addition": %s, "deletion": %s, "orchestrator": %s}\n' \
    "$(peak "${pids[0]}")" "$(peak "${pids[1]}")" "$(peak "${pids[2]}")"
}

# start ORCHESTRATOR_FLAGS...: the three services; waits until the orchestrator serves.
start() {
  RUST_LOG=warn $bin/meshpad-addition --listen 127.0.0.1:50061 >"$out/addition.log" 2>&1 &
  pids+=($!)
  RUST_LOG=warn $bin/meshpad-deletion --listen 127.0.0.1:50062 >"$out/deletion.log" 2>&1 &
  pids+=($!)
  RUST_LOG=warn $bin/meshpad-orchestrator --listen 127.0.0.1:50060 \
    --addition http://127.0.0.1:50061 --deletion http://127.0.0.1:50062 "$@" \
    >"$out/orchestrator.log" 2>&1 &
  pids+=($!)
  for _ in $(seq 300); do
    $bin/meshpad health --server http://127.0.0.1:50060 --timeout 1 >/dev/null 2>&1 && return 0
    sleep 0.5
  done
  echo "the services did not come up; see $out/*.log" >&2
  return 1
}

lt() { $bin/meshpad-loadtest --target http://127.0.0.1:50060 --mix generate=1,edit=1,render=1 "$@"; }

lscpu | grep -E '^Model name|^CPU\(s\)' >"$out/cpu.txt"
git rev-parse --short HEAD >"$out/commit.txt"

start
for c in 1 4 16; do
  echo "== concurrency $c, ${secs} s" >&2
  lt --concurrency "$c" --duration "$secs" --json >"$out/closed-c$c.json"
done
peaks >"$out/closed-peak-rss-mib.json"
stop

# Overload: two running and two waiting at the orchestrator. First arrivals at a fixed rate
# well past what it serves (open loop: the share refused is the excess), then 32 clients that
# retry at once whenever refused (closed loop: a storm of refusals).
start --max-concurrent 2 --max-queue 2
echo "== overload: 8 req/s open loop against --max-concurrent 2 --max-queue 2, ${secs} s" >&2
lt --rate 8 --concurrency 8 --duration "$secs" --json >"$out/overload-rate8.json"
echo "== overload: 32 clients closed loop, ${secs} s" >&2
lt --concurrency 32 --duration "$secs" --json >"$out/overload-c32.json"
peaks >"$out/overload-peak-rss-mib.json"
stop
echo "wrote $out" >&2

#!/usr/bin/env bash
# The CPU paths side by side on the shipped models: `bash docs/measure/isa_bench.sh OUT` from
# the repository root, after `cargo build --release -p meshpad-cli`, on a quiet machine.
# Every figure is a ratio to the f32 AVX-512 path with the f16 cache timed in the same rounds
# (`--compare-isa avx512 --compare-kv f16`):
# 1. `meshpad bench`: batch 1 and 8, and batch 8 at the requests' contexts, per KV cache.
# 2. `meshpad bench --requests` (the README chair, the sphereWithHole draw and add), with the
#    f16 and the bf16 cache.
set -euo pipefail
out=${1:?output folder}
bin=./target/release/meshpad
cmp=(--compare-isa avx512 --compare-kv f16)
mkdir -p "$out"
for kv in f16 bf16 i8; do
  "$bin" bench --json --threads 2 --repeat 9 --kv "$kv" "${cmp[@]}" > "$out/bench-kv-$kv.json"
done
for kv in f16 bf16; do
  "$bin" bench --json --threads 2 --repeat 3 --requests --request-repeat 5 --kv "$kv" "${cmp[@]}" \
    > "$out/requests-kv-$kv.json"
done
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
for kv in ["f16", "bf16", "i8"]:
    d = json.load(open(f"{out}/bench-kv-{kv}.json"))
    print(d["backend"], "vs", d["compare_backend"], "| roof", d["roof_gflops"], "vs",
          d["compare_roof_gflops"], "GFLOP/s | batch 1", f'{d["tokens_per_s_vs_compare"]}x',
          "| batch 8", f'{d["batch8_vs_compare"]}x', "| gemm GFLOP/s", d["gemm_gflops_batch8"])
    for c in d["batch8_at_contexts"]:
        print("   batch 8 at position", c["mean_position"], f'{c["vs_compare"]}x')
for kv in ["f16", "bf16"]:
    d = json.load(open(f"{out}/requests-kv-{kv}.json"))
    for req in ["chair_generate", "sphere_draw", "sphere_add"]:
        r, c = d[req], d[req]["compare"]
        print(d["backend"], req, "tokens", r["tokens"], "vs", c["tokens"], "| wall",
              f'{c["wall_speedup"]}x', "| decode rate", f'{c["decode_rate_speedup"]}x',
              "| decode / batch 8 at its own context",
              r["batch8_at_own_context"].get("request_decode_over_it"))
PY

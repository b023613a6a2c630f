#!/usr/bin/env bash
# Val CD of the shipped recipe on two CPU ISAs (MESHPAD_CPU_ISA), 100 samples, paired per
# sample: `bash docs/measure/isa_val.sh MESHPAD OUT [BASE_ISA] [ISA]` (default avx512 against
# avx512-bf16). Run from the repository root; each eval writes OUT/<isa>/report.json.
set -euo pipefail
bin=${1:?meshpad binary}
out=${2:?output folder}
base=${3:-avx512}
isa=${4:-avx512-bf16}
for i in "$base" "$isa"; do
  if [ ! -f "$out/$i/report.json" ]; then
    MESHPAD_CPU_ISA=$i "$bin" eval --split val --json --limit 100 --generation-only \
      --threads 2 --out "$out/$i" > "$out/$i.log" 2>&1
  fi
done
python3 training/pool/paired.py --reports "$out/$base/report.json" "$out/$isa/report.json" \
  --field cd_1e3

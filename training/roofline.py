"""Roofline of the machine the engine runs on, measured with PyTorch on N threads.

Prints one JSON object: fp32 GEMM GFLOP/s (2048^3), bf16 GEMM GFLOP/s (512^3, what PyTorch
reaches with bf16 inputs: AMX where the CPU has it), and the bandwidth of an fp32 matrix-vector
product over a 16 MiB matrix (the weight stream of batch-1 decoding), each the best of
several timed repeats. The engine's README quotes these figures as the machine's limits.

    python3 training/roofline.py --threads 2
"""

import argparse
import json
import time

import torch


def best_seconds(fn, repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    out = {"threads": args.threads, "torch": torch.__version__,
           "cpu_capability": torch.backends.cpu.get_cpu_capability()}
    # bf16 at 512^3: without AMX or AVX512-BF16 PyTorch emulates it at ~1 GFLOP/s, and
    # 2048^3 would take minutes.
    for name, dtype, n in (("fp32_gemm_gflops", torch.float32, 2048),
                           ("bf16_gemm_gflops", torch.bfloat16, 512)):
        a = torch.randn(n, n).to(dtype)
        b = torch.randn(n, n).to(dtype)
        s = best_seconds(lambda: torch.mm(a, b), args.repeats)
        out[name] = round(2 * n**3 / s / 1e9, 1)
    rows, cols = 2048, 2048  # 16 MiB of fp32
    w = torch.randn(rows, cols)
    x = torch.randn(cols)
    s = best_seconds(lambda: torch.mv(w, x), 10 * args.repeats)
    out["fp32_gemv_16mib_gbs"] = round(rows * cols * 4 / s / 1e9, 1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

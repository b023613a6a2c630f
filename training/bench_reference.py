"""PyTorch reference decode speed, for ``meshpad bench --with-reference``.

    python3 training/bench_reference.py MODEL_DIR [--threads 2] [--tokens 300] [--sketch PNG|NPY]
        [--view AZ,EL]
    python3 training/bench_reference.py --random-init DIR [--model addition|deletion] [--seed 0]

Runs the addition model of MODEL_DIR (``config.json`` + ``model.safetensors``, F32/BF16/F16) with a
KV cache, batch 1, one token per step, greedy, over the first ``--tokens`` generated tokens from a
random (or given) sketch and an empty kept mesh, after a warm-up run. The sketch is seen from
``--view`` (azimuth, elevation in degrees; default ``-45,30``, the top-front-left evaluation
view, as in ``meshpad bench``): a camera-conditioned model (``view_features`` 8, schema 2) gets
its view features in the prefill, like the engine. No grammar mask; decoding
never stops early: when the argmax is ``eos`` the argmax of the other tokens is taken instead
(the count is reported as ``eos_overridden``). The timed span is the decode loop (prefill of
sketch prefix + bos is excluded and reported as ``prefill_ms``). Prints one JSON line, e.g.
``{"reference_tokens_per_s": 312.5, "threads": 2, "dtype": "BF16", ..., "view": [-45.0, 30.0]}``.

By default the weights are upcast to F32 whatever the file's dtype: on this machine PyTorch's
batch-1 decode is about 4x slower in BF16 than in F32 (its bf16 GEMV path does not pay at M = 1),
and the reference should be PyTorch at its best. ``--compute-dtype bf16|f16`` runs in that dtype.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# Before torch loads OpenMP: on a machine shared with other jobs, spinning worker threads fight
# the neighbours for the cores; measured here under load, PASSIVE made 2-thread decode several
# times faster (decode: 80 -> 460 tokens/s) and costs nothing measurable when the machine is idle.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import meshpad_model as mm  # noqa: E402

NAMES = {torch.float32: "F32", torch.bfloat16: "BF16", torch.float16: "F16"}
COMPUTE = {"f32": torch.float32, "bf16": torch.bfloat16, "f16": torch.float16}


def file_dtype(model_dir: Path) -> torch.dtype:
    from safetensors import safe_open

    with safe_open(str(model_dir / "model.safetensors"), framework="pt") as f:
        return f.get_tensor(next(iter(f.keys()))).dtype


def load_sketch(path, size: int, seed: int) -> torch.Tensor:
    """``[2, S, S]`` bitmap: a ``.npy`` array, a PNG (dark = kept, red = edit), or random strokes."""
    if path is None:
        from synth_data import random_sketch_bits

        return torch.from_numpy(random_sketch_bits(np.random.default_rng(seed), size).astype(
            np.float32))
    p = Path(path)
    if p.suffix == ".npy":
        a = np.load(p).astype(np.float32)
    else:
        import matplotlib.image as mpimg

        img = mpimg.imread(p)[..., :3].astype(np.float32)
        if img.max() > 1.0:
            img = img / 255.0
        red = (img[..., 0] > 0.5) & (img[..., 1] < 0.5)
        dark = img.mean(-1) < 0.5
        a = np.stack([dark & ~red, red]).astype(np.float32)
    if a.shape != (2, size, size):
        raise SystemExit(f"sketch must be [2, {size}, {size}], got {list(a.shape)}")
    return torch.from_numpy(a)


def parse_view(text: str) -> tuple:
    """``"AZ,EL"`` (degrees) -> ``(azimuth, elevation)`` floats, both finite."""
    try:
        az, el = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--view wants AZ,EL in degrees, got {text!r}") from None
    if not (np.isfinite(az) and np.isfinite(el)):
        raise argparse.ArgumentTypeError(f"--view angles must be finite, got {text!r}")
    return az, el


def view_tensor(model: mm.AdditionModel, view) -> torch.Tensor | None:
    """``[1, 8]`` view features for a camera-conditioned model, else ``None``."""
    if not model.cfg.view_features:
        return None
    return torch.from_numpy(mm.view_features([view]))


@torch.inference_mode()
def decode(model: mm.AdditionModel, bitmap: torch.Tensor, n_tokens: int, dtype, view=None):
    """Greedy one-token-per-step decode of ``n_tokens``; returns (prefill_s, decode_s, eos_over).

    ``view``: ``[1, 8]`` view features (or ``None`` for a model without camera conditioning).
    """
    cache = model.new_cache(n_tokens + 1)
    t0 = time.perf_counter()
    h = model.prefill(bitmap[None].to(dtype), [], cache, view)
    logits = model.head(h)[0]
    t1 = time.perf_counter()
    tracker = mm.RunTracker()
    tracker.push(mm.BOS)
    one = torch.ones(1, 1, dtype=torch.long)
    eos_over = 0
    for _ in range(n_tokens):
        tok = int(torch.argmax(logits))
        if tok == mm.EOS:
            logits = logits.clone()
            logits[mm.EOS] = float("-inf")
            tok = int(torch.argmax(logits))
            eos_over += 1
        run = tracker.push(tok)
        h = model.step(cache, torch.tensor([[tok]]), torch.tensor([[run]]), one)
        logits = model.head(h[0, -1])
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, eos_over


def bench(a) -> dict:
    d = Path(a.model_dir)
    torch.set_num_threads(a.threads)
    fdt = file_dtype(d)
    if a.compute_dtype != "auto":
        cdt = COMPUTE[a.compute_dtype]
    else:
        cdt = torch.float32  # PyTorch's fastest batch-1 CPU path for every file dtype
    model = mm.load_model_dir(d, dtype=cdt)
    if not isinstance(model, mm.AdditionModel):
        raise SystemExit(f"{d} is not an addition model")
    if a.tokens + 1 > model.cfg.max_seq_len:
        raise SystemExit("--tokens exceeds max_seq_len")
    bitmap = load_sketch(a.sketch, model.cfg.image_size, a.seed)
    vf = view_tensor(model, a.view)
    decode(model, bitmap, min(a.warmup, a.tokens), cdt, vf)
    prefill_s, decode_s, eos_over = decode(model, bitmap, a.tokens, cdt, vf)
    return {
        "reference_tokens_per_s": round(a.tokens / decode_s, 2),
        "threads": a.threads,
        "dtype": NAMES[fdt],
        "compute_dtype": NAMES[cdt],
        "tokens": a.tokens,
        "prefill_ms": round(prefill_s * 1e3, 2),
        "decode_s": round(decode_s, 4),
        "eos_overridden": eos_over,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", ""),
        "torch": torch.__version__,
        "view": [a.view[0], a.view[1]],
    }


def random_init(out: str, model_type: str, seed: int, dtype: str) -> None:
    cfg = mm.MeshPadConfig.default(model_type)
    model = mm.build_model(cfg)
    model.init_weights(seed)
    mm.save_model_dir(model, out, COMPUTE[dtype])
    print(json.dumps({"random_init": str(out), "model_type": model_type, "dtype": dtype}))


def join_view_value(argv: list) -> list:
    """``--view -45,30`` -> ``--view=-45,30``: argparse would take ``-45,30`` for an option."""
    out, it = [], iter(argv)
    for x in it:
        if x == "--view":
            nxt = next(it, None)
            out.append("--view" if nxt is None else f"--view={nxt}")
        else:
            out.append(x)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="PyTorch reference decode tokens/s (one JSON line)")
    ap.add_argument("model_dir", nargs="?")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--tokens", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=50, help="tokens of the untimed warm-up run")
    ap.add_argument("--sketch", help=".npy [2,S,S] or PNG; default random strokes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--view", type=parse_view, default=(-45.0, 30.0), metavar="AZ,EL",
                    help="camera (azimuth, elevation) in degrees the sketch is seen from "
                         "(default -45,30: top-front-left; a negative azimuth may be written "
                         "--view -45,30 or --view=-45,30)")
    ap.add_argument("--compute-dtype", default="auto", choices=["auto", *COMPUTE])
    ap.add_argument("--random-init", metavar="DIR",
                    help="write a randomly initialised default-config model to DIR and exit")
    ap.add_argument("--model", default="addition", choices=["addition", "deletion"],
                    help="model type for --random-init")
    ap.add_argument("--dtype", default="bf16", choices=sorted(COMPUTE),
                    help="weight dtype for --random-init")
    a = ap.parse_args(join_view_value(sys.argv[1:] if argv is None else argv))
    if a.random_init:
        random_init(a.random_init, a.model, a.seed, a.dtype)
        return
    if not a.model_dir:
        ap.error("MODEL_DIR is required (or --random-init DIR)")
    print(json.dumps(bench(a)))


if __name__ == "__main__":
    main()

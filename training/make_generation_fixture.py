"""Write the engine's generation-level parity fixture for the shipped addition model.

    python3 training/make_generation_fixture.py \
        [--model models/addition] [--val /work/train/ds/val] \
        [--out engine/tests/data/generation/fixture.safetensors]

Unlike ``make_fixtures.py`` (random small models, logits at fixed tokens), this runs
``AdditionModel.generate`` of the SHIPPED model (``models/addition``: BF16 weights, computed
here in float32, the engine's arithmetic) greedily (temperature 0, grammar on) on a handful of
real validation sketches (``--val``: ``meshpad dataset`` shards read with ``shards.py``), with and
without the speculator, at a face limit of ``--face-limit`` (40), and stores PyTorch's token
sequences. ``engine/tests/generation_parity.rs`` asserts that the engine's greedy tokens equal
them in both modes.

Greedy decoding may legitimately take another branch where two logits are within rounding of
each other, so for every generated token the fixture also stores the gap between the largest and
the second largest allowed logit of the distribution it was picked from (``+inf`` where only one
token was allowed). The test accepts a divergence only at a token whose reference gap is below
its bound, with everything before it equal.

Deterministic: greedy decoding, samples picked by index. The whole fixture is < 300 kB.

Tensors (``i`` = sample, ``m`` = mode: ``spec`` or ``token``):

| tensor | dtype, shape | content |
| --- | --- | --- |
| ``sketch_i`` | U8 ``[2, 128, 128]`` | the bitmap (0/1), channel 0 kept strokes, 1 new strokes |
| ``view_i`` | F32 ``[2]`` | azimuth, elevation in degrees |
| ``kept_i`` | I64 ``[n]`` | ``tokenize(M_k)`` (empty for a from-scratch sample) |
| ``gen_{m}_i`` | I64 ``[t]`` | the greedy ``S_r`` PyTorch generates, ending with ``eos`` |
| ``gap_{m}_i`` | F32 ``[t]`` | top-1 minus top-2 masked logit at each generated token |

The metadata holds ``samples`` (count), ``face_limit``, ``model`` and the shard indices used.
"""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import meshpad_model as mm  # noqa: E402
from shards import Shards  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "engine" / "tests" / "data" / "generation" / "fixture.safetensors"
MODES = {"spec": True, "token": False}


class TracingSampler(mm.Sampler):
    """``mm.Sampler`` that records, for every token it picks, what the distribution looked like.

    Each record: ``tok`` (the pick), ``gap`` (top-1 minus top-2 allowed logit, ``inf`` if one
    was allowed), ``eos_allowed``, ``p_eos`` (softmax of the masked logits at temperature 1),
    ``p_eos_sampled`` (eos's probability in the distribution actually sampled from),
    ``argmax`` (the greedy pick) and ``n_allowed`` (tokens the grammar allowed).
    """

    trace: list = []

    def __call__(self, logits: torch.Tensor) -> int:
        lf = logits.detach().float().cpu()
        tok = super().__call__(logits)
        allowed = torch.isfinite(lf)
        top = torch.topk(lf, 2).values
        gap = float(top[0] - top[1]) if int(allowed.sum()) > 1 else float("inf")
        p = torch.softmax(lf.double(), -1)
        # eos's probability under the distribution actually sampled (temperature, top-k, top-p)
        if self.temperature <= 0:
            p_s = float(int(torch.argmax(lf)) == mm.EOS)
        else:
            ps = self.probs(lf.double())
            p_s = float(ps[mm.EOS])
        TracingSampler.trace.append({
            "tok": tok,
            "gap": gap,
            "eos_allowed": bool(allowed[mm.EOS]),
            "p_eos": float(p[mm.EOS]),
            "p_eos_sampled": p_s,
            "argmax": int(torch.argmax(lf)),
            "n_allowed": int(allowed.sum()),
        })
        return tok


@contextmanager
def tracing():
    """Within the block, ``AdditionModel.generate`` samples with a :class:`TracingSampler`;
    yields the list its records go to (one per generated token, eos included)."""
    saved = mm.Sampler
    TracingSampler.trace = []
    mm.Sampler = TracingSampler
    try:
        yield TracingSampler.trace
    finally:
        mm.Sampler = saved


def traced_generate(model, bitmap, kept, view, **kw):
    """``model.generate`` and its trace (a list of :class:`TracingSampler` records)."""
    with tracing() as trace:
        out = model.generate(bitmap, list(kept), view=tuple(float(v) for v in view), **kw)
    assert len(trace) == len(out), (len(trace), len(out))
    return out, list(trace)


def pick_samples(sh: Shards, scratch: int, edits: int, max_kept: int) -> list:
    """The first ``scratch`` from-scratch samples and the first ``edits`` edit samples whose kept
    mesh has at most ``max_kept`` tokens, spread over the split (every 7th sample)."""
    picked_s, picked_e = [], []
    for i in range(0, sh.count, 7):
        n_kept = len(sh.kept_tokens(i))
        if n_kept == 0 and len(picked_s) < scratch:
            picked_s.append(i)
        elif 0 < n_kept <= max_kept and len(picked_e) < edits:
            picked_e.append(i)
        if len(picked_s) == scratch and len(picked_e) == edits:
            break
    return picked_s + picked_e


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=str(REPO / "models" / "addition"))
    ap.add_argument("--val", default="/work/train/ds/val")
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--scratch", type=int, default=4)
    ap.add_argument("--edits", type=int, default=2)
    ap.add_argument("--max-kept", type=int, default=240)
    ap.add_argument("--face-limit", type=int, default=40)
    args = ap.parse_args()

    from safetensors.numpy import save_file

    torch.manual_seed(0)
    model = mm.load_model_dir(args.model, dtype=torch.float32)
    model64 = mm.load_model_dir(args.model, dtype=torch.float64)
    sh = Shards.load(args.val)
    ids = pick_samples(sh, args.scratch, args.edits, args.max_kept)
    tensors = {}
    summary = []
    for k, i in enumerate(ids):
        bitmap = torch.from_numpy(sh.bitmaps([i])[0])
        kept = [int(t) for t in sh.kept_tokens(i)]
        view = sh.view[i]
        tensors[f"sketch_{k}"] = bitmap.numpy().astype(np.uint8)
        tensors[f"view_{k}"] = np.asarray(view, np.float32)
        tensors[f"kept_{k}"] = np.asarray(kept, np.int64)
        for mode, spec in MODES.items():
            kw = dict(temperature=0.0, use_speculator=spec, grammar=True,
                      face_limit=args.face_limit)
            out, trace = traced_generate(model, bitmap, kept, view, **kw)
            out64, _ = traced_generate(model64, bitmap, kept, view, **kw)
            same = next((j for j, (a, b) in enumerate(zip(out, out64)) if a != b), None)
            if same is None and len(out) != len(out64):
                same = min(len(out), len(out64))
            tensors[f"gen_{mode}_{k}"] = np.asarray(out, np.int64)
            tensors[f"gap_{mode}_{k}"] = np.asarray([r["gap"] for r in trace], np.float32)
            gaps = [r["gap"] for r in trace]
            summary.append({
                "sample": k, "shard_index": i, "kept": len(kept), "mode": mode,
                "tokens": len(out), "ends_eos": out[-1] == mm.EOS,
                "min_gap": min(gaps), "f64_diverges_at": same,
            })
            print(json.dumps(summary[-1]))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "samples": str(len(ids)),
        "face_limit": str(args.face_limit),
        "model": "models/addition",
        "shard_indices": json.dumps(ids),
    }
    save_file(tensors, str(out), metadata=meta)
    print(f"wrote {out} ({out.stat().st_size} bytes, {len(ids)} samples)")


if __name__ == "__main__":
    main()

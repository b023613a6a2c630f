"""Write the engine's parity fixtures (MODEL_SPEC.md section 6).

    python3 training/make_fixtures.py [--out engine/tests/data/parity]

Writes ``addition/`` and ``deletion/``, each with a small randomly initialised model
(``config.json``, ``model.safetensors`` in F32) and ``fixture.safetensors`` holding the inputs and
the reference outputs. Deterministic: fixed seeds, and the outputs are computed in float64 from
the stored F32 weights, so the fixtures carry no reference rounding noise (the engine computes
in f32 and is held to them within 1e-4).

The random weights are larger than a training initialisation (unit-scale projections, norms and
biases away from 1 and 0) so that every tensor visibly moves the logits: a transposed matrix, a
missing bias or a wrong run id shows up as an error far above the tolerance.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import meshpad_model as mm  # noqa: E402
from synth_data import random_runs, runs_to_tokens, random_sketch_bits  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "engine" / "tests" / "data" / "parity"

# Small enough that both fixtures stay under 1 MB, with a head size (24) that is a multiple of
# 8 but not of 16, so SIMD tail handling is exercised.
SMALL = dict(d_model=48, n_heads=2, d_ff=96, sketch_layers=1, layers=2, image_size=32,
             patch_size=8, max_seq_len=128)


def fixture_init(model: torch.nn.Module, seed: int) -> None:
    """Unit-scale random weights (see the module doc)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            leaf = name.rsplit(".", 1)[-1]
            is_norm = ".ln" in name or name.startswith("ln_f")
            if is_norm and leaf == "weight":
                p.copy_(1.0 + 0.2 * torch.randn(p.shape, generator=g))
            elif leaf == "bias":
                p.copy_(0.1 * torch.randn(p.shape, generator=g))
            elif p.ndim == 2 and name.endswith(".weight") and "emb" not in name:
                p.copy_(torch.randn(p.shape, generator=g) / math.sqrt(p.shape[1]))
            else:  # embeddings, positions
                p.copy_(0.5 * torch.randn(p.shape, generator=g))


def sketch(rng, size: int) -> torch.Tensor:
    return torch.from_numpy(random_sketch_bits(rng, size, lines=4).astype(np.float32))


def save(path: Path, tensors: dict) -> None:
    from safetensors.torch import save_file

    save_file({k: v.contiguous() for k, v in tensors.items()}, str(path))


def make_addition(out: Path) -> None:
    cfg = mm.MeshPadConfig.default("addition", **SMALL)
    model = mm.AdditionModel(cfg)
    fixture_init(model, seed=11)
    mm.save_model_dir(model, out, torch.float32)
    model = mm.load_model_dir(out).double()  # stored F32 weights, float64 arithmetic

    rng = np.random.default_rng(12)
    bitmap = sketch(rng, cfg.image_size)
    view = np.asarray([-37.5, 21.0], np.float32)  # azimuth, elevation (degrees)
    vf = torch.from_numpy(mm.view_features([view])).double()
    kept = runs_to_tokens(random_runs(rng, 1, 4, 4) + random_runs(rng, 1, 3, 3))
    target = runs_to_tokens(random_runs(rng, 1, 5, 5) + random_runs(rng, 1, 3, 3))
    toks, runs, segs = mm.addition_layout(kept, target, with_eos=True)
    gen = toks[len(kept):]
    spec_pos = mm.speculator_positions(runs, segs)

    tt = torch.from_numpy(toks)[None]
    sp = torch.from_numpy(spec_pos)
    with torch.no_grad():
        o = model(bitmap[None].double(), tt, torch.from_numpy(runs)[None],
                  torch.from_numpy(segs)[None], torch.zeros_like(sp), sp, view=vf)
        logits = o["logits"][0]
        # the incremental path must give the same numbers (guards the reference itself)
        cache = model.new_cache(len(toks))
        h_bos = model.prefill(bitmap[None].double(), kept.tolist(), cache, vf)
        tracker = mm.RunTracker()
        tracker.push(mm.BOS)
        rest = gen[1:]
        h_rest = model.step(cache, torch.from_numpy(rest)[None],
                            torch.tensor([[tracker.push(int(t)) for t in rest]]),
                            torch.ones(1, len(rest), dtype=torch.long))
        inc = model.head(torch.cat([h_bos, h_rest[0]], 0))
        err = (inc - logits[len(kept):]).abs().max().item()
        assert err < 1e-9, f"incremental decode differs from the full forward by {err}"

    save(out / "fixture.safetensors", {
        "sketch": bitmap.float(),
        "view": torch.from_numpy(view),
        "kept": torch.from_numpy(kept),
        "gen": torch.from_numpy(gen),
        "logits": logits.float(),
        "spec_pos": sp,
        "spec_x": tt[0, sp + 1],
        "spec_y": tt[0, sp + 2],
        "spec_logits_y": o["spec_y"].float(),
        "spec_logits_z": o["spec_z"].float(),
    })
    print(f"addition: kept {len(kept)}, gen {len(gen)}, {len(sp)} speculator positions, "
          f"logit range [{logits.min():.2f}, {logits.max():.2f}]")


def make_deletion(out: Path) -> None:
    cfg = mm.MeshPadConfig.default("deletion", **SMALL)
    model = mm.DeletionModel(cfg)
    fixture_init(model, seed=21)
    mm.save_model_dir(model, out, torch.float32)
    model = mm.load_model_dir(out).double()

    rng = np.random.default_rng(22)
    bitmap = sketch(rng, cfg.image_size)
    r = random_runs(rng, 3, 3, 5)
    r[1][0] = r[0][-1]  # a vertex shared by two runs has two occurrences, as in real meshes
    s = runs_to_tokens(r)
    toks, runs = mm.deletion_layout(s)
    view = np.asarray([52.0, 44.5], np.float32)
    # vertex features in their valid ranges (window counts [0, 2r+1], distances [0, 31], hidden
    # 0/1), the same for the three tokens of a vertex and zero on `&` (what meshpad-sketch's
    # vertex_features produces)
    limits = np.asarray(mm.VERTEX_FEATURE_DIVISORS)
    counts = np.zeros((len(s), mm.VERTEX_FEATURES), np.uint8)
    coord = np.nonzero(s != mm.SPLIT)[0]
    per_vertex = rng.integers(0, limits + 1, size=(len(coord) // 3, mm.VERTEX_FEATURES))
    counts[coord] = np.repeat(per_vertex, 3, axis=0)
    with torch.no_grad():
        vl = model.vertex_logits(bitmap.double(), s.tolist(), view=view.tolist(), counts=counts)
    save(out / "fixture.safetensors", {
        "sketch": bitmap.float(),
        "view": torch.from_numpy(view),
        "counts": torch.from_numpy(counts),
        "tokens": torch.from_numpy(toks),
        "vertex_logits": vl.float(),
    })
    print(f"deletion: {len(toks)} tokens, {len(vl)} occurrences, "
          f"logit range [{vl.min():.2f}, {vl.max():.2f}]")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="write the engine parity fixtures")
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    a = ap.parse_args(argv)
    torch.use_deterministic_algorithms(True)
    out = Path(a.out)
    (out / "addition").mkdir(parents=True, exist_ok=True)
    (out / "deletion").mkdir(parents=True, exist_ok=True)
    make_addition(out / "addition")
    make_deletion(out / "deletion")


if __name__ == "__main__":
    main()

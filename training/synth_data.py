"""Synthetic AMT-like token sequences and shards in the format of ``data/SHARDS.md``.

For tests and throughput measurements only (the real corpus comes from ``meshpad dataset``):
the sequences are valid by the tokenizer's grammar (runs of at least three vertices, ``&``
between runs, no repeated vertex among three consecutive ones of a run) but are not meshes.
Shards are format v1 by default; ``del_features=True`` writes v3 (adds ``del_features``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from meshpad_model import (COORD_OFFSET, SPLIT, STROKE_DISTANCE_MAX, VERTEX_FEATURE_RADII,
                           VERTEX_FEATURES)


def random_runs(rng: np.random.Generator, n_runs: int, min_v: int = 3, max_v: int = 9) -> list:
    """A list of runs; each run is an ``[n, 3]`` array of grid coordinates (z ascending-ish)."""
    runs = []
    for _ in range(n_runs):
        n = int(rng.integers(min_v, max_v + 1))
        base = rng.integers(16, 112, size=3)
        steps = rng.integers(-8, 9, size=(n, 3))
        steps[:, 2] = np.abs(steps[:, 2])  # z grows along a run, as AMT's ordering tends to do
        v = np.clip(base + np.cumsum(steps, 0), 0, 127)
        for i in range(n):  # no vertex equal to one of the two before it (degenerate face)
            while any(i - k >= 0 and np.array_equal(v[i], v[i - k]) for k in (1, 2)):
                v[i] = rng.integers(0, 128, size=3)
        runs.append(v)
    return runs


def runs_to_tokens(runs: list) -> np.ndarray:
    """Coordinate tokens of the runs with ``&`` between them (no bos/eos), int64."""
    out = []
    for i, r in enumerate(runs):
        if i:
            out.append(SPLIT)
        out.extend((np.asarray(r).reshape(-1) + COORD_OFFSET).tolist())
    return np.asarray(out, dtype=np.int64)


def random_sketch_bits(rng: np.random.Generator, size: int = 128, lines: int = 12) -> np.ndarray:
    """``[2, size, size]`` uint8 bitmap of random straight strokes in both channels."""
    img = np.zeros((2, size, size), np.uint8)
    for c in range(2):
        for _ in range(lines):
            p0, p1 = rng.integers(0, size, size=2), rng.integers(0, size, size=2)
            n = int(np.abs(p1 - p0).max()) + 1
            t = np.linspace(0.0, 1.0, n)
            pts = np.rint(p0[None] + (p1 - p0)[None] * t[:, None]).astype(int)
            img[c, pts[:, 1], pts[:, 0]] = 1
    return img


def random_window_counts(rng: np.random.Generator, tokens: np.ndarray) -> np.ndarray:
    """``[len(tokens), 9]`` uint8 deletion vertex features (MODEL_SPEC.md section 2.3) for ``S``.

    Not measured from a sketch, but shaped like real ones: one vector per distinct vertex (the
    three tokens of every occurrence of a vertex share it), zeros on ``&``, each window count in
    ``[0, 2r + 1]`` and per channel non-decreasing with the radius (a larger window holds at
    least the pixels of a smaller one; clipping keeps that order), each distance in ``[0, 31]``,
    the hidden flag 0 or 1. Order: keep r1, edit r1, keep r3, edit r3, keep r6, edit r6, keep
    distance, edit distance, hidden.
    """
    tokens = np.asarray(tokens)
    out = np.zeros((len(tokens), VERTEX_FEATURES), np.uint8)
    coord = np.flatnonzero(tokens != SPLIT)
    per_vertex: dict = {}
    for o in coord.reshape(-1, 3):
        key = tuple(tokens[o].tolist())
        if key not in per_vertex:
            c = np.zeros(VERTEX_FEATURES, np.uint8)
            for ch in range(2):
                lo = 0
                for j, r in enumerate(VERTEX_FEATURE_RADII):
                    lo = int(rng.integers(lo, 2 * r + 2))
                    c[2 * j + ch] = lo
            c[6:8] = rng.integers(0, STROKE_DISTANCE_MAX + 1, size=2)
            c[8] = rng.integers(0, 2)
            per_vertex[key] = c
        out[o] = per_vertex[key]
    return out


def write_synthetic_shards(
    out_dir, count: int, seed: int = 0, per_shard: int = 256, max_runs: int = 12, split="train",
    del_features: bool = False,
) -> Path:
    """Writes ``manifest.json`` and shards of ``count`` synthetic samples; returns ``out_dir``.

    ``del_features`` writes format v3 shards with ``del_features`` (:func:`random_window_counts`,
    drawn from a separate generator, so every other tensor is the same as without it).
    """
    from safetensors.numpy import save_file

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    frng = np.random.default_rng([seed, 2])
    shards = []
    for s0 in range(0, count, per_shard):
        n = min(per_shard, count - s0)
        kept, target, dtok, dlab, sk, scratch = [], [], [], [], [], []
        for _ in range(n):
            scr = rng.random() < 0.3
            k_runs = [] if scr else random_runs(rng, int(rng.integers(1, max_runs)))
            r_runs = random_runs(rng, int(rng.integers(1, max_runs)))
            kt, rt = runs_to_tokens(k_runs), runs_to_tokens(r_runs)
            # M = M_k then M_r (a real tokenizer interleaves them; the format does not care)
            order = [(r, 0) for r in k_runs] + [(r, 1) for r in r_runs]
            d, lab = [], []
            for i, (r, l) in enumerate(order):
                if i:
                    d.append(SPLIT)
                    lab.append(2)
                toks = (np.asarray(r).reshape(-1) + COORD_OFFSET).tolist()
                d.extend(toks)
                lab.extend([l] * len(toks))
            kept.append(kt)
            target.append(rt)
            dtok.append(np.asarray(d, np.int64))
            dlab.append(np.asarray(lab, np.uint8))
            bits = random_sketch_bits(rng)
            if scr:
                bits[0] = 0
            sk.append(np.packbits(bits.reshape(2, -1), axis=-1, bitorder="big"))
            scratch.append(1 if scr else 0)

        def cat(parts, dtype):
            offs = np.zeros(len(parts) + 1, np.int64)
            offs[1:] = np.cumsum([len(p) for p in parts])
            vals = np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)
            return vals, offs

        t = {}
        t["kept_tokens"], t["kept_offsets"] = cat(kept, np.uint16)
        t["target_tokens"], t["target_offsets"] = cat(target, np.uint16)
        t["del_tokens"], t["del_offsets"] = cat(dtok, np.uint16)
        t["del_labels"] = np.concatenate(dlab).astype(np.uint8)
        t["sketch"] = np.stack(sk).astype(np.uint8)
        t["category"] = rng.integers(0, 4, size=n).astype(np.uint8)
        t["shape_seed"] = rng.integers(0, 2**62, size=n).astype(np.uint64)
        t["view"] = np.stack([rng.uniform(-90, 90, n), rng.uniform(0, 60, n)], 1).astype(
            np.float32
        )
        t["scratch"] = np.asarray(scratch, np.uint8)
        if del_features:
            t["del_features"] = np.concatenate(
                [random_window_counts(frng, d) for d in dtok]).astype(np.uint8)
        name = f"shard-{len(shards):05d}.safetensors"
        save_file(t, str(out / name))
        shards.append({"file": name, "count": n})
    manifest = {
        "format_version": 3 if del_features else 1,
        "sequence_layout": "amt-v1",
        "quant_bins": 128,
        "image_size": 128,
        "split": split,
        "seed": seed,
        "count": count,
        "categories": ["chair", "table", "shelf", "lamp"],
        "shards": shards,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="write synthetic training shards (SHARDS.md v1/v3)")
    ap.add_argument("out")
    ap.add_argument("--count", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-runs", type=int, default=12)
    ap.add_argument("--del-features", action="store_true",
                    help="format v3: also write del_features (deletion vertex features)")
    a = ap.parse_args()
    print(write_synthetic_shards(a.out, a.count, a.seed, max_runs=a.max_runs,
                                 del_features=a.del_features))

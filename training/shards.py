"""Reading training shards (``data/SHARDS.md`` v1 and v2) and turning samples into padded batches.

Everything here is numpy; tensors are made at the end of a collate. Batches are length-bucketed:
samples are shuffled, cut into pools, sorted by length within a pool and packed greedily under a
token budget (``batch * (prefix + longest) <= batch_tokens``), then the batch order is shuffled.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

import meshpad_model as mm

# v2 adds ``del_features`` (6 window counts per token), v3 widens them to the 9 vertex features;
# v1 shards still train the addition model (and a deletion model without vertex features), v2
# ones a 6-feature deletion model.
FORMAT_VERSIONS = (1, 2, 3)


class ShardError(ValueError):
    """A dataset directory that does not follow SHARDS.md."""


@dataclass
class Shards:
    """All samples of a dataset directory, concatenated (offsets rebased)."""

    manifest: dict
    kept: tuple  # (values, offsets)
    target: tuple
    dele: tuple
    del_labels: np.ndarray
    sketch: np.ndarray  # [N, 2, S*S/8] packed bits
    scratch: np.ndarray
    view: np.ndarray  # [N, 2] azimuth, elevation in degrees
    del_features: np.ndarray | None  # [*, F] u8 vertex features aligned with del tokens (v2: F=6, v3: 9)

    @property
    def count(self) -> int:
        return len(self.sketch)

    @property
    def image_size(self) -> int:
        return int(self.manifest["image_size"])

    @staticmethod
    def load(path) -> "Shards":
        from safetensors.numpy import load_file

        d = Path(path)
        try:
            manifest = json.loads((d / "manifest.json").read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ShardError(f"{d}/manifest.json: {e}") from e
        if manifest.get("format_version") not in FORMAT_VERSIONS:
            raise ShardError(f"{d}: format_version {manifest.get('format_version')}")
        if manifest.get("sequence_layout") != mm.SEQUENCE_LAYOUT:
            raise ShardError(f"{d}: sequence_layout {manifest.get('sequence_layout')}")
        parts = {k: [] for k in ("kept", "target", "del")}
        offs = {k: [np.zeros(1, np.int64)] for k in parts}
        base = {k: 0 for k in parts}
        labels, sketch, scratch, views, feats = [], [], [], [], []
        for s in manifest["shards"]:
            t = load_file(str(d / s["file"]))
            n = len(t["sketch"])
            if n != s["count"]:
                raise ShardError(f"{s['file']}: {n} samples, manifest says {s['count']}")
            for k in parts:
                v, o = t[f"{k}_tokens"], t[f"{k}_offsets"].astype(np.int64)
                if len(o) != n + 1 or o[0] != 0 or o[-1] != len(v) or np.any(np.diff(o) < 0):
                    raise ShardError(f"{s['file']}: bad {k}_offsets")
                parts[k].append(v.astype(np.int64))
                offs[k].append(o[1:] + base[k])
                base[k] += len(v)
            if len(t["del_labels"]) != len(t["del_tokens"]):
                raise ShardError(f"{s['file']}: del_labels not aligned with del_tokens")
            labels.append(t["del_labels"])
            sketch.append(t["sketch"])
            scratch.append(t["scratch"])
            views.append(t["view"].astype(np.float32))
            if "del_features" in t:
                if len(t["del_features"]) != len(t["del_tokens"]):
                    raise ShardError(f"{s['file']}: del_features not aligned with del_tokens")
                feats.append(t["del_features"])
        if feats and len(feats) != len(manifest["shards"]):
            raise ShardError(f"{d}: del_features in some shards only")

        def cat(k):
            v = np.concatenate(parts[k]) if parts[k] else np.zeros(0, np.int64)
            return v, np.concatenate(offs[k])

        return Shards(
            manifest=manifest,
            kept=cat("kept"),
            target=cat("target"),
            dele=cat("del"),
            del_labels=np.concatenate(labels) if labels else np.zeros(0, np.uint8),
            sketch=np.concatenate(sketch) if sketch else np.zeros((0, 2, 0), np.uint8),
            scratch=np.concatenate(scratch) if scratch else np.zeros(0, np.uint8),
            view=np.concatenate(views) if views else np.zeros((0, 2), np.float32),
            del_features=np.concatenate(feats) if feats else None,
        )

    @staticmethod
    def _get(field: tuple, i: int) -> np.ndarray:
        v, o = field
        return v[o[i] : o[i + 1]]

    def kept_tokens(self, i):
        return self._get(self.kept, i)

    def target_tokens(self, i):
        return self._get(self.target, i)

    def del_tokens(self, i):
        return self._get(self.dele, i)

    def del_token_labels(self, i):
        o = self.dele[1]
        return self.del_labels[o[i] : o[i + 1]]

    def del_token_features(self, i, width: int | None = None) -> np.ndarray:
        """``[len(S), width]`` float32 vertex features of sample ``i``'s deletion tokens (spec
        2.3): the first ``width`` stored columns (all by default)."""
        if self.del_features is None:
            raise ShardError("this dataset has no del_features (format v1): regenerate it")
        if width is not None and width > self.del_features.shape[1]:
            raise ShardError(f"dataset has {self.del_features.shape[1]} vertex features, the "
                             f"model {width}: regenerate it with the current `meshpad dataset`")
        o = self.dele[1]
        return mm.vertex_feature_values(self.del_features[o[i] : o[i + 1]], width)

    def lengths(self, model_type: str) -> np.ndarray:
        """Token count of each sample's layout (excluding the sketch prefix)."""
        if model_type == "addition":
            return np.diff(self.kept[1]) + np.diff(self.target[1]) + 2
        return np.diff(self.dele[1]) + 2

    def bitmaps(self, ids) -> np.ndarray:
        """Unpacked ``[B, 2, S, S]`` float32 bitmaps."""
        s = self.image_size
        bits = np.unpackbits(self.sketch[ids], axis=-1, bitorder="big")
        return bits.reshape(len(ids), 2, s, s).astype(np.float32)


def make_batches(lengths, batch_tokens: int, n_prefix: int, rng, pool: int = 4096) -> list:
    """Length-bucketed batches of sample indices (see the module doc)."""
    idx = rng.permutation(len(lengths))
    batches = []
    for p in range(0, len(idx), pool):
        chunk = idx[p : p + pool]
        chunk = chunk[np.argsort(lengths[chunk], kind="stable")]
        cur, cur_max = [], 0
        for i in chunk:
            n = int(lengths[i]) + n_prefix
            new_max = max(cur_max, n)
            if cur and new_max * (len(cur) + 1) > batch_tokens:
                batches.append(cur)
                cur, new_max = [], n
            cur.append(int(i))
            cur_max = new_max
        if cur:
            batches.append(cur)
    order = rng.permutation(len(batches))
    return [batches[i] for i in order]


def collate_addition(sh: Shards, ids) -> dict:
    """Padded addition batch with head targets (-100 = ignored) and speculator indices."""
    seqs = [mm.addition_layout(sh.kept_tokens(i), sh.target_tokens(i)) for i in ids]
    b, t = len(ids), max(len(s[0]) for s in seqs)
    tokens = np.full((b, t), mm.PAD, np.int64)
    runs = np.full((b, t), mm.RUN_PAD, np.int64)
    segs = np.zeros((b, t), np.int64)
    targets = np.full((b, t), -100, np.int64)
    sb, st = [], []
    for r, (tok, run, seg) in enumerate(seqs):
        n = len(tok)
        tokens[r, :n], runs[r, :n], segs[r, :n] = tok, run, seg
        k = int(np.argmax(seg))  # position of bos (first segment-1 token)
        targets[r, k : n - 1] = tok[k + 1 : n]
        sp = mm.speculator_positions(run, seg)
        sb.append(np.full(len(sp), r, np.int64))
        st.append(sp)
    sb, st = np.concatenate(sb), np.concatenate(st)
    return {
        "bitmap": torch.from_numpy(sh.bitmaps(ids)),
        "view": torch.from_numpy(mm.view_features(sh.view[ids])),
        "tokens": torch.from_numpy(tokens),
        "runs": torch.from_numpy(runs),
        "segs": torch.from_numpy(segs),
        "targets": torch.from_numpy(targets),
        "spec_b": torch.from_numpy(sb),
        "spec_t": torch.from_numpy(st),
        "spec_y": torch.from_numpy(tokens[sb, st + 2]),
        "spec_z": torch.from_numpy(tokens[sb, st + 3]),
        "n_tokens": int(sum(len(s[0]) for s in seqs)),
        "n_target": int((targets != -100).sum()),
    }


def collate_deletion(sh: Shards, ids, n_features: int = 0) -> dict:
    """Padded deletion batch with per-occurrence indices and 0/1 labels (1 = delete).

    ``n_features > 0`` adds ``features [B, T, F]`` (zeros on bos, eos, ``&`` and padding).
    """
    seqs = [mm.deletion_layout(sh.del_tokens(i)) for i in ids]
    b, t = len(ids), max(len(s[0]) for s in seqs)
    feats = np.zeros((b, t, n_features), np.float32) if n_features else None
    tokens = np.full((b, t), mm.PAD, np.int64)
    runs = np.full((b, t), mm.RUN_PAD, np.int64)
    lengths = np.zeros(b, np.int64)
    ob, ot, lab = [], [], []
    for r, (tok, run) in enumerate(seqs):
        n = len(tok)
        tokens[r, :n], runs[r, :n], lengths[r] = tok, run, n
        if feats is not None:
            feats[r, 1 : n - 1] = sh.del_token_features(ids[r], n_features)
        occ = mm.vertex_occurrences(run)
        ob.append(np.full(len(occ), r, np.int64))
        ot.append(occ)
        lab.append((sh.del_token_labels(ids[r])[occ - 1] == 1).astype(np.float32))  # S index = t-1
    return {
        "bitmap": torch.from_numpy(sh.bitmaps(ids)),
        "view": torch.from_numpy(mm.view_features(sh.view[ids])),
        "features": torch.from_numpy(feats) if feats is not None else None,
        "tokens": torch.from_numpy(tokens),
        "runs": torch.from_numpy(runs),
        "lengths": torch.from_numpy(lengths),
        "occ_b": torch.from_numpy(np.concatenate(ob)),
        "occ_t": torch.from_numpy(np.concatenate(ot)),
        "labels": torch.from_numpy(np.concatenate(lab)),
        "n_tokens": int(lengths.sum()),
        "n_target": int(sum(len(x) for x in lab)),
    }

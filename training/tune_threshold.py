"""Choose a deletion model's ``delete_threshold`` on the validation split (never the test split).

    python3 training/tune_threshold.py models/deletion --data datasets/val [--write]

Runs the deletion model over the validation shards, aggregates occurrence probabilities per
vertex (mean, as the engine does: MODEL_SPEC.md section 3), sweeps the threshold and reports
vertex F1 at each; ``--write`` stores the best threshold in the model's ``config.json``.
Samples drawn from scratch (``M_k`` empty, every vertex deleted whatever the model says) are
skipped, as in ``meshpad eval``: counting them lifted F1 from 0.757 to 0.882 on 256 test-split
samples. Pass a dataset built like the evaluation's editing samples (``meshpad dataset --split
val --no-augment --scratch-fraction 0``) to tune for what the evaluation measures.
Vertices are identified by their quantized coordinates, which are unique after clean-up.

Each sample is run as the engine runs it: with its view (``view`` of the shards) for a
camera-conditioned model, and with its vertex features (``del_features``, shard format v3) for a
model with vertex features; v1 shards lack those and are refused for such a model.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from meshpad_model import load_model_dir  # noqa: E402
from shards import Shards, ShardError  # noqa: E402


def sample_inputs(model, sh: Shards, i: int) -> dict:
    """``view`` / ``counts`` keyword arguments of ``vertex_logits`` for sample ``i``."""
    kw = {}
    if model.cfg.view_features:
        kw["view"] = [float(v) for v in sh.view[i]]
    if model.cfg.vertex_features:
        if sh.del_features is None:
            raise ShardError("the model takes vertex features but this dataset has no "
                             "del_features (shard format v1): regenerate it with the current "
                             "`meshpad dataset` (format v3)")
        o = sh.dele[1]
        counts = sh.del_features[o[i] : o[i + 1]]
        if counts.shape[1] < model.cfg.vertex_features:
            raise ShardError(f"dataset has {counts.shape[1]} vertex features, the model "
                             f"{model.cfg.vertex_features}: regenerate it")
        kw["counts"] = counts
    return kw


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--limit", type=int, default=256)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--write", action="store_true")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = load_model_dir(a.model, dtype=torch.float32).eval()
    if model.cfg.model_type != "deletion":
        raise SystemExit(f"{a.model} is not a deletion model")
    sh = Shards.load(a.data)
    if model.cfg.vertex_features and sh.del_features is None:
        raise SystemExit(f"{a.data}: no del_features (shard format v1); the model takes vertex "
                         f"features: regenerate the dataset with the current `meshpad dataset`")
    probs, labels = [], []
    skipped = 0
    with torch.no_grad():
        for i in range(min(a.limit, sh.count)):
            toks = sh.del_tokens(i).astype(np.int64)
            lab = sh.del_token_labels(i)
            if (lab[lab != 2] == 1).all():
                # M_k empty (drawn from scratch): every vertex is deleted whatever the model
                # says; the evaluation scores edits only, and so does the threshold.
                skipped += 1
                continue
            bitmap = torch.as_tensor(sh.bitmaps([i])[0], dtype=torch.float32)
            logits = model.vertex_logits(bitmap, toks.tolist(), **sample_inputs(model, sh, i))
            p = torch.sigmoid(logits.float()).numpy()
            # Occurrences in sequence order: three consecutive coordinate tokens each.
            coord = np.flatnonzero(lab != 2)
            occ = coord.reshape(-1, 3)
            keys = [tuple(toks[o]) for o in occ]
            per_vertex: dict = {}
            for k, pk, o in zip(keys, p, occ):
                acc = per_vertex.setdefault(k, [0.0, 0, int(lab[o[0]])])
                acc[0] += float(pk)
                acc[1] += 1
            for s, n, lab_v in per_vertex.values():
                probs.append(s / n)
                labels.append(lab_v)
    probs, labels = np.array(probs), np.array(labels)
    best = (0.0, 0.5)
    print(f"{len(probs)} vertices from {min(a.limit, sh.count) - skipped} edit samples "
          f"({skipped} with an empty M_k skipped), {labels.mean():.3f} labelled delete")
    for t in np.linspace(0.05, 0.95, 19):
        pred = probs > t
        tp = float((pred & (labels == 1)).sum())
        prec = tp / max(pred.sum(), 1)
        rec = tp / max((labels == 1).sum(), 1)
        f1 = 2 * prec * rec / max(prec + rec, 1e-9)
        print(f"threshold {t:.2f}: precision {prec:.3f} recall {rec:.3f} F1 {f1:.3f}")
        if f1 > best[0]:
            best = (f1, float(t))
    print(json.dumps({"best_threshold": round(best[1], 2), "val_vertex_f1": round(best[0], 4)}))
    if a.write:
        cfg_path = a.model / "config.json"
        cfg = json.loads(cfg_path.read_text())
        cfg["delete_threshold"] = round(best[1], 2)
        cfg_path.write_text(json.dumps(cfg, indent=2) + "\n")
        print(f"wrote delete_threshold {best[1]:.2f} to {cfg_path}")


if __name__ == "__main__":
    main()

"""Where a deletion model's vertex errors are: hidden or visible, on the cut or away from it.

    python3 training/deletion_errors.py models/deletion --data DATA/val [--limit 256]

Runs the model over the shards' edit samples (as ``tune_threshold.py`` does: per vertex the
mean of its occurrences' probabilities) and splits the vertices at the model's threshold into
classes: *seam* (a deleted vertex on a face with a kept vertex: the vertices `M_r` shares with
`M_k`), *erased* (a deleted vertex off the seam), *touching* (a kept vertex on a face with a
deleted one) and *kept* (the rest), each hidden or visible (the vertex features' hidden flag).
It prints each class's share of the vertices, its error rate, its share of all errors and the
vertex F1 without it. It answers what limits vertex F1 (issue 25); nothing ships from it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import meshpad_model as mm  # noqa: E402
from meshpad_model import load_model_dir  # noqa: E402
from shards import Shards  # noqa: E402
from tune_threshold import sample_inputs  # noqa: E402

CLASSES = ("seam", "erased", "touching", "kept")


def vertex_rows(model, sh: Shards, i: int):
    """(prob, label, hidden, class) per vertex of sample ``i``; None for a scratch sample."""
    toks = sh.del_tokens(i).astype(np.int64)
    lab = sh.del_token_labels(i)
    if (lab[lab != 2] == 1).all():
        return None
    bitmap = torch.as_tensor(sh.bitmaps([i])[0], dtype=torch.float32)
    kw = sample_inputs(model, sh, i)
    p = torch.sigmoid(model.vertex_logits(bitmap, toks.tolist(), **kw).float()).numpy()
    feats = kw.get("counts")
    runs, cur, j = [], [], 0
    while j < len(toks):
        if toks[j] == mm.SPLIT:
            runs.append(cur)
            cur = []
            j += 1
        else:
            cur.append(j)
            j += 3
    runs.append(cur)
    key = {j: tuple(toks[j:j + 3]) for r in runs for j in r}
    acc: dict = {}
    for occ, j in enumerate(j for r in runs for j in r):
        hidden = bool(feats is not None and feats.shape[1] > 8 and feats[j, 8])
        a = acc.setdefault(key[j], [0.0, 0, int(lab[j]), hidden])
        a[0] += float(p[occ])
        a[1] += 1
    touch_kept, touch_deleted = set(), set()
    for r in runs:  # AMT: every three consecutive vertices of a run are a face
        for a in range(len(r) - 2):
            vs = [key[r[a + k]] for k in range(3)]
            labels = [acc[v][2] for v in vs]
            if 0 in labels and 1 in labels:
                touch_kept.update(v for v, l in zip(vs, labels) if l == 1)
                touch_deleted.update(v for v, l in zip(vs, labels) if l == 0)
    out = []
    for v, (s, n, l, hidden) in acc.items():
        if l == 1:
            c = "seam" if v in touch_kept else "erased"
        else:
            c = "touching" if v in touch_deleted else "kept"
        out.append((s / n, l, hidden, c))
    return out


def f1(pred, truth):
    tp = float((pred & truth).sum())
    return 2 * tp / max(float(pred.sum() + truth.sum()), 1.0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--limit", type=int, default=256)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--threshold", type=float, help="default: the model's delete_threshold")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = load_model_dir(a.model, dtype=torch.float32).eval()
    cfg = json.loads((a.model / "config.json").read_text())
    t = a.threshold if a.threshold is not None else cfg.get("delete_threshold", 0.5)
    sh = Shards.load(a.data)
    rows = []
    with torch.no_grad():
        for i in range(min(a.limit, sh.count)):
            r = vertex_rows(model, sh, i)
            if r is not None:
                rows.extend(r)
    p = np.array([r[0] for r in rows])
    truth = np.array([r[1] == 1 for r in rows])
    hidden = np.array([r[2] for r in rows])
    cls = np.array([r[3] for r in rows])
    pred = p > t
    err = pred != truth
    print(f"{a.model} on {a.data}: {len(rows)} vertices, threshold {t}, vertex F1 "
          f"{f1(pred, truth):.3f}, errors {err.sum()}")
    for c in CLASSES:
        for h in (False, True):
            m = (cls == c) & (hidden == h)
            if not m.any():
                continue
            keep = ~m
            print(f"  {c:9s} {'hidden ' if h else 'visible'}: {m.mean():6.1%} of vertices, "
                  f"error rate {err[m].mean():6.1%}, {err[m].sum() / max(err.sum(), 1):6.1%} of "
                  f"errors; F1 without them {f1(pred[keep], truth[keep]):.3f}")


if __name__ == "__main__":
    main()

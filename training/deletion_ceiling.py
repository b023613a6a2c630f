"""How far local evidence alone gets deletion: a per-vertex MLP on the shard's vertex features.

    python3 training/deletion_ceiling.py --train DATA/train-del --val DATA/val-del

Trains a small MLP per vertex occurrence on ``del_features`` (six or nine columns, optionally
with means over 3D neighbours) and prints the best-threshold occurrence F1 on the val set, then
splits the errors by hidden / visible and by boundary (a deleted vertex on a face with a kept
vertex) / interior / kept. It answers whether the deletion network's F1 is limited by what the
sketch shows at each vertex (see the issue-6 notes); nothing ships from it.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

import meshpad_model as mm
from shards import Shards

DIV = np.asarray(mm.VERTEX_FEATURE_DIVISORS, np.float32)


def sample_rows(sh: Shards, i: int, width: int, radii):
    o = sh.dele[1]
    f = sh.del_features[o[i]: o[i + 1]].astype(np.float32) / DIV
    lab = sh.del_labels[o[i]: o[i + 1]]
    t = sh.del_tokens(i)
    runs, cur, j = [], [], 0
    while j < len(t):
        if t[j] == mm.SPLIT:
            runs.append(cur)
            cur = []
            j += 1
        else:
            cur.append(j)
            j += 3
    runs.append(cur)
    idx = [j for r in runs for j in r]
    key = {j: (t[j], t[j + 1], t[j + 2]) for j in idx}
    label = {key[j]: lab[j] for j in idx}
    boundary = set()
    for r in runs:  # AMT: every three consecutive vertices of a run are a face
        for a in range(len(r) - 2):
            vs = [key[r[a]], key[r[a + 1]], key[r[a + 2]]]
            if any(label[v] == 0 for v in vs):
                boundary.update(v for v in vs if label[v] == 1)
    F = f[idx]
    cols = [F[:, :width]]
    if radii:
        pos = np.stack([t[idx], t[np.add(idx, 1)], t[np.add(idx, 2)]], 1).astype(np.float32) / 128
        dist = np.sqrt(((pos[:, None] - pos[None]) ** 2).sum(-1))
        visible = (F[:, 8] < 0.5).astype(np.float32) if F.shape[1] > 8 else np.ones(len(F))
        for r in radii:
            w = (dist < r).astype(np.float32)
            np.fill_diagonal(w, 0)
            wv = w * visible[None]
            cols.append((w @ F[:, :width]) / np.maximum(w.sum(1, keepdims=True), 1))
            cols.append((wv @ F[:, :width]) / np.maximum(wv.sum(1, keepdims=True), 1))
    hidden = F[:, 8] > 0.5 if F.shape[1] > 8 else np.zeros(len(F), bool)
    return (np.concatenate(cols, 1), lab[idx].astype(np.float32),
            np.array([key[j] in boundary for j in idx]), hidden)


def load(path, n, width, radii):
    sh = Shards.load(path)
    if sh.del_features is None:
        raise SystemExit(f"{path}: no del_features")
    parts = [sample_rows(sh, i, width, radii) for i in range(min(n, len(sh.dele[1]) - 1))]
    return [np.concatenate(p) for p in zip(*parts)]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--train-samples", type=int, default=2000)
    ap.add_argument("--width", type=int, default=mm.VERTEX_FEATURES)
    ap.add_argument("--radii", type=float, nargs="*", default=[])
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    xt, yt, _, _ = load(a.train, a.train_samples, a.width, a.radii)
    xv, yv, bv, hv = load(a.val, 512, a.width, a.radii)
    xt, yt, xv = torch.from_numpy(xt), torch.from_numpy(yt), torch.from_numpy(xv)
    net = torch.nn.Sequential(torch.nn.Linear(xt.shape[1], 128), torch.nn.GELU(),
                              torch.nn.Linear(128, 128), torch.nn.GELU(), torch.nn.Linear(128, 1))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(6):
        perm = torch.randperm(len(xt))
        for b in range(0, len(xt), 1024):
            j = perm[b: b + 1024]
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(xt[j])[:, 0], yt[j])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        p = torch.sigmoid(net(xv)[:, 0]).numpy()
    y = yv == 1

    def f1(t):
        pred = p > t
        return 2 * (pred & y).sum() / max(pred.sum() + y.sum(), 1)

    best = max(np.arange(0.2, 0.8, 0.05), key=f1)
    print(f"inputs {xt.shape[1]}, {len(xt)} training occurrences: val occurrence F1 "
          f"{f1(best):.4f} at threshold {best:.2f}")
    err = (p > best) != y
    for name, m in (("boundary deleted", y & bv), ("interior deleted", y & ~bv), ("kept", ~y)):
        for hn, h in (("visible", ~hv), ("hidden", hv)):
            mm_ = m & h
            if mm_.any():
                print(f"{name:16s} {hn:7s} share {mm_.mean():.3f} error {err[mm_].mean():.3f} "
                      f"share of errors {(err & mm_).sum() / max(err.sum(), 1):.3f}")


if __name__ == "__main__":
    main()

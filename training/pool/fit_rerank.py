#!/usr/bin/env python3
"""Fits the learned reranking score (`meshpad_pipeline::rerank::learned_score`) on candidate
pools written by `meshpad pool`.

The score is linear in standardised per-candidate features that the pipeline computes at
request time (`learned_features` in pipeline/src/rerank.rs, mirrored by `features` below).
It is fitted listwise: per item, a softmax over the valid candidates' scores is the
probability of choosing each, and the loss is the expected 3D Chamfer of the choice divided
by the item's mean candidate CD (so items weigh alike whatever their scale), plus an L2
penalty. Items with fewer than two valid candidates carry no ranking signal and are skipped.

Model selection is by k-fold cross-validation over items: the mean 3D CD of the candidate the
score picks on held-out items, against the stroke Chamfer rule (the shipped one) and the
oracle. The final fit on every item is printed as the Rust constants to paste into
rerank.rs.

    python3 training/pool/fit_rerank.py /work/state/pool/*.jsonl [--kinds scratch,edit] [--loss best]
"""

import argparse
import json
import math
import sys

import numpy as np

FEATURES = [
    "chamfer_1e3",
    "ln_chamfer",
    "precision",
    "recall",
    "silhouette_iou",
    "f_score",
    "ln_faces",
    "boundary_edge_ratio",
    "ln_non_manifold",
]


def features(s):
    """The candidate's features, as `learned_features` computes them."""
    p, r = s["precision"], s["recall"]
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return [
        s["chamfer_1e3"],
        math.log1p(s["chamfer_1e3"]),
        p,
        r,
        s["silhouette_iou"],
        f,
        math.log1p(s["faces"]),
        s["boundary_edge_ratio"],
        math.log1p(s["non_manifold_edges"]),
    ]


def load(paths, kinds):
    """Items as (features [n, F], cd [n], stroke chamfer [n], kind, index), valid candidates
    only, at least two per item."""
    items = []
    for path in paths:
        with open(path) as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    v = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a torn last line of a running pool
                if v.get("kind") not in kinds:
                    continue
                rows = [
                    (features(c["sketch"]), c["cd_1e3"])
                    for c in v["candidates"]
                    if c["valid"] and c["sketch"] is not None and c["cd_1e3"] is not None
                ]
                if len(rows) < 2:
                    continue
                x = np.array([r[0] for r in rows], dtype=np.float64)
                cd = np.array([r[1] for r in rows], dtype=np.float64)
                items.append((x, cd, v["kind"], v["index"]))
    return items


def fit(items, mean, scale, l2, loss="expected", steps=3000, lr=0.05):
    """Adam on a listwise loss; returns the weights. `expected`: the expected relative CD of
    the softmax choice; `best`: cross-entropy of the softmax against the item's lowest-CD
    candidate. Items are padded to one candidate count so a step is a few array operations."""
    n = max(len(cd) for _, cd, _, _ in items)
    z = np.zeros((len(items), n, len(FEATURES)))
    c = np.zeros((len(items), n))
    valid = np.zeros((len(items), n), dtype=bool)
    for k, (x, cd, _, _) in enumerate(items):
        z[k, : len(cd)] = (x - mean) / scale
        c[k, : len(cd)] = cd / cd.mean()
        valid[k, : len(cd)] = True
    best = np.zeros_like(c)
    best[np.arange(len(items)), np.where(valid, c, np.inf).argmin(axis=1)] = 1.0
    w = np.zeros(len(FEATURES))
    m = np.zeros_like(w)
    v = np.zeros_like(w)
    for t in range(1, steps + 1):
        s = np.where(valid, z @ w, -np.inf)
        p = np.exp(s - s.max(axis=1, keepdims=True))
        p /= p.sum(axis=1, keepdims=True)
        if loss == "expected":
            expected = (p * c).sum(axis=1, keepdims=True)
            # d E[c] / d s_i = p_i (c_i - E[c])
            ds = p * (c - expected)
        else:
            ds = p - best
        g = 2 * l2 * w + np.einsum("kn,knf->f", ds, z) / len(items)
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        w -= lr * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + 1e-8)
    return w


def pick(x, w, mean, scale):
    """Index the rule chooses: the highest score, ties to the lower stroke Chamfer, then the
    lower index (as `Rerank::choose`)."""
    s = ((x - mean) / scale) @ w
    best = 0
    for i in range(1, len(s)):
        if s[i] > s[best] or (s[i] == s[best] and x[i, 0] < x[best, 0]):
            best = i
    return best


def standardiser(items):
    allx = np.concatenate([x for x, _, _, _ in items])
    mean = allx.mean(axis=0)
    scale = allx.std(axis=0)
    scale[scale == 0] = 1.0
    return mean, scale


def bootstrap(diff, n=10000, seed=0):
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(diff), size=(n, len(diff)))
    means = diff[idx].mean(axis=1)
    return np.percentile(means, [2.5, 97.5])


def crossval(items, l2, loss, folds, seed=0):
    """Per held-out item: (learned CD, stroke-Chamfer CD, oracle CD, first CD)."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(items))
    out = np.zeros((len(items), 4))
    for k in range(folds):
        test = order[k::folds]
        train = [items[i] for j, i in enumerate(order) if j % folds != k]
        mean, scale = standardiser(train)
        w = fit(train, mean, scale, l2, loss)
        for i in test:
            x, cd, _, _ = items[i]
            out[i] = [
                cd[pick(x, w, mean, scale)],
                cd[int(np.argmin(x[:, 0]))],
                cd.min(),
                cd[0],
            ]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pools", nargs="+", help="shard-*.jsonl files")
    # Edits are scored in the sample's frame on the generated part alone, a different scale
    # and a different ranking problem from generation, which the evaluation's rule study
    # measures: the shipped fit reads generation items only.
    ap.add_argument("--kinds", default="scratch", help="item kinds to fit on")
    ap.add_argument("--eval-kinds", default="scratch", help="item kinds cross-validation scores")
    ap.add_argument("--l2", default="0.001,0.01,0.1", help="L2 penalties to compare")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--loss", choices=["expected", "best"], default="expected")
    args = ap.parse_args()
    kinds = set(args.kinds.split(","))
    eval_kinds = set(args.eval_kinds.split(","))
    items = load(args.pools, kinds | eval_kinds)
    fit_items = [it for it in items if it[2] in kinds]
    print(
        f"{len(items)} items with >= 2 valid candidates "
        f"({sum(it[2] == 'scratch' for it in items)} scratch, "
        f"{sum(it[2] == 'edit' for it in items)} edit); fitting on {sorted(kinds)}, "
        f"scored on {sorted(eval_kinds)}",
        file=sys.stderr,
    )
    if len(fit_items) < args.folds:
        sys.exit("too few items to fit")
    best = None
    for l2 in [float(v) for v in args.l2.split(",")]:
        cv = crossval(fit_items, l2, args.loss, args.folds)
        mask = np.array([it[2] in eval_kinds for it in fit_items])
        cv = cv[mask]
        diff = cv[:, 0] - cv[:, 1]
        lo, hi = bootstrap(diff)
        print(
            f"{args.loss} l2 {l2:g}: {len(cv)} held-out items: learned {cv[:, 0].mean():.2f}, "
            f"stroke-chamfer {cv[:, 1].mean():.2f}, first {cv[:, 3].mean():.2f}, "
            f"oracle {cv[:, 2].mean():.2f}; learned - stroke-chamfer {diff.mean():+.2f} "
            f"[{lo:+.2f}, {hi:+.2f}]"
        )
        if best is None or cv[:, 0].mean() < best[1]:
            best = (l2, cv[:, 0].mean())
    l2 = best[0]
    mean, scale = standardiser(fit_items)
    w = fit(fit_items, mean, scale, l2, args.loss)
    fmt = lambda a: "[" + ", ".join(f"{v:.6}" for v in a) + "]"
    print(f"\nfinal fit on {len(fit_items)} items, {args.loss} loss, l2 {l2:g}:")
    for name, wi in zip(FEATURES, w):
        print(f"  {name:22s} {wi:+.4f}")
    n = len(FEATURES)
    print(f"\npub const LEARNED_MEAN: [f64; {n}] = {fmt(mean)};")
    print(f"pub const LEARNED_SCALE: [f64; {n}] = {fmt(scale)};")
    print(f"pub const LEARNED_WEIGHTS: [f64; {n}] = {fmt(w)};")


if __name__ == "__main__":
    main()

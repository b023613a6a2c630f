#!/usr/bin/env python3
"""Reranking rules that read the candidates in 3D, scored on one `meshpad eval` report.

The report's per-sample `pairwise_cd_1e3` (candidates against each other) and each candidate's
`neighbour_cd_1e3` (against the retrieved training shapes) let a rule be judged without
decoding again:

- stroke-chamfer: the shipped rule, the lowest stroke Chamfer;
- consensus: minimum Bayes risk, the candidate with the lowest mean 3D Chamfer to the other
  valid candidates (the medoid);
- neighbour-K: the lowest mean 3D Chamfer to the K nearest retrieved training shapes;
- rank sums of the stroke Chamfer with either (each rank among the sample's candidates);
- oracle: the lowest 3D Chamfer to the target, what no rule can beat.

Each rule's CD at each candidate count (the first N candidates, as a run with N candidates
samples them), paired per sample against the stroke Chamfer at `--baseline` candidates with a
bootstrap 95% interval:

    python3 training/pool/consensus_study.py REPORT.json [--counts 4,8,16] [--baseline 8]
"""

import argparse
import json

import numpy as np


def ranks(values):
    """Average ranks (0 = smallest)."""
    v = np.asarray(values, dtype=float)
    order = np.argsort(v, kind="stable")
    out = np.empty(len(v))
    i = 0
    while i < len(v):
        j = i
        while j + 1 < len(v) and v[order[j + 1]] == v[order[i]]:
            j += 1
        out[order[i:j + 1]] = (i + j) / 2.0
        i = j + 1
    return out


def pair(m, a, b):
    if a == b:
        return 0.0
    a, b = min(a, b), max(a, b)
    return m[a][b]


def choose(sample, n, rule):
    cands = sample["candidates"][:n]
    valid = [i for i, c in enumerate(cands) if c["cd_1e3"] is not None and c["sketch_cd_1e3"] is not None]
    if not valid:
        return None
    stroke = np.array([cands[i]["sketch_cd_1e3"] for i in valid])
    if rule == "stroke-chamfer":
        key = stroke
    elif rule == "oracle":
        key = np.array([cands[i]["cd_1e3"] for i in valid])
    elif rule.startswith("consensus") or rule.startswith("stroke+consensus"):
        m = sample["pairwise_cd_1e3"]
        cons = []
        for i in valid:
            d = [pair(m, i, j) for j in valid if j != i]
            d = [x for x in d if x is not None]
            cons.append(np.mean(d) if d else np.inf)
        cons = np.array(cons)
        key = cons if rule == "consensus" else ranks(stroke) + ranks(cons)
    elif "neighbour" in rule:
        k = int(rule.rsplit("-", 1)[1])
        near = np.array([np.mean([x for x in cands[i]["neighbour_cd_1e3"][:k] if x is not None] or [np.inf])
                         for i in valid])
        key = near if rule.startswith("neighbour") else ranks(stroke) + ranks(near)
    else:
        raise SystemExit(f"unknown rule {rule}")
    # Ties to the lower stroke Chamfer, then the lower index, as pipeline::rerank does.
    best = min(range(len(valid)), key=lambda j: (key[j], stroke[j], valid[j]))
    return cands[valid[best]]["cd_1e3"]


def bootstrap(diff, reps=10000, seed=0):
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(diff), size=(reps, len(diff)))
    means = diff[idx].mean(axis=1)
    return np.percentile(means, 2.5), np.percentile(means, 97.5)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("report")
    ap.add_argument("--counts", default="4,8,16")
    ap.add_argument("--baseline", type=int, default=8)
    ap.add_argument("--json", help="write the table here too")
    args = ap.parse_args()
    samples = json.load(open(args.report))["per_sample"]
    rules = ["stroke-chamfer", "consensus", "stroke+consensus", "neighbour-1", "neighbour-4",
             "stroke+neighbour-1", "stroke+neighbour-4", "oracle"]
    counts = [int(c) for c in args.counts.split(",")]
    base = [choose(s, args.baseline, "stroke-chamfer") for s in samples]
    rows = []
    print(f"{len(samples)} samples; paired against stroke-chamfer at {args.baseline} candidates")
    print(f"{'rule':<22}{'n':>4}{'CD':>9}{'vs base':>9}  95% interval")
    for rule in rules:
        for n in counts:
            got = [choose(s, n, rule) for s in samples]
            keep = [i for i, (g, b) in enumerate(zip(got, base)) if g is not None and b is not None]
            g = np.array([got[i] for i in keep])
            b = np.array([base[i] for i in keep])
            lo, hi = bootstrap(g - b)
            rows.append({"rule": rule, "candidates": n, "samples": len(keep), "cd_1e3": g.mean(),
                         "vs_baseline": (g - b).mean(), "interval": [lo, hi]})
            print(f"{rule:<22}{n:>4}{g.mean():>9.2f}{(g - b).mean():>+9.2f}  ({lo:+.2f}, {hi:+.2f})")
    if args.json:
        json.dump(rows, open(args.json, "w"), indent=1)


if __name__ == "__main__":
    main()

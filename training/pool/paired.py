#!/usr/bin/env python3
"""Paired comparison of two methods per sample: mean difference (A - B) and a bootstrap 95%
interval over samples.

Either two per-sample lists (JSON arrays or one number a line; null or empty entries drop
that sample from both):

    python3 training/pool/paired.py a.json b.json

or two `meshpad eval` reports of the same samples and one per-sample field (two models, two
holds):

    python3 training/pool/paired.py --reports new/report.json shipped/report.json --field cd_1e3

or one `meshpad eval` report and two reranking rules, each sample's CD being that of the
candidate the rule picks among the sample's candidates (as the report's rerank study does):

    python3 training/pool/paired.py --report eval/report.json --rules learned,stroke-chamfer

or two `meshpad eval --deletion-only` studies of the same samples (two deletion models), one
rule of theirs (its index in `rules`) and one per-sample list (vertex_f1, face_f1,
opened_edges, damage_edges):

    python3 training/pool/paired.py --deletion new/deletion.json shipped/deletion.json \
        --rule 1 --field vertex_f1

`--candidates N` ranks only each sample's first N candidates. The learned rule reads the
constants of pipeline/src/rerank.rs through training/pool/fit_rerank.py's feature list, so a
report written before the rule existed can still be scored against it.
"""

import argparse
import json
import os
import re
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fit_rerank import features  # noqa: E402

RERANK_RS = os.path.join(os.path.dirname(__file__), "..", "..", "pipeline", "src", "rerank.rs")


def read_list(path):
    with open(path) as f:
        text = f.read().strip()
    if text.startswith("["):
        vals = json.loads(text)
    else:
        vals = [None if t.strip() in ("", "null", "None") else float(t) for t in text.splitlines()]
    return [None if v is None else float(v) for v in vals]


def rust_consts():
    """LEARNED_MEAN, LEARNED_SCALE and LEARNED_WEIGHTS as rerank.rs has them."""
    text = open(RERANK_RS).read()
    out = {}
    for name in ("LEARNED_MEAN", "LEARNED_SCALE", "LEARNED_WEIGHTS"):
        m = re.search(name + r": \[f64; (\d+)\] = \[([^\]]*)\];", text, re.S)
        if m is None:
            sys.exit(f"{name} not found in {RERANK_RS}")
        body = m.group(2).strip()
        if ";" in body:  # `[v; n]`
            v, n = body.split(";")
            out[name] = np.full(int(n), float(v))
        else:
            out[name] = np.array([float(v) for v in body.replace("\n", " ").split(",") if v.strip()])
    return out


def sketch_of(c):
    """The rules' inputs of a report candidate; None when invalid. Reports written before the
    edge counts existed lack them: the learned rule then cannot be scored."""
    if any(c.get(k) is None for k in ("sketch_cd_1e3", "stroke_precision", "stroke_recall",
                                      "silhouette_iou")):
        return None
    return {
        "chamfer_1e3": c["sketch_cd_1e3"],
        "precision": c["stroke_precision"],
        "recall": c["stroke_recall"],
        "silhouette_iou": c["silhouette_iou"],
        "faces": c.get("scored_faces"),
        "boundary_edge_ratio": c.get("boundary_edge_ratio"),
        "non_manifold_edges": c.get("non_manifold_edges"),
    }


def choose(rule, cands, consts):
    """Index of the candidate `rule` picks (None when none is valid), as `Rerank::choose`."""
    valid = [(i, s) for i, s in ((i, sketch_of(c)) for i, c in enumerate(cands)) if s is not None]
    if not valid:
        return None

    def f_score(s):
        p, r = s["precision"], s["recall"]
        return 2 * p * r / (p + r) if p + r > 0 else 0.0

    if rule == "stroke-chamfer":
        key = [(s["chamfer_1e3"], 0.0) for _, s in valid]
    elif rule == "silhouette":
        key = [(-s["silhouette_iou"], s["chamfer_1e3"]) for _, s in valid]
    elif rule == "f-score":
        key = [(-f_score(s), s["chamfer_1e3"]) for _, s in valid]
    elif rule == "learned":
        if any(s["faces"] is None for _, s in valid):
            sys.exit("the report has no edge counts per candidate: rerun meshpad eval")
        mean, scale, w = consts["LEARNED_MEAN"], consts["LEARNED_SCALE"], consts["LEARNED_WEIGHTS"]
        key = [(-float(((np.array(features(s)) - mean) / scale) @ w), s["chamfer_1e3"])
               for _, s in valid]
    elif rule == "oracle":
        return min(
            (i for i, c in enumerate(cands) if c.get("cd_1e3") is not None),
            key=lambda i: cands[i]["cd_1e3"],
            default=None,
        )
    else:
        sys.exit(f"rule {rule} is not scored here")
    j = min(range(len(valid)), key=lambda j: (key[j][0], key[j][1], valid[j][0]))
    return valid[j][0]


def from_report(path, rules, candidates):
    report = json.load(open(path))
    consts = rust_consts() if "learned" in rules else None
    lists = [[] for _ in rules]
    for s in report["per_sample"]:
        cands = s["candidates"][:candidates] if candidates else s["candidates"]
        for k, rule in enumerate(rules):
            i = choose(rule, cands, consts)
            lists[k].append(None if i is None else cands[i]["cd_1e3"])
    return lists


def from_reports(path, field):
    """(sample key, value of `field`) per sample of a report; None where it has none."""
    report = json.load(open(path))
    return [((s["index"], s["category"], s["view"]), s.get(field)) for s in report["per_sample"]]


def from_deletion(path, rule, field):
    """(sample key, `field` of rule number `rule`) per sample of a deletion study, and the rule."""
    study = json.load(open(path))
    return ([((s["index"], s["category"]), s[field][rule]) for s in study["per_sample"]],
            study["rules"][rule]["rule"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("lists", nargs="*", help="two per-sample lists: A and B")
    ap.add_argument("--report", help="a meshpad eval report.json")
    ap.add_argument("--reports", nargs=2, metavar=("A", "B"),
                    help="two meshpad eval report.json files of the same samples")
    ap.add_argument("--deletion", nargs=2, metavar=("A", "B"),
                    help="two meshpad eval --deletion-only deletion.json files of the same samples")
    ap.add_argument("--rule", type=int, default=0, help="rule index with --deletion")
    ap.add_argument("--field", default="cd_1e3",
                    help="per-sample field with --reports or --deletion")
    ap.add_argument("--rules", default="learned,stroke-chamfer", help="A,B with --report")
    ap.add_argument("--candidates", type=int, default=0, help="first N candidates only")
    ap.add_argument("--resamples", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.deletion:
        names = args.deletion
        (a, ra), (b, rb) = (from_deletion(d, args.rule, args.field) for d in args.deletion)
        if [k for k, _ in a] != [k for k, _ in b]:
            sys.exit("the studies do not hold the same samples in the same order")
        if ra != rb:
            sys.exit(f"rule {args.rule} differs between the studies: {ra} and {rb}")
        print(f"rule {args.rule}: {json.dumps(ra)}; field {args.field}")
        a, b = [v for _, v in a], [v for _, v in b]
    elif args.reports:
        names = args.reports
        a, b = (from_reports(r, args.field) for r in args.reports)
        if [s for s, _ in a] != [s for s, _ in b]:
            sys.exit("the reports do not hold the same samples in the same order")
        a, b = [v for _, v in a], [v for _, v in b]
    elif args.report:
        names = args.rules.split(",")
        if len(names) != 2:
            sys.exit("--rules takes two rules")
        a, b = from_report(args.report, names, args.candidates)
    elif len(args.lists) == 2:
        names = args.lists
        a, b = read_list(args.lists[0]), read_list(args.lists[1])
        if len(a) != len(b):
            sys.exit(f"the lists differ in length ({len(a)} and {len(b)})")
    else:
        sys.exit("give two lists or --report")
    pairs = np.array([(x, y) for x, y in zip(a, b) if x is not None and y is not None])
    if len(pairs) == 0:
        sys.exit("no sample has both values")
    diff = pairs[:, 0] - pairs[:, 1]
    rng = np.random.default_rng(args.seed)
    idx = rng.integers(0, len(diff), size=(args.resamples, len(diff)))
    lo, hi = np.percentile(diff[idx].mean(axis=1), [2.5, 97.5])
    print(
        f"{len(diff)} paired samples: {names[0]} {pairs[:, 0].mean():.3f}, "
        f"{names[1]} {pairs[:, 1].mean():.3f}; mean diff ({names[0]} - {names[1]}) "
        f"{diff.mean():+.3f}, bootstrap 95% [{lo:+.3f}, {hi:+.3f}] "
        f"({args.resamples} resamples, seed {args.seed}); "
        f"{names[0]} lower on {(diff < 0).sum()}, higher on {(diff > 0).sum()}"
    )


if __name__ == "__main__":
    main()

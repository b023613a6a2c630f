#!/usr/bin/env python3
"""Scores pool candidates with addition models and compares reranking rules that use them.

    python3 training/pool/score_candidates.py --data ALL --model ship=models/addition \\
        --model dpo=RUN/export [--items 150] [--out scores.jsonl]

ALL is `meshpad pool-dataset --all` output: every usable candidate of each item as a record,
listed in candidates.jsonl with its item, 3D CD and stroke Chamfer. For every record and
model this computes the sequence log-probability the shipped sampler draws from (head plus
speculator, `dpo.sequence_logps`, untempered) and its token count, then, per item, the 3D CD
of the candidate each rule picks:

- `stroke-chamfer`: the shipped rule (lowest stroke Chamfer);
- `logp:M`, `mean-logp:M`: highest sequence / per-token log-probability under model M;
- `reward:M-R`: highest DPO implicit reward, logp under M minus logp under R (a model
  preference-tuned from R ranks by it);
- `rank:A+B`: lowest sum of a candidate's ranks under two rules;
- `oracle`: lowest 3D CD.

Each rule is paired per item against the stroke Chamfer with a bootstrap 95% interval. This
is a study on training-split pools: a rule it favours still has to win on val in the product
before it ships.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
import meshpad_model as mm  # noqa: E402
from dpo import sequence_logps  # noqa: E402
from shards import Shards, collate_addition  # noqa: E402


def score(sh: Shards, model_dir: str, ids: list[int], batch: int) -> dict[int, tuple[float, int]]:
    model = mm.load_model_dir(model_dir, dtype=torch.float32).eval()
    out = {}
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        for k in range(0, len(ids), batch):
            chunk = ids[k:k + batch]
            b = collate_addition(sh, np.asarray(chunk))
            lp, _, count = sequence_logps(model, b)
            for r, v, n in zip(chunk, lp.tolist(), count.tolist()):
                out[r] = (float(v), int(n))
    return out


def bootstrap(diff: np.ndarray, resamples: int = 4000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    means = diff[rng.integers(0, len(diff), (resamples, len(diff)))].mean(1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def ranks(values: list[float]) -> np.ndarray:
    order = np.argsort(values, kind="stable")
    r = np.empty(len(values))
    r[order] = np.arange(len(values))
    return r


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="meshpad pool-dataset --all directory")
    ap.add_argument("--model", action="append", required=True, help="NAME=DIR, repeatable")
    ap.add_argument("--items", type=int, default=0, help="first N items only (0: all)")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--out", help="write per-record scores here (JSONL)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads or os.cpu_count() or 1)

    sh = Shards.load(a.data)
    listed = [json.loads(l) for l in open(Path(a.data) / "candidates.jsonl")]
    items: dict[tuple[int, int], list[dict]] = {}
    for c in listed:
        items.setdefault((c["train_seed"], c["index"]), []).append(c)
    keys = [k for k, v in items.items() if len(v) >= 2]
    if a.items:
        keys = keys[:a.items]
    ids = [c["record"] for k in keys for c in items[k]]
    models = dict(m.split("=", 1) for m in a.model)
    scores = {}
    for name, d in models.items():
        scores[name] = score(sh, d, ids, a.batch)
        print(f"scored {len(ids)} candidates of {len(keys)} items with {name}", flush=True)
    if a.out:
        with open(a.out, "w") as f:
            for k in keys:
                for c in items[k]:
                    row = dict(c)
                    for name in models:
                        row[f"logp_{name}"], row["tokens"] = scores[name][c["record"]]
                    f.write(json.dumps(row) + "\n")

    # Lower is better for every rule's key.
    rules = {"stroke-chamfer": lambda c: c["sketch_chamfer_1e3"]}
    for name in models:
        rules[f"logp:{name}"] = lambda c, n=name: -scores[n][c["record"]][0]
        rules[f"mean-logp:{name}"] = lambda c, n=name: -scores[n][c["record"]][0] / max(
            1, scores[n][c["record"]][1])
    names = list(models)
    for m in names:
        for r in names:
            if m != r:
                rules[f"reward:{m}-{r}"] = lambda c, m=m, r=r: -(
                    scores[m][c["record"]][0] - scores[r][c["record"]][0])
    base = list(rules)
    for other in base[1:]:
        rules[f"rank:stroke-chamfer+{other}"] = ("rank", "stroke-chamfer", other)

    def pick(rule, cands):
        if isinstance(rule, tuple):
            total = ranks([rules[rule[1]](c) for c in cands]) + ranks(
                [rules[rule[2]](c) for c in cands])
            return cands[int(np.argmin(total))]
        return min(cands, key=rule)

    chosen = {n: np.array([pick(r, items[k])["cd_1e3"] for k in keys]) for n, r in rules.items()}
    oracle = np.array([min(c["cd_1e3"] for c in items[k]) for k in keys])
    mean_all = np.array([np.mean([c["cd_1e3"] for c in items[k]]) for k in keys])
    ref = chosen["stroke-chamfer"]
    print(f"{len(keys)} items, {len(ids)} candidates; mean candidate CD {mean_all.mean():.1f}, "
          f"oracle {oracle.mean():.1f}")
    print(f"{'rule':58s} {'CD':>7s} {'vs stroke-chamfer (95% CI)':>30s}")
    for n, v in chosen.items():
        d = v - ref
        lo, hi = bootstrap(d)
        print(f"{n:58s} {v.mean():7.1f} {d.mean():+8.2f} ({lo:+.2f}, {hi:+.2f})")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Paired deletion figures of two `meshpad eval --deletion-only` runs over the same samples:
per rule, vertex and face F1 of each and the mean per-sample difference (B - A) with a 95%
bootstrap interval (2000 resamples, seed 0). Usage: paired_deletion.py A/deletion.json B/deletion.json"""
import json
import random
import sys

a, b = (json.load(open(p)) for p in sys.argv[1:3])
for k, (ra, rb) in enumerate(zip(a["rules"], b["rules"])):
    print(ra["rule"], {m: (round(ra[m], 4), round(rb[m], 4))
                       for m in ["vertex_f1", "face_f1", "damage_edges_mean"]})
    for m in ["vertex_f1", "face_f1"]:
        d = [pb[m][k] - pa[m][k] for pa, pb in zip(a["per_sample"], b["per_sample"])
             if pa[m][k] is not None and pb[m][k] is not None]
        random.seed(0)
        n = len(d)
        means = sorted(sum(d[random.randrange(n)] for _ in range(n)) / n for _ in range(2000))
        print(f"  {m}: B - A {sum(d) / n:+.4f}, 95% {means[50]:+.4f}..{means[1949]:+.4f}, "
              f"{n} samples, {sum(1 for x in d if x == 0)} unchanged")

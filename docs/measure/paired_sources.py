#!/usr/bin/env python3
"""Paired figures of `meshpad eval --sources both` reports: the product against plain
retrieval and against the model alone, per sample, with 95% bootstrap intervals of the mean
difference (2000 resamples, seed 0). Usage: paired_sources.py REPORT.json..."""
import json
import random
import sys


def boot(xs):
    random.seed(0)
    n = len(xs)
    means = sorted(sum(xs[random.randrange(n)] for _ in range(n)) / n for _ in range(2000))
    return round(sum(xs) / n, 2), round(means[50], 2), round(means[1949], 2)


for path in sys.argv[1:]:
    r = json.load(open(path))
    keys = ["samples", "product_cd_1e3", "model_cd_1e3", "library_cd_1e3",
            "library_won_fraction", "retrieval_cd_1e3", "library_s"]
    print(path, {k: r[k] for k in keys})
    ps = r["per_sample"]
    for other in ["retrieval_cd_1e3", "cd_1e3"]:
        ok = [p for p in ps if p["product_cd_1e3"] is not None and p[other] is not None]
        print(f"  product - {other}: mean, 95% interval", boot([p["product_cd_1e3"] - p[other] for p in ok]))

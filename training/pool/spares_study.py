#!/usr/bin/env python3
"""What spare seeds would give, simulated on a run whose candidates all ran to their ends.

Reads a `meshpad eval --json` report made with `--candidates N` (per-candidate `steps`,
`cd_1e3`, `neighbour_cd_1e3`, `sketch_cd_1e3`), and for each policy (K candidates needed, S
seeds, W places; W defaults to K as in the product) replays the request's timeline: seeds start in order, K at a time, each
occupying its place for its own decode steps (a candidate's tokens do not depend on when it
starts); the request ends at the step where the K-th candidate finishes, and every candidate
finished by then is reranked by the shipped rule (lowest mean 3D CD to the shape prior's
neighbours, ties and samples without neighbours by the stroke Chamfer). Prints per policy the
mean CD of the choice, the mean request length in decode steps, the candidate-steps decoded
(on a CPU whose decode is bound by arithmetic, the request's work) and the positions their
attention reads (each candidate's context grown by its mean tokens per step), each paired per sample against the baseline policy (K = S = 8) with a
bootstrap 95% interval.

    python3 training/pool/spares_study.py VAL16/report.json [--policies K:S[:W],...]
"""
import argparse
import json
import random


def choose(cands):
    """Index of the shipped rule's pick among (index, record) pairs, or None."""
    valid = [(i, c) for i, c in cands if c.get("cd_1e3") is not None and c.get("sketch_cd_1e3") is not None]
    if not valid:
        return None

    def key(ic):
        i, c = ic
        n = c.get("neighbour_cd_1e3")
        return (n if n is not None else float("inf"), c["sketch_cd_1e3"], i)

    return min(valid, key=key)[0]


def replay(cands, need, seeds, width):
    """(finished indices, steps to the end, candidate-steps) of one request under a policy."""
    cands = cands[:seeds]
    need = min(need, len(cands))
    places = []  # (end step, index)
    nxt = 0
    now = 0
    finished = []
    rows = 0
    ctx = 0.0
    start = {}

    def attend(i, t0, t1):
        # Positions attended over by candidate i's steps t0..t1 after its start: its context
        # grows by its mean tokens per step.
        c = cands[i]
        rate = c.get("tokens", 0) / max(1, c["steps"])
        a, b = t0 - start[i], t1 - start[i]
        return rate * (b * (b - 1) - a * (a - 1)) / 2
    while len(places) < width and nxt < len(cands):
        places.append((now + max(1, cands[nxt]["steps"]), nxt))
        start[nxt] = now
        nxt += 1
    while places:
        end = min(e for e, _ in places)
        rows += sum(min(e, end) - now for e, _ in places)
        ctx += sum(attend(i, now, end) for _, i in places)
        now = end
        done = [i for e, i in places if e == end]
        places = [(e, i) for e, i in places if e != end]
        finished += done
        if len(finished) >= need:
            return sorted(finished), now, rows, ctx
        for _ in done:
            if nxt < len(cands):
                places.append((now + max(1, cands[nxt]["steps"]), nxt))
                start[nxt] = now
                nxt += 1
    return sorted(finished), now, rows, ctx


def boot(diffs, n=4000, seed=0):
    rng = random.Random(seed)
    k = len(diffs)
    means = sorted(sum(rng.choice(diffs) for _ in range(k)) / k for _ in range(n))
    return means[int(0.025 * n)], means[int(0.975 * n)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("report")
    ap.add_argument("--policies", default="8:8,8:12,8:16,8:24,10:16,12:16,12:24,16:16")
    ap.add_argument("--base", default="8:8")
    a = ap.parse_args()
    r = json.load(open(a.report))
    samples = r["per_sample"]
    n_cands = min(len(s["candidates"]) for s in samples)
    if any(c.get("steps", 0) == 0 and c.get("tokens", 0) > 0 for s in samples for c in s["candidates"]):
        raise SystemExit("the report has no per-candidate steps: make it with a binary that records them")
    if any(c.get("dropped") for s in samples for c in s["candidates"]):
        raise SystemExit("the report has dropped candidates: make it without spare seeds")

    def run(policy):
        parts = list(map(int, policy.split(":")))
        need, seeds = parts[0], parts[1]
        width = parts[2] if len(parts) > 2 else need
        if seeds > n_cands:
            return None
        out = []
        for s in samples:
            cands = s["candidates"]
            fin, steps, rows, ctx = replay(cands, need, seeds, width)
            pick = choose([(i, cands[i]) for i in fin])
            cd = cands[pick]["cd_1e3"] if pick is not None else None
            out.append((cd, steps, rows, ctx))
        return out

    base = run(a.base)
    print(f"{len(samples)} samples, {n_cands} candidates each; baseline {a.base}")
    print("policy    CD     dCD (95%)              steps  dsteps%     rows   drows%   dctx%  invalid")
    for p in a.policies.split(","):
        res = run(p)
        if res is None:
            print(f"{p:8} (needs more candidates than the run has)")
            continue
        pairs = [(x[0], b[0]) for x, b in zip(res, base) if x[0] is not None and b[0] is not None]
        d = [x - y for x, y in pairs]
        lo, hi = boot(d)
        cd = sum(x for x, _ in pairs) / len(pairs)
        st = sum(x[1] for x in res) / len(res)
        bst = sum(b[1] for b in base) / len(base)
        rw = sum(x[2] for x in res) / len(res)
        brw = sum(b[2] for b in base) / len(base)
        inv = sum(1 for x in res if x[0] is None)
        cx = sum(x[3] for x in res) / sum(b[3] for b in base)
        print(f"{p:9} {cd:6.2f} {sum(d)/len(d):+6.2f} ({lo:+.2f}..{hi:+.2f})   {st:6.1f} {100*(st/bst-1):+6.1f}%  {rw:7.1f} {100*(rw/brw-1):+6.1f}%  {100*(cx-1):+6.1f}%  {inv}")


if __name__ == "__main__":
    main()

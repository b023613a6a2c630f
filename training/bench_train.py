"""Training throughput on synthetic batches (tokens/s of forward + backward + AdamW step).

    python3 training/bench_train.py --model addition|deletion [--batch 16] [--len 448]
        [--steps 6] [--threads 0] [--compile] [--no-bf16]

The batch is ``--batch`` sequences of ``--len`` tokens (sketch prefix excluded), the shape a
length-bucketed batch of that length has, with the schema 2 inputs (each sketch's view
features and, for the deletion model, per-token vertex features); tokens/s counts sequence
tokens, the unit of ``train.py``'s log. Prints one JSON line with the median step time and the median CPU time of
a step (process time, all threads): on a shared machine, wall time measures the neighbours too,
so compare variants by ``tokens_per_cpu_s`` at ``--threads 1``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

# Before torch loads OpenMP: on a machine shared with other jobs, spinning worker threads fight
# the neighbours for the cores; measured here under load, PASSIVE made 2-thread training several
# times faster (decode: 80 -> 460 tokens/s) and costs nothing measurable when the machine is idle.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import meshpad_model as mm  # noqa: E402
import train  # noqa: E402
from synth_data import random_runs, random_window_counts, runs_to_tokens  # noqa: E402


def synthetic_batch(model_type: str, batch: int, length: int, seed: int = 0,
                    vertex_features: int = mm.VERTEX_FEATURES) -> dict:
    """A batch shaped like a real one: valid layouts cut to ``length`` tokens, each sketch with
    a view (schema 2) and, for deletion, ``vertex_features`` per token (0 = none)."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(batch):
        seq = runs_to_tokens(random_runs(rng, length // 10 + 4, 3, 9))
        rows.append(seq)
    bitmap = torch.from_numpy((rng.random((batch, 2, 128, 128)) < 0.04).astype(np.float32))
    views = np.stack([rng.uniform(-90, 90, batch), rng.uniform(0, 60, batch)], 1)
    view = torch.from_numpy(mm.view_features(views))
    if model_type == "addition":
        toks, runs, segs, tgts = [], [], [], []
        for s in rows:
            kept = s[: length // 3]
            t, r, g = mm.addition_layout(kept, s[length // 3 : length - 2])
            t, r, g = t[:length], r[:length], g[:length]
            tg = np.full(length, -100)
            k = len(kept)
            tg[k : length - 1] = t[k + 1 :]
            toks.append(t), runs.append(r), segs.append(g), tgts.append(tg)
        toks, runs, segs = map(np.stack, (toks, runs, segs))
        sb = np.concatenate([np.full(len(p), i) for i, p in
                             enumerate(mm.speculator_positions(r, g) for r, g in zip(runs, segs))])
        st = np.concatenate([mm.speculator_positions(r, g) for r, g in zip(runs, segs)])
        return {"bitmap": bitmap, "view": view, "tokens": torch.from_numpy(toks),
                "runs": torch.from_numpy(runs),
                "segs": torch.from_numpy(segs), "targets": torch.from_numpy(np.stack(tgts)),
                "spec_b": torch.from_numpy(sb), "spec_t": torch.from_numpy(st),
                "spec_y": torch.from_numpy(toks[sb, st + 2]),
                "spec_z": torch.from_numpy(toks[sb, st + 3])}
    toks, runs = zip(*(mm.deletion_layout(s[: length - 2]) for s in rows))
    toks, runs = np.stack(toks), np.stack(runs)
    occ = [mm.vertex_occurrences(r) for r in runs]
    ob = np.concatenate([np.full(len(o), i) for i, o in enumerate(occ)])
    ot = np.concatenate(occ)
    feats = None
    if vertex_features:
        # counts of the whole sequence, cut like its tokens; zeros on bos and eos
        f = np.zeros((batch, length, vertex_features), np.float32)
        for i, s in enumerate(rows):
            c = random_window_counts(rng, s)[: length - 2]
            f[i, 1 : length - 1] = mm.vertex_feature_values(c)
        feats = torch.from_numpy(f)
    return {"bitmap": bitmap, "view": view, "features": feats, "tokens": torch.from_numpy(toks),
            "runs": torch.from_numpy(runs),
            "occ_b": torch.from_numpy(ob), "occ_t": torch.from_numpy(ot),
            "labels": torch.from_numpy((rng.random(len(ot)) < 0.3).astype(np.float32)),
            "lengths": torch.full((batch,), toks.shape[1])}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", choices=["addition", "deletion"], default="addition")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--len", type=int, default=448)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--compile", action="store_true")
    ap.add_argument("--no-bf16", action="store_true")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads or os.cpu_count() or 1)
    cfg = mm.MeshPadConfig.default(a.model)
    model = mm.build_model(cfg)
    model.init_weights(0)
    opt = torch.optim.AdamW(train.param_groups(model, 0.05), lr=1e-4, betas=(0.9, 0.95))
    b = synthetic_batch(a.model, a.batch, a.len, vertex_features=cfg.vertex_features)

    def loss_fn(b):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=not a.no_bf16):
            if a.model == "addition":
                return train.addition_losses(model, b, 1.0)
            return train.deletion_losses(model, b)

    fn = torch.compile(loss_fn, dynamic=True) if a.compile else loss_fn
    times, cpu = [], []
    for i in range(a.steps + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(b)
        out["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    step = statistics.median(times[1:])
    cpu_step = statistics.median(cpu[1:])
    n = a.batch * a.len
    print(json.dumps({"model": a.model, "batch": a.batch, "len": a.len, "tokens_per_step": n,
                      "step_s": round(step, 4), "tokens_per_s": round(n / step),
                      "cpu_s_per_step": round(cpu_step, 4),
                      "tokens_per_cpu_s": round(n / cpu_step),
                      "first_step_s": round(times[0], 2), "threads": torch.get_num_threads(),
                      "compile": a.compile, "bf16": not a.no_bf16,
                      "load_avg": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()

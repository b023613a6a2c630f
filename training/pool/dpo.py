#!/usr/bin/env python3
"""Preference fine-tuning (DPO) of the addition model on pool pairs.

    python3 training/pool/dpo.py --pairs DATA --init-from models/addition --out RUN \
        [--beta 0.1] [--sft-weight 1.0] [--lr 2e-5] [--epochs 1] [--pairs-per-step 4]

DATA is `meshpad pool-dataset --pairs` output: records 2k and 2k+1 share one input (sketch,
view, kept mesh); 2k's target is the item's candidate nearest the ground truth, 2k+1's the
farthest. The loss is DPO's (Rafailov et al. 2023) on the sequence log-probability the
shipped sampler draws from: the head's log-probabilities of every generated token except the
y and z of each vertex, which the speculator draws (so its log-probabilities stand in for
them), against a frozen copy of the starting model; plus `--sft-weight` times the chosen
sequence's per-token negative log-likelihood, which keeps the chosen outputs likely in absolute
terms (DPO alone can lower both). Writes RUN/export (config.json + model.safetensors, bf16) and
RUN/log.csv; RUN/checkpoint.pt every `--checkpoint-every` steps, from which a rerun with the
same arguments resumes.
"""

from __future__ import annotations

import argparse
import copy
import csv
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import meshpad_model as mm  # noqa: E402
from export import export_model  # noqa: E402
from shards import Shards, collate_addition  # noqa: E402


def sequence_logps(model, b: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per row: the sampler's log-probability of the target, its head NLL sum and its count."""
    out = model(b["bitmap"], b["tokens"], b["runs"], b["segs"], b["spec_b"], b["spec_t"],
                view=b["view"])
    targets = b["targets"]
    mask = targets != -100
    lp = out["logits"].float().log_softmax(-1)
    tok = lp.gather(-1, targets.clamp(min=0).unsqueeze(-1)).squeeze(-1) * mask
    nll = -(tok.sum(1))
    count = mask.sum(1)
    rows = torch.zeros(targets.shape[0], dtype=lp.dtype)
    if b["spec_b"].numel():
        # The head's predictions of y and z (at positions t+1 and t+2 of a vertex whose x is
        # predicted at t) are not what the sampler draws: the speculator's are.
        head_yz = torch.zeros_like(mask)
        head_yz[b["spec_b"], b["spec_t"] + 1] = True
        head_yz[b["spec_b"], b["spec_t"] + 2] = True
        tok = tok.masked_fill(head_yz, 0.0)
        sy = out["spec_y"].float().log_softmax(-1).gather(-1, b["spec_y"][:, None]).squeeze(-1)
        sz = out["spec_z"].float().log_softmax(-1).gather(-1, b["spec_z"][:, None]).squeeze(-1)
        rows = rows.index_add(0, b["spec_b"], sy + sz)
    return tok.sum(1) + rows, nll, count


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", required=True, help="meshpad pool-dataset --pairs directory")
    ap.add_argument("--init-from", required=True, help="model directory to start from")
    ap.add_argument("--out", required=True, help="run directory")
    ap.add_argument("--beta", type=float, default=0.1)
    ap.add_argument("--sft-weight", type=float, default=1.0)
    ap.add_argument("--lr", type=float, default=2e-5)
    ap.add_argument("--epochs", type=float, default=1.0)
    ap.add_argument("--pairs-per-step", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--no-bf16", action="store_true")
    ap.add_argument("--checkpoint-every", type=int, default=20)
    a = ap.parse_args(argv)

    torch.set_num_threads(a.threads or os.cpu_count() or 1)
    torch.manual_seed(a.seed)
    sh = Shards.load(a.pairs)
    if sh.count % 2:
        raise SystemExit(f"{a.pairs}: {sh.count} records, not pairs (use --pairs)")
    n_pairs = sh.count // 2
    policy = mm.load_model_dir(a.init_from, dtype=torch.float32)
    ref = copy.deepcopy(policy).eval()
    for p in ref.parameters():
        p.requires_grad_(False)
    policy.train()
    opt = torch.optim.AdamW(policy.parameters(), lr=a.lr, weight_decay=0.0)
    steps = max(1, int(round(a.epochs * n_pairs / a.pairs_per_step)))
    warm = max(1, steps // 20)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / warm) * 0.5 * (1 + np.cos(np.pi * min(s, steps) / steps)))
    amp = not a.no_bf16
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    order = np.concatenate([rng.permutation(n_pairs) for _ in range(int(np.ceil(a.epochs)) + 1)])
    ckpt = out / "checkpoint.pt"
    start = 0
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        policy.load_state_dict(state["policy"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        start = state["step"]
        print(f"resumed at step {start}", flush=True)
    log = open(out / "log.csv", "a" if start else "w", newline="")
    w = csv.writer(log)
    if not start:
        w.writerow(["step", "elapsed_s", "lr", "loss", "dpo", "sft", "margin", "accuracy",
                    "chosen_shift", "rejected_shift"])
    t0 = time.time()
    print(f"dpo: {n_pairs} pairs, {steps} steps of {a.pairs_per_step}, beta {a.beta}, "
          f"sft weight {a.sft_weight}, lr {a.lr}", flush=True)
    for step in range(start, steps):
        pairs = order[step * a.pairs_per_step:(step + 1) * a.pairs_per_step]
        ids = np.concatenate([2 * pairs, 2 * pairs + 1])
        b = collate_addition(sh, ids)
        k = len(pairs)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            with torch.no_grad():
                ref_lp, _, _ = sequence_logps(ref, b)
            lp, nll, count = sequence_logps(policy, b)
        shift = lp - ref_lp
        margin = shift[:k] - shift[k:]
        dpo = -F.logsigmoid(a.beta * margin).mean()
        sft = (nll[:k] / count[:k].clamp(min=1)).mean()
        loss = dpo + a.sft_weight * sft
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        sched.step()
        w.writerow([step + 1, f"{time.time() - t0:.1f}", f"{sched.get_last_lr()[0]:.3e}",
                    f"{loss.item():.5f}", f"{dpo.item():.5f}", f"{sft.item():.5f}",
                    f"{margin.mean().item():.3f}", f"{(margin > 0).float().mean().item():.3f}",
                    f"{shift[:k].mean().item():.3f}", f"{shift[k:].mean().item():.3f}"])
        log.flush()
        if (step + 1) % 10 == 0 or step + 1 == steps:
            print(f"step {step + 1}/{steps} {time.time() - t0:.0f}s loss {loss.item():.4f} "
                  f"dpo {dpo.item():.4f} sft {sft.item():.4f} margin {margin.mean().item():.2f}",
                  flush=True)
        if (step + 1) % a.checkpoint_every == 0 and step + 1 < steps:
            tmp = ckpt.with_suffix(".tmp")
            torch.save({"policy": policy.state_dict(), "opt": opt.state_dict(),
                        "sched": sched.state_dict(), "step": step + 1}, tmp)
            tmp.replace(ckpt)
    policy.eval()
    export_model(policy, out / "export", torch.bfloat16)
    print(f"exported {out / 'export'}", flush=True)


if __name__ == "__main__":
    main()

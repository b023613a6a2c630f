"""Train the MeshPad addition or deletion network on ``meshpad dataset`` shards.

    python3 training/train.py --model addition|deletion --data DIR --out RUN_DIR
        [--val DIR] [--time-budget-min M] [--batch-tokens N] [--resume] [--threads T]

Losses (MODEL_SPEC.md section 3): addition = cross-entropy of ``head`` on every next token of the
generated segment + the speculator's teacher-forced y and z cross-entropies (trained jointly);
deletion = binary cross-entropy per vertex occurrence (1 = delete).

The learning rate is a function of elapsed / budget (linear warm-up, then cosine decay to a
floor), so a run sized in minutes reaches its floor exactly when its time is up, whatever the
machine's speed. The run directory gets ``checkpoint.pt`` (every ``--ckpt-min`` minutes and at
the end), ``log.csv`` (training), ``val.csv`` (validation at checkpoints), ``loss.png``,
``summary.json`` and ``export/{config.json, model.safetensors}`` (bf16).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

# Before torch loads OpenMP: on a machine shared with other jobs, spinning worker threads fight
# the neighbours for the cores; measured here under load, PASSIVE made 2-thread training several
# times faster (decode: 80 -> 460 tokens/s) and costs nothing measurable when the machine is idle.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))

import meshpad_model as mm  # noqa: E402
from export import export_model  # noqa: E402
from shards import Shards, collate_addition, collate_deletion, make_batches  # noqa: E402

LOG_FIELDS = ["step", "elapsed_s", "lr", "loss", "head", "spec_y", "spec_z", "del_bce",
              "tokens", "tokens_per_s", "target_tokens_per_s"]
VAL_FIELDS = ["step", "elapsed_s", "loss", "head", "spec_y", "spec_z", "head_acc", "del_bce",
              "del_f1"]


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", choices=["addition", "deletion"], required=True)
    ap.add_argument("--data", required=True, help="training dataset directory (manifest.json)")
    ap.add_argument("--out", required=True, help="run directory")
    ap.add_argument("--val", help="validation dataset directory")
    ap.add_argument("--time-budget-min", type=float, default=60.0)
    ap.add_argument("--max-steps", type=int, default=0, help="stop after N steps (0 = by time)")
    ap.add_argument("--batch-tokens", type=int, default=8192,
                    help="token budget per batch incl. sketch prefix and padding")
    ap.add_argument("--resume", action="store_true", help="continue RUN_DIR/checkpoint.pt")
    ap.add_argument("--init-from", metavar="MODEL_DIR",
                    help="warm start from an exported model directory (any schema version): "
                         "tensors with the same name and shape are copied, new input "
                         "projections start at zero so step 0 computes what that model did")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = all cores)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    ap.add_argument("--no-bf16", action="store_true", help="disable bf16 autocast")
    ap.add_argument("--compile", action="store_true", help="torch.compile the loss function")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--min-lr-ratio", type=float, default=0.05, help="floor = lr * ratio")
    ap.add_argument("--warmup-frac", type=float, default=0.03, help="share of the budget")
    ap.add_argument("--weight-decay", type=float, default=0.05)
    ap.add_argument("--clip", type=float, default=1.0)
    ap.add_argument("--spec-weight", type=float, default=1.0, help="weight of y and z losses")
    ap.add_argument("--ckpt-min", type=float, default=5.0)
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--val-samples", type=int, default=256)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--export-dtype", default="bf16", choices=["bf16", "f16", "f32"])
    # sizes (defaults: MODEL_SPEC.md section 5); ignored on --resume (the checkpoint decides)
    for name, default in [("d-model", 256), ("n-heads", 8), ("d-ff", 1024),
                          ("sketch-layers", 2), ("layers", 4), ("max-seq-len", 2048)]:
        ap.add_argument(f"--{name}", type=int, default=default)
    return ap.parse_args(argv)


def lr_at(frac: float, peak: float, floor_ratio: float, warmup: float) -> float:
    """Warm-up then cosine decay as a function of the elapsed share of the budget."""
    frac = min(max(frac, 0.0), 1.0)
    if warmup > 0 and frac < warmup:
        return peak * max(frac / warmup, 0.01)
    q = (frac - warmup) / max(1e-9, 1.0 - warmup)
    floor = peak * floor_ratio
    return floor + (peak - floor) * 0.5 * (1.0 + math.cos(math.pi * q))


def param_groups(model, weight_decay: float):
    """Weight decay on matrices of linear layers only (not on norms, biases, embeddings)."""
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        is_matrix = p.ndim == 2 and name.endswith(".weight") and ".emb." not in name
        (decay if is_matrix else no_decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay},
            {"params": no_decay, "weight_decay": 0.0}]


def warm_start(model, model_dir: Path) -> dict:
    """Copies ``model_dir``'s tensors into ``model`` by name; zeroes the camera and vertex
    projections that the old model lacks (so they start as a no-op and are learned), and widens
    a vertex projection trained on fewer features (the 6 window counts) to the model's: the old
    columns copied, the new ones zero, so the warm-started model computes what the old one did
    until it learns to use the new inputs."""
    from safetensors.torch import load_file

    src = load_file(str(model_dir / "model.safetensors"))
    own = model.state_dict()
    copied, fresh = [], []
    with torch.no_grad():
        for name, p in own.items():
            if (name == "embed.vertex.weight" and name in src and src[name].ndim == 2
                    and src[name].shape[0] == p.shape[0] and src[name].shape[1] < p.shape[1]):
                p.zero_()
                p[:, : src[name].shape[1]] = src[name].to(p.dtype)
                copied.append(name)
                fresh.append(f"{name}[:, {src[name].shape[1]}:]")
            elif name in src:
                if tuple(src[name].shape) != tuple(p.shape):
                    raise SystemExit(f"--init-from: {name} has shape {tuple(src[name].shape)}, "
                                     f"the model {tuple(p.shape)}")
                p.copy_(src[name].to(p.dtype))
                copied.append(name)
            else:
                if name.startswith("sketch.view.") or name.startswith("embed.vertex."):
                    p.zero_()
                fresh.append(name)
    extra = sorted(set(src) - set(own))
    if extra:
        raise SystemExit(f"--init-from: tensors the model does not have: {extra}")
    old_cfg = json.loads((model_dir / "config.json").read_text())
    print(f"warm start from {model_dir}: {len(copied)} tensors copied, new: {fresh}", flush=True)
    return {"dir": str(model_dir), "copied": len(copied), "new": fresh,
            "config": old_cfg}


def to_device(batch: dict, device) -> dict:
    return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v)
            for k, v in batch.items()}


def addition_losses(model, b: dict, spec_weight: float) -> dict:
    out = model(b["bitmap"], b["tokens"], b["runs"], b["segs"], b["spec_b"], b["spec_t"],
                view=b["view"])
    v = model.cfg.vocab_size
    head = F.cross_entropy(out["logits"].float().reshape(-1, v), b["targets"].reshape(-1),
                           ignore_index=-100)
    if b["spec_b"].numel():
        sy = F.cross_entropy(out["spec_y"].float(), b["spec_y"])
        sz = F.cross_entropy(out["spec_z"].float(), b["spec_z"])
    else:
        sy = sz = head.new_zeros(())
    mask = b["targets"] != -100
    correct = ((out["logits"].argmax(-1) == b["targets"]) & mask).sum()
    return {"loss": head + spec_weight * (sy + sz), "head": head, "spec_y": sy, "spec_z": sz,
            "correct": correct}


def deletion_losses(model, b: dict) -> dict:
    logits = model(b["bitmap"], b["tokens"], b["runs"], b["occ_b"], b["occ_t"], b["lengths"],
                   view=b["view"], feats=b["features"])
    bce = F.binary_cross_entropy_with_logits(logits.float(), b["labels"])
    pred = logits.float() > 0
    lab = b["labels"] > 0.5
    return {"loss": bce, "del_bce": bce, "tp": (pred & lab).sum(), "fp": (pred & ~lab).sum(),
            "fn": (~pred & lab).sum()}


class Trainer:
    def __init__(self, args):
        self.args = args
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(args.threads or os.cpu_count() or 1)
        if args.device == "auto":
            self.device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
        else:
            self.device = torch.device(args.device)
        self.amp = not args.no_bf16
        self.train = Shards.load(args.data)
        self.val = Shards.load(args.val) if args.val else None
        ckpt_path = self.out / "checkpoint.pt"
        self.ckpt = None
        if args.resume and ckpt_path.exists():
            self.ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
            cfg = mm.MeshPadConfig.from_dict(self.ckpt["config"])
        else:
            sizes = dict(d_model=args.d_model, n_heads=args.n_heads, d_ff=args.d_ff,
                         sketch_layers=args.sketch_layers, layers=args.layers,
                         max_seq_len=args.max_seq_len, image_size=self.train.image_size)
            if args.init_from:
                # a warm start takes its sizes from the model it starts from
                old = json.loads((Path(args.init_from) / "config.json").read_text())
                sizes = {k: old[k] for k in (*sizes, "patch_size")}
            cfg = mm.MeshPadConfig.default(args.model, **sizes)
        if cfg.model_type != args.model:
            raise SystemExit(f"checkpoint is a {cfg.model_type} model, --model {args.model}")
        if cfg.image_size != self.train.image_size:
            raise SystemExit("dataset image_size differs from the model's")
        self.cfg = cfg
        self.model = mm.build_model(cfg)
        self.model.init_weights(args.seed)
        self.init_from = None
        if args.init_from and self.ckpt is None:
            self.init_from = warm_start(self.model, Path(args.init_from))
        self.model.to(self.device)
        fused = self.device.type == "cuda"
        self.opt = torch.optim.AdamW(param_groups(self.model, args.weight_decay), lr=args.lr,
                                     betas=(0.9, 0.95), eps=1e-8, fused=fused)
        self.step, self.elapsed, self.tokens, self.epoch, self.cursor = 0, 0.0, 0, 0, 0
        if self.ckpt is not None:
            self.model.load_state_dict(self.ckpt["model"])
            self.opt.load_state_dict(self.ckpt["optim"])
            for k in ("step", "elapsed", "tokens", "epoch", "cursor"):
                setattr(self, k, self.ckpt[k])
            self.init_from = self.ckpt.get("init_from")
            print(f"resumed at step {self.step}, {self.elapsed / 60:.1f} min", flush=True)
        lengths = self.train.lengths(cfg.model_type)
        self.keep = np.nonzero(lengths <= cfg.max_seq_len)[0]
        if len(self.keep) < len(lengths):
            print(f"skipping {len(lengths) - len(self.keep)} samples longer than "
                  f"max_seq_len {cfg.max_seq_len}", flush=True)
        if len(self.keep) == 0:
            raise SystemExit("no training sample fits max_seq_len")
        self.lengths = lengths[self.keep]
        if cfg.model_type == "addition":
            self.collate = collate_addition
        else:
            nf = cfg.vertex_features
            self.collate = lambda sh, ids: collate_deletion(sh, ids, nf)
        loss_fn = self._loss
        self.loss_fn = torch.compile(loss_fn, dynamic=True) if args.compile else loss_fn

    # ---- pieces ---------------------------------------------------------------------------

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.amp)

    def _loss(self, b):
        with self._autocast():
            if self.cfg.model_type == "addition":
                return addition_losses(self.model, b, self.args.spec_weight)
            return deletion_losses(self.model, b)

    def epoch_batches(self, epoch: int) -> list:
        rng = np.random.default_rng(self.args.seed * 100003 + epoch)
        batches = make_batches(self.lengths, self.args.batch_tokens, self.cfg.n_prefix, rng)
        return [[int(self.keep[i]) for i in bt] for bt in batches]

    def save_checkpoint(self) -> None:
        state = {"config": self.cfg.to_dict(), "model": self.model.state_dict(),
                 "optim": self.opt.state_dict(), "step": self.step, "elapsed": self.elapsed,
                 "tokens": self.tokens, "epoch": self.epoch, "cursor": self.cursor,
                 "args": vars(self.args), "init_from": self.init_from}
        tmp = self.out / "checkpoint.pt.tmp"
        torch.save(state, tmp)
        os.replace(tmp, self.out / "checkpoint.pt")

    @torch.no_grad()
    def validate(self) -> dict:
        if self.val is None:
            return {}
        self.model.eval()
        lengths = self.val.lengths(self.cfg.model_type)
        ids = [i for i in range(min(self.val.count, self.args.val_samples))
               if lengths[i] <= self.cfg.max_seq_len]
        rng = np.random.default_rng(0)
        batches = make_batches(lengths[ids], self.args.batch_tokens, self.cfg.n_prefix, rng)
        sums, weight = {}, 0
        tp = fp = fn = correct = n_target = 0
        for bt in batches:
            b = to_device(self.collate(self.val, [ids[i] for i in bt]), self.device)
            out = self._loss(b)
            w = b["n_target"]
            weight += w
            for k in ("loss", "head", "spec_y", "spec_z", "del_bce"):
                if k in out:
                    sums[k] = sums.get(k, 0.0) + float(out[k]) * w
            if "correct" in out:
                correct += int(out["correct"])
                n_target += w
            if "tp" in out:
                tp, fp, fn = tp + int(out["tp"]), fp + int(out["fp"]), fn + int(out["fn"])
        self.model.train()
        res = {k: v / max(weight, 1) for k, v in sums.items()}
        if self.cfg.model_type == "addition":
            res["head_acc"] = correct / max(n_target, 1)
        else:
            res["del_f1"] = 2 * tp / max(2 * tp + fp + fn, 1)
        return res

    # ---- loop -----------------------------------------------------------------------------

    def run(self) -> None:
        a = self.args
        budget = a.time_budget_min * 60.0
        log_new = not (self.out / "log.csv").exists() or self.ckpt is None
        log_f = open(self.out / "log.csv", "w" if log_new else "a", newline="")
        val_f = open(self.out / "val.csv", "w" if log_new else "a", newline="")
        log = csv.DictWriter(log_f, LOG_FIELDS, extrasaction="ignore")
        vlog = csv.DictWriter(val_f, VAL_FIELDS, extrasaction="ignore")
        if log_new:
            log.writeheader()
            vlog.writeheader()
        print(f"{self.cfg.model_type}: {sum(p.numel() for p in self.model.parameters()):,} "
              f"parameters, {len(self.keep)} samples, device {self.device}, "
              f"threads {torch.get_num_threads()}, bf16 {self.amp}", flush=True)
        self.model.train()
        t0 = time.time() - self.elapsed
        last_ckpt = time.time()
        acc, acc_n, win_tok, win_tgt, win_t = {}, 0, 0, 0, time.time()
        batches = self.epoch_batches(self.epoch)
        done = False
        while not done:
            if self.cursor >= len(batches):
                self.epoch, self.cursor = self.epoch + 1, 0
                batches = self.epoch_batches(self.epoch)
            ids = batches[self.cursor]
            self.cursor += 1
            b = to_device(self.collate(self.train, ids), self.device)
            self.elapsed = time.time() - t0
            lr = lr_at(self.elapsed / budget, a.lr, a.min_lr_ratio, a.warmup_frac)
            for g in self.opt.param_groups:
                g["lr"] = lr
            out = self.loss_fn(b)
            out["loss"].backward()
            if a.clip > 0:
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), a.clip)
            self.opt.step()
            self.opt.zero_grad(set_to_none=True)
            self.step += 1
            self.tokens += b["n_tokens"]
            win_tok += b["n_tokens"]
            win_tgt += b["n_target"]
            for k in ("loss", "head", "spec_y", "spec_z", "del_bce"):
                if k in out:
                    acc[k] = acc.get(k, 0.0) + float(out[k].detach())
            acc_n += 1
            self.elapsed = time.time() - t0
            done = self.elapsed >= budget or (a.max_steps and self.step >= a.max_steps)
            if self.step % a.log_every == 0 or done:
                dt = max(time.time() - win_t, 1e-9)
                row = {k: f"{v / acc_n:.5f}" for k, v in acc.items()}
                row.update(step=self.step, elapsed_s=f"{self.elapsed:.1f}", lr=f"{lr:.3e}",
                           tokens=self.tokens, tokens_per_s=f"{win_tok / dt:.0f}",
                           target_tokens_per_s=f"{win_tgt / dt:.0f}")
                log.writerow(row)
                log_f.flush()
                print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
                acc, acc_n, win_tok, win_tgt, win_t = {}, 0, 0, 0, time.time()
            if done or time.time() - last_ckpt >= a.ckpt_min * 60:
                v = self.validate()
                if v:
                    vrow = {k: f"{x:.5f}" for k, x in v.items()}
                    vrow.update(step=self.step, elapsed_s=f"{self.elapsed:.1f}")
                    vlog.writerow(vrow)
                    val_f.flush()
                    print("val " + " ".join(f"{k}={x}" for k, x in vrow.items()), flush=True)
                self.save_checkpoint()
                last_ckpt = time.time()
                win_t = time.time()  # do not count validation in tokens/s
        log_f.close()
        val_f.close()
        self.finish()

    def finish(self) -> None:
        dtype = {"bf16": torch.bfloat16, "f16": torch.float16, "f32": torch.float32}
        export_model(self.model, self.out / "export", dtype[self.args.export_dtype])
        try:
            plot_losses(self.out)
        except Exception as e:  # noqa: BLE001 - a missing plot must not lose a finished run
            print(f"loss plot skipped: {e}", flush=True)
        summary = {
            "model_type": self.cfg.model_type, "config": self.cfg.to_dict(),
            "parameters": sum(p.numel() for p in self.model.parameters()),
            "steps": self.step, "tokens_seen": self.tokens, "epochs": self.epoch,
            "wall_time_s": round(self.elapsed, 1), "train_samples": len(self.keep),
            "device": str(self.device), "threads": torch.get_num_threads(),
            "hardware": platform.processor() or platform.machine(),
            "torch": torch.__version__, "bf16_autocast": self.amp, "args": vars(self.args),
        }
        if self.init_from:
            summary["init_from"] = self.init_from
        if self.device.type == "cuda":
            summary["hardware"] = torch.cuda.get_device_name()
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        print(f"done: {self.step} steps, {self.tokens:,} tokens, export in {self.out}/export",
              flush=True)


def plot_losses(run_dir: Path) -> None:
    """``loss.png``: training losses (smoothed per log row) and validation losses over steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def read(p):
        if not p.exists():
            return []
        with open(p) as f:
            return list(csv.DictReader(f))

    rows, vrows = read(run_dir / "log.csv"), read(run_dir / "val.csv")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k in ("loss", "head", "spec_y", "spec_z", "del_bce"):
        pts = [(int(r["step"]), float(r[k])) for r in rows if r.get(k)]
        if pts:
            ax.plot(*zip(*pts), label=f"train {k}", lw=1)
    for k in ("loss", "head", "del_bce"):
        pts = [(int(r["step"]), float(r[k])) for r in vrows if r.get(k)]
        if pts:
            ax.plot(*zip(*pts), "o-", label=f"val {k}", lw=1.5)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(run_dir.name)
    fig.tight_layout()
    fig.savefig(run_dir / "loss.png", dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    Trainer(parse_args(argv)).run()


if __name__ == "__main__":
    main()

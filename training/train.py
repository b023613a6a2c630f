"""Train the MeshPad addition or deletion network on ``meshpad dataset`` shards.

    python3 training/train.py --model addition|deletion --data DIR --out RUN_DIR
        --total-tokens N [--val DIR] [--time-budget-min M] [--resume | --init-from MODEL_DIR]

Losses (MODEL_SPEC.md section 3): addition = cross-entropy of ``head`` on every next token of the
generated segment + the speculator's teacher-forced y and z cross-entropies (trained jointly);
deletion = binary cross-entropy per vertex occurrence (1 = delete).

One run is one schedule over ``--total-tokens`` supervised tokens (the positions that have a
loss: the generated segment's next tokens, or the vertex occurrences): linear warm-up over
``--warmup-tokens``, then cosine decay to ``lr * min_lr_ratio`` at ``--total-tokens``. A run may
take several working periods: ``--time-budget-min`` only says when this period stops. The run
directory gets ``checkpoint.pt`` (model, optimiser, tokens seen, data position, RNG states;
written atomically every ``--ckpt-min`` minutes, on SIGTERM / SIGINT and when the period ends),
``log.csv`` (training), ``val.csv`` (validation at checkpoints), ``loss.png``, ``summary.json``
and ``export/{config.json, model.safetensors}`` (bf16). ``--resume`` continues the run exactly
where its checkpoint left it: the same curve as an uninterrupted run.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import random
import signal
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
from data_stream import BatchStream, Curriculum  # noqa: E402
from export import export_model  # noqa: E402
from shards import Shards, collate_addition, collate_deletion, make_batches  # noqa: E402

CKPT_VERSION = 2

LOG_FIELDS = ["step", "elapsed_s", "lr", "loss", "head", "spec_y", "spec_z", "del_bce",
              "tokens", "target_tokens", "epoch", "edit_share", "tokens_per_s",
              "target_tokens_per_s"]
VAL_FIELDS = ["step", "elapsed_s", "tokens", "target_tokens", "loss", "head", "spec_y", "spec_z",
              "head_acc", "del_bce", "del_f1"]

# What defines a run's curve: fixed when the run starts, kept in its checkpoint, and refused
# when a resume asks for another value. ``None`` defaults are resolved in ``resolve_run_args``.
RUN_DEFAULTS = {"lr": 1e-3, "min_lr_ratio": 0.05, "warmup_frac": 0.03, "weight_decay": 0.05,
                "clip": 1.0, "spec_weight": 1.0, "batch_tokens": 8192, "seed": 1,
                "curriculum_frac": 0.2, "curriculum_start": 0.25}
RUN_KEYS = ("total_tokens", "warmup_tokens", "lr", "min_lr_ratio", "weight_decay", "clip",
            "spec_weight", "batch_tokens", "seed", "curriculum", "curriculum_tokens",
            "curriculum_start")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", choices=["addition", "deletion"], required=True)
    ap.add_argument("--data", required=True, help="training dataset directory (manifest.json)")
    ap.add_argument("--out", required=True, help="run directory")
    ap.add_argument("--val", help="validation dataset directory")
    # the run's schedule (fixed at its start; a resume keeps the checkpoint's)
    ap.add_argument("--total-tokens", type=int,
                    help="the run's length in supervised tokens: the cosine reaches its floor "
                         "there and the run is complete (required for a new run)")
    ap.add_argument("--warmup-tokens", type=int,
                    help="linear warm-up length in supervised tokens (default: --warmup-frac "
                         "of --total-tokens)")
    ap.add_argument("--warmup-frac", type=float,
                    help=f"warm-up as a share of --total-tokens when --warmup-tokens is not "
                         f"given (default {RUN_DEFAULTS['warmup_frac']})")
    ap.add_argument("--lr", type=float, help=f"peak learning rate (default {RUN_DEFAULTS['lr']})")
    ap.add_argument("--min-lr-ratio", type=float,
                    help=f"floor = lr * ratio (default {RUN_DEFAULTS['min_lr_ratio']})")
    ap.add_argument("--weight-decay", type=float,
                    help=f"default {RUN_DEFAULTS['weight_decay']}")
    ap.add_argument("--clip", type=float,
                    help=f"gradient norm clip (default {RUN_DEFAULTS['clip']})")
    ap.add_argument("--spec-weight", type=float,
                    help=f"weight of y and z losses (default {RUN_DEFAULTS['spec_weight']})")
    ap.add_argument("--batch-tokens", type=int,
                    help="token budget per batch incl. sketch prefix and padding "
                         f"(default {RUN_DEFAULTS['batch_tokens']})")
    ap.add_argument("--seed", type=int, help=f"default {RUN_DEFAULTS['seed']}")
    ap.add_argument("--curriculum", action=argparse.BooleanOptionalAction, default=None,
                    help="from-scratch samples first, edit samples phased in (default: on for "
                         "the addition model, off for the deletion model)")
    ap.add_argument("--curriculum-frac", type=float,
                    help="share of --total-tokens over which edit samples are phased in "
                         f"(default {RUN_DEFAULTS['curriculum_frac']})")
    ap.add_argument("--curriculum-start", type=float,
                    help="share of the edit samples taken at the start "
                         f"(default {RUN_DEFAULTS['curriculum_start']})")
    # this working period
    ap.add_argument("--time-budget-min", type=float, default=60.0,
                    help="wall time of this working period: then checkpoint and exit (resumable)")
    ap.add_argument("--max-steps", type=int, default=0,
                    help="stop this period once the run has made N steps (0 = no limit)")
    ap.add_argument("--resume", action="store_true", help="continue RUN_DIR/checkpoint.pt")
    ap.add_argument("--init-from", metavar="MODEL_DIR",
                    help="start a new run from an exported model directory (any schema "
                         "version): tensors with the same name and shape are copied, new input "
                         "projections start at zero so step 0 computes what that model did")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = all cores)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    ap.add_argument("--no-bf16", action="store_true", help="disable bf16 autocast")
    ap.add_argument("--compile", action="store_true", help="torch.compile the loss function")
    ap.add_argument("--ckpt-min", type=float, default=5.0,
                    help="minutes between checkpoints (with validation)")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--val-samples", type=int, default=256)
    ap.add_argument("--export-dtype", default="bf16", choices=["bf16", "f16", "f32"])
    # sizes (defaults: MODEL_SPEC.md section 5); ignored on --resume (the checkpoint decides)
    for name, default in [("d-model", 256), ("n-heads", 8), ("d-ff", 1024),
                          ("sketch-layers", 2), ("layers", 4), ("max-seq-len", 2048)]:
        ap.add_argument(f"--{name}", type=int, default=default)
    return ap.parse_args(argv)


def resolve_run_args(args, stored: dict | None) -> dict:
    """The run's schedule: the flags (with defaults) for a new run; the checkpoint's for a
    resumed one, refusing any flag that asks for something else."""
    if stored is not None:
        given = {}
        for k in RUN_KEYS:
            if k == "curriculum_tokens":
                continue
            v = getattr(args, k, None)
            if v is not None:
                given[k] = v
        if args.warmup_frac is not None and args.warmup_tokens is None:
            given["warmup_tokens"] = int(round(args.warmup_frac * stored["total_tokens"]))
        if args.curriculum_frac is not None:
            given["curriculum_tokens"] = int(round(args.curriculum_frac * stored["total_tokens"]))
        diff = [f"--{k.replace('_', '-')} {v} (the run has {stored[k]})"
                for k, v in given.items() if k in stored and v != stored[k]]
        if diff:
            raise SystemExit("--resume keeps the run's schedule and data order; these flags "
                             "ask for another one: " + "; ".join(diff) + ". Leave them out, or "
                             "start a new run (new --out, --init-from RUN_DIR/export).")
        return dict(stored)
    if not args.total_tokens or args.total_tokens <= 0:
        raise SystemExit("--total-tokens N is required for a new run: the schedule's length in "
                         "supervised tokens (warm-up, then cosine to the floor at N)")
    run = {k: (getattr(args, k) if getattr(args, k, None) is not None else RUN_DEFAULTS[k])
           for k in ("lr", "min_lr_ratio", "weight_decay", "clip", "spec_weight",
                     "batch_tokens", "seed", "curriculum_start")}
    total = int(args.total_tokens)
    frac = args.warmup_frac if args.warmup_frac is not None else RUN_DEFAULTS["warmup_frac"]
    warmup = args.warmup_tokens if args.warmup_tokens is not None else int(round(frac * total))
    if not 0 <= warmup <= total:
        raise SystemExit(f"--warmup-tokens {warmup} is outside [0, --total-tokens {total}]")
    cur = args.curriculum if args.curriculum is not None else args.model == "addition"
    cfrac = (args.curriculum_frac if args.curriculum_frac is not None
             else RUN_DEFAULTS["curriculum_frac"])
    if not 0.0 <= run["curriculum_start"] <= 1.0:
        raise SystemExit("--curriculum-start is a share in [0, 1]")
    run.update(total_tokens=total, warmup_tokens=int(warmup), curriculum=bool(cur),
               curriculum_tokens=int(round(cfrac * total)))
    return run


def lr_at(frac: float, peak: float, floor_ratio: float, warmup: float) -> float:
    """Warm-up then cosine decay as a function of the share ``frac`` of the run done (warm-up
    ``warmup`` as a share too)."""
    frac = min(max(frac, 0.0), 1.0)
    if warmup > 0 and frac < warmup:
        return peak * max(frac / warmup, 0.01)
    q = (frac - warmup) / max(1e-9, 1.0 - warmup)
    floor = peak * floor_ratio
    return floor + (peak - floor) * 0.5 * (1.0 + math.cos(math.pi * q))


def lr_at_tokens(tokens: int, run: dict) -> float:
    """The learning rate after ``tokens`` supervised tokens of the run ``run``."""
    total = max(int(run["total_tokens"]), 1)
    return lr_at(tokens / total, run["lr"], run["min_lr_ratio"], run["warmup_tokens"] / total)


def atomic_write(path: Path, write) -> None:
    """``write(file)`` into a temporary file beside ``path``, fsync, rename over ``path``, fsync
    the directory: a reader (or a restart after a crash) sees the old file or the new one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def truncate_csv(path: Path, fields: list, max_step: int) -> None:
    """Keeps the rows of ``path`` up to ``max_step`` (a run killed after its last checkpoint
    logged steps that the resume makes again)."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("step") and int(r["step"]) <= max_step]

    def write(f):
        import io

        buf = io.StringIO()
        w = csv.DictWriter(buf, fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
        f.write(buf.getvalue().encode())

    atomic_write(path, write)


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
        torch.set_num_threads(args.threads or os.cpu_count() or 1)
        if args.device == "auto":
            self.device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
        else:
            self.device = torch.device(args.device)
        self.amp = not args.no_bf16
        ckpt_path = self.out / "checkpoint.pt"
        self.ckpt = None
        if ckpt_path.exists():
            if not args.resume:
                raise SystemExit(f"{ckpt_path} exists: --resume to continue that run, or give "
                                 f"a new --out for a new one")
            if args.init_from:
                raise SystemExit(f"--init-from starts a new run, but {ckpt_path} exists: "
                                 f"--resume continues it from its checkpoint (leave "
                                 f"--init-from out), or give a new --out to start again from "
                                 f"{args.init_from}")
            self.ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
            if self.ckpt.get("ckpt_version") != CKPT_VERSION:
                raise SystemExit(f"{ckpt_path} was written by a time-budgeted train.py (no "
                                 f"token schedule or data position): start a new run from it "
                                 f"with a new --out and --init-from {self.out}/export")
        elif args.resume:
            raise SystemExit(f"--resume: no checkpoint in {self.out} (to start a new run "
                             f"there, leave --resume out)")
        self.out.mkdir(parents=True, exist_ok=True)
        self.run_cfg = resolve_run_args(args, self.ckpt["run"] if self.ckpt else None)
        self.train = Shards.load(args.data)
        self.val = Shards.load(args.val) if args.val else None
        if self.ckpt is not None:
            cfg = mm.MeshPadConfig.from_dict(self.ckpt["config"])
            want = self.ckpt.get("data")
            have = self.data_identity()
            if want is not None and want != have:
                raise SystemExit(f"--data {args.data} is not the run's training set "
                                 f"(checkpoint: {want}, this: {have})")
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
        run = self.run_cfg
        self.model = mm.build_model(cfg)
        self.model.init_weights(run["seed"])
        self.init_from = None
        if args.init_from and self.ckpt is None:
            self.init_from = warm_start(self.model, Path(args.init_from))
        self.model.to(self.device)
        fused = self.device.type == "cuda"
        self.opt = torch.optim.AdamW(param_groups(self.model, run["weight_decay"]), lr=run["lr"],
                                     betas=(0.9, 0.95), eps=1e-8, fused=fused)
        lengths = self.train.lengths(cfg.model_type)
        eligible = lengths <= cfg.max_seq_len
        self.n_train = int(eligible.sum())
        if self.n_train < len(lengths):
            print(f"skipping {len(lengths) - self.n_train} samples longer than "
                  f"max_seq_len {cfg.max_seq_len}", flush=True)
        if self.n_train == 0:
            raise SystemExit("no training sample fits max_seq_len")
        if cfg.model_type == "addition":
            supervised = np.diff(self.train.target[1]) + 1  # M_r's tokens and eos
            self.collate = collate_addition
        else:
            occ = np.concatenate([[0], np.cumsum(self.train.del_labels != 2)])  # not `&`
            o = self.train.dele[1]
            supervised = (occ[o[1:]] - occ[o[:-1]]) // 3  # one per vertex occurrence
            nf = cfg.vertex_features
            self.collate = lambda sh, ids: collate_deletion(sh, ids, nf)
        self.curriculum = (Curriculum(run["curriculum_start"], run["curriculum_tokens"])
                           if run["curriculum"] else None)
        self.stream = BatchStream(lengths, supervised, eligible, self.train.scratch.astype(bool),
                                  run["batch_tokens"], cfg.n_prefix, run["seed"], self.curriculum)
        self.step, self.elapsed, self.tokens, self.target_tokens = 0, 0.0, 0, 0
        if self.ckpt is not None:
            self.model.load_state_dict(self.ckpt["model"])
            self.opt.load_state_dict(self.ckpt["optim"])
            for k in ("step", "elapsed", "tokens", "target_tokens"):
                setattr(self, k, self.ckpt["progress"][k])
            self.stream.load_state_dict(self.ckpt["stream"])
            self.init_from = self.ckpt.get("init_from")
            set_rng_state(self.ckpt["rng"])
            print(f"resumed at step {self.step}, {self.target_tokens:,} of "
                  f"{run['total_tokens']:,} supervised tokens, epoch {self.stream.epoch}, "
                  f"{self.elapsed / 60:.1f} min of training so far", flush=True)
        else:
            torch.manual_seed(run["seed"])
            np.random.seed(run["seed"])
            random.seed(run["seed"])
        loss_fn = self._loss
        self.loss_fn = torch.compile(loss_fn, dynamic=True) if args.compile else loss_fn
        self.stop_signal = None

    # ---- pieces ---------------------------------------------------------------------------

    def data_identity(self) -> dict:
        m = self.train.manifest
        return {k: m.get(k) for k in ("split", "seed", "count", "format_version")}

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.amp)

    def _loss(self, b):
        with self._autocast():
            if self.cfg.model_type == "addition":
                return addition_losses(self.model, b, self.run_cfg["spec_weight"])
            return deletion_losses(self.model, b)

    def edit_share(self) -> float:
        return self.curriculum.edit_share(self.target_tokens) if self.curriculum else 1.0

    def save_checkpoint(self) -> None:
        state = {"ckpt_version": CKPT_VERSION, "config": self.cfg.to_dict(),
                 "model": self.model.state_dict(), "optim": self.opt.state_dict(),
                 "run": self.run_cfg,
                 "progress": {"step": self.step, "elapsed": self.elapsed, "tokens": self.tokens,
                              "target_tokens": self.target_tokens},
                 "stream": self.stream.state_dict(), "rng": get_rng_state(),
                 "data": self.data_identity(), "complete": self.complete(),
                 "args": vars(self.args), "init_from": self.init_from}
        atomic_write(self.out / "checkpoint.pt", lambda f: torch.save(state, f))

    def complete(self) -> bool:
        return self.target_tokens >= self.run_cfg["total_tokens"]

    def _on_signal(self, signum, frame):  # noqa: ARG002
        if self.stop_signal is not None:  # a second one: stop now, from the last checkpoint
            raise KeyboardInterrupt
        self.stop_signal = signal.Signals(signum).name
        print(f"{self.stop_signal}: checkpoint after this step, then exit", flush=True)

    @torch.no_grad()
    def validate(self) -> dict:
        if self.val is None:
            return {}
        self.model.eval()
        lengths = self.val.lengths(self.cfg.model_type)
        ids = [i for i in range(min(self.val.count, self.args.val_samples))
               if lengths[i] <= self.cfg.max_seq_len]
        rng = np.random.default_rng(0)
        batches = make_batches(lengths[ids], self.run_cfg["batch_tokens"], self.cfg.n_prefix, rng)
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
        a, run = self.args, self.run_cfg
        budget = a.time_budget_min * 60.0
        if self.ckpt is not None:
            # rows a killed period logged after its last checkpoint are made again now
            truncate_csv(self.out / "log.csv", LOG_FIELDS, self.step)
            truncate_csv(self.out / "val.csv", VAL_FIELDS, self.step)
        log_new = self.ckpt is None or not (self.out / "log.csv").exists()
        log_f = open(self.out / "log.csv", "w" if log_new else "a", newline="")
        val_f = open(self.out / "val.csv", "w" if log_new else "a", newline="")
        log = csv.DictWriter(log_f, LOG_FIELDS, extrasaction="ignore")
        vlog = csv.DictWriter(val_f, VAL_FIELDS, extrasaction="ignore")
        if log_new:
            log.writeheader()
            vlog.writeheader()
            log_f.flush()
            val_f.flush()
        print(f"{self.cfg.model_type}: {sum(p.numel() for p in self.model.parameters()):,} "
              f"parameters, {self.n_train} samples, device {self.device}, "
              f"threads {torch.get_num_threads()}, bf16 {self.amp}; schedule: "
              f"{run['total_tokens']:,} supervised tokens, warm-up {run['warmup_tokens']:,}, "
              f"lr {run['lr']:g} -> {run['lr'] * run['min_lr_ratio']:g}, curriculum "
              + (f"edits {run['curriculum_start']:g} -> 1 over {run['curriculum_tokens']:,}"
                 if run["curriculum"] else "off"), flush=True)
        old_handlers = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                old_handlers[sig] = signal.signal(sig, self._on_signal)
            except ValueError:  # not the main thread: no signal handling
                pass
        try:
            self._loop(log, log_f, vlog, val_f, budget)
        finally:
            for sig, h in old_handlers.items():
                signal.signal(sig, h)
            log_f.close()
            val_f.close()
        self.finish()

    def _checkpoint_with_validation(self, vlog, val_f) -> None:
        v = self.validate()
        if v:
            vrow = {k: f"{x:.5f}" for k, x in v.items()}
            vrow.update(step=self.step, elapsed_s=f"{self.elapsed:.1f}", tokens=self.tokens,
                        target_tokens=self.target_tokens)
            vlog.writerow(vrow)
            val_f.flush()
            print("val " + " ".join(f"{k}={x}" for k, x in vrow.items()), flush=True)
        self.save_checkpoint()

    def _loop(self, log, log_f, vlog, val_f, budget: float) -> None:
        a, run = self.args, self.run_cfg
        t_start = time.time()
        elapsed0 = self.elapsed
        last_ckpt = time.time()
        acc, acc_n, win_tok, win_tgt, win_t = {}, 0, 0, 0, time.time()
        step_dt = 0.0
        reason = None
        if self.complete():
            reason = "run complete"
        elif a.max_steps and self.step >= a.max_steps:
            reason = f"--max-steps {a.max_steps}"
        while reason is None:
            t_step = time.time()
            lr = lr_at_tokens(self.target_tokens, run)
            ids = self.stream.next_batch(self.target_tokens)
            b = to_device(self.collate(self.train, ids), self.device)
            for g in self.opt.param_groups:
                g["lr"] = lr
            out = self.loss_fn(b)
            out["loss"].backward()
            if run["clip"] > 0:
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), run["clip"])
            self.opt.step()
            self.opt.zero_grad(set_to_none=True)
            self.step += 1
            self.tokens += b["n_tokens"]
            self.target_tokens += b["n_target"]
            win_tok += b["n_tokens"]
            win_tgt += b["n_target"]
            for k in ("loss", "head", "spec_y", "spec_z", "del_bce"):
                if k in out:
                    acc[k] = acc.get(k, 0.0) + float(out[k].detach())
            acc_n += 1
            now = time.time()
            step_dt = now - t_step
            self.elapsed = elapsed0 + (now - t_start)
            if self.complete():
                reason = "run complete"
            elif a.max_steps and self.step >= a.max_steps:
                reason = f"--max-steps {a.max_steps}"
            elif self.stop_signal:
                reason = self.stop_signal
            elif now - t_start + step_dt >= budget:  # another step would overrun the period
                reason = f"--time-budget-min {a.time_budget_min:g}"
            if self.step % a.log_every == 0 or reason:
                dt = max(time.time() - win_t, 1e-9)
                row = {k: f"{v / acc_n:.5f}" for k, v in acc.items()}
                row.update(step=self.step, elapsed_s=f"{self.elapsed:.1f}", lr=f"{lr:.3e}",
                           tokens=self.tokens, target_tokens=self.target_tokens,
                           epoch=self.stream.epoch, edit_share=f"{self.edit_share():.3f}",
                           tokens_per_s=f"{win_tok / dt:.0f}",
                           target_tokens_per_s=f"{win_tgt / dt:.0f}")
                log.writerow(row)
                log_f.flush()
                print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
                acc, acc_n, win_tok, win_tgt, win_t = {}, 0, 0, 0, time.time()
            if reason or time.time() - last_ckpt >= a.ckpt_min * 60:
                self._checkpoint_with_validation(vlog, val_f)
                last_ckpt = time.time()
                win_t = time.time()  # do not count validation in tokens/s
        self.stop_reason = reason
        print(f"period ends ({reason}): checkpoint at step {self.step}, "
              f"{self.target_tokens:,} of {run['total_tokens']:,} supervised tokens", flush=True)

    def finish(self) -> None:
        dtype = {"bf16": torch.bfloat16, "f16": torch.float16, "f32": torch.float32}
        export_model(self.model, self.out / "export", dtype[self.args.export_dtype])
        try:
            plot_losses(self.out)
        except Exception as e:  # noqa: BLE001 - a missing plot must not lose a finished run
            print(f"loss plot skipped: {e}", flush=True)
        run = self.run_cfg
        args = {**vars(self.args), **run,
                "warmup_frac": run["warmup_tokens"] / max(run["total_tokens"], 1)}
        summary = {
            "model_type": self.cfg.model_type, "config": self.cfg.to_dict(),
            "parameters": sum(p.numel() for p in self.model.parameters()),
            "steps": self.step, "tokens_seen": self.tokens,
            "target_tokens_seen": self.target_tokens, "total_tokens": run["total_tokens"],
            "complete": self.complete(), "epochs": self.stream.epoch,
            "wall_time_s": round(self.elapsed, 1), "train_samples": self.n_train,
            "device": str(self.device), "threads": torch.get_num_threads(),
            "hardware": platform.processor() or platform.machine(),
            "torch": torch.__version__, "bf16_autocast": self.amp, "args": args,
        }
        if self.init_from:
            summary["init_from"] = self.init_from
        if self.device.type == "cuda":
            summary["hardware"] = torch.cuda.get_device_name()
        text = json.dumps(summary, indent=2) + "\n"
        atomic_write(self.out / "summary.json", lambda f: f.write(text.encode()))
        state = "complete" if self.complete() else "resumable with --resume"
        print(f"done: {self.step} steps, {self.tokens:,} tokens ({self.target_tokens:,} "
              f"supervised), run {state}, export in {self.out}/export", flush=True)


def get_rng_state() -> dict:
    st = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
          "python": random.getstate()}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def set_rng_state(st: dict) -> None:
    torch.set_rng_state(st["torch"])
    np.random.set_state(st["numpy"])
    random.setstate(st["python"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def plot_losses(run_dir: Path) -> None:
    """``loss.png``: training losses (mean per log row) and validation losses over the
    supervised tokens seen (the schedule's axis)."""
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
        pts = [(int(r["target_tokens"]), float(r[k])) for r in rows if r.get(k)]
        if pts:
            ax.plot(*zip(*pts), label=f"train {k}", lw=1)
    for k in ("loss", "head", "del_bce"):
        pts = [(int(r["target_tokens"]), float(r[k])) for r in vrows if r.get(k)]
        if pts:
            ax.plot(*zip(*pts), "o-", label=f"val {k}", lw=1.5)
    ax.set_xlabel("supervised tokens")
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

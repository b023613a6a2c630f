"""Helpers of ``training/gpu/run.sh`` (and ``land.sh``): validation of a model directory, the
calibrated training rate, and the run's JSON summary.

    python3 training/gpu/gpu_tools.py valloss MODEL_DIR VAL_DIR [--samples 512] [--device cuda]
        [--batch-tokens 8192] [--no-bf16] [--out FILE.json]
    python3 training/gpu/gpu_tools.py rate RUN_DIR/log.csv [--skip 0.3]
    python3 training/gpu/gpu_tools.py summary WORK_DIR [--out FILE.json]

``valloss`` computes exactly what ``train.py`` writes to ``val.csv`` (its own ``validate``: the
first ``--samples`` of VAL_DIR, length-bucketed batches, bf16 autocast unless ``--no-bf16``), but
for an exported model directory, so the shipped model and a new export are measured by the same
code on the same samples and device. ``rate`` prints the median supervised tokens/s of a
calibration run's log rows after the first ``--skip`` share. ``summary`` gathers ``WORK/facts/``
and the runs' ``summary.json`` / ``log.csv`` into one small JSON object.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import statistics
import sys
from pathlib import Path
from types import SimpleNamespace

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

KINDS = ("addition", "deletion")


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


# ---- valloss ------------------------------------------------------------------------------

class _Validator:
    """Borrows ``train.Trainer``'s validation (and the losses it calls) for a loaded model."""

    def __init__(self, model, val, device, amp: bool, samples: int, batch_tokens: int):
        import train
        from shards import collate_addition, collate_deletion

        self.validate = train.Trainer.validate.__get__(self)
        self._loss = train.Trainer._loss.__get__(self)
        self._autocast = train.Trainer._autocast.__get__(self)
        self.model, self.cfg, self.val, self.device, self.amp = model, model.cfg, val, device, amp
        self.args = SimpleNamespace(val_samples=samples)
        self.run_cfg = {"batch_tokens": batch_tokens, "spec_weight": 1.0}
        if self.cfg.model_type == "addition":
            self.collate = collate_addition
        else:
            nf = self.cfg.vertex_features
            self.collate = lambda sh, ids: collate_deletion(sh, ids, nf)


def valloss(model_dir: Path, val_dir: Path, samples: int, device: str, batch_tokens: int,
            bf16: bool) -> dict:
    import torch

    import meshpad_model as mm
    from shards import Shards

    dev = torch.device(device)
    model = mm.load_model_dir(model_dir, dtype=torch.float32, device=dev)
    val = Shards.load(val_dir)
    v = _Validator(model, val, dev, bf16, samples, batch_tokens)
    res = v.validate()
    n = min(val.count, samples)
    return {"model_dir": str(model_dir), "model_type": model.cfg.model_type,
            "sha256": sha256(Path(model_dir) / "model.safetensors"),
            "val_dir": str(val_dir), "val_manifest": {k: val.manifest.get(k) for k in
                                                      ("split", "seed", "count",
                                                       "scratch_fraction")},
            "samples": n, "device": str(dev), "bf16_autocast": bf16,
            "batch_tokens": batch_tokens, **{k: round(float(x), 6) for k, x in res.items()}}


# ---- rate ---------------------------------------------------------------------------------

def rate(log_csv: Path, skip: float) -> dict:
    rows = [r for r in read_csv(log_csv) if r.get("target_tokens_per_s")]
    if not rows:
        raise SystemExit(f"{log_csv}: no log rows")
    kept = rows[int(len(rows) * skip):] or rows[-1:]
    return {"target_tokens_per_s": statistics.median(float(r["target_tokens_per_s"])
                                                     for r in kept),
            "tokens_per_s": statistics.median(float(r["tokens_per_s"]) for r in kept),
            "rows": len(kept), "last_step": int(rows[-1]["step"])}


# ---- summary ------------------------------------------------------------------------------

LOSS_KEY = {"addition": "loss", "deletion": "del_bce"}


def run_facts(run_dir: Path) -> dict:
    s = read_json(run_dir / "summary.json") or {}
    rows = read_csv(run_dir / "log.csv")
    vrows = read_csv(run_dir / "val.csv")
    out = {k: s.get(k) for k in ("steps", "tokens_seen", "target_tokens_seen", "total_tokens",
                                 "complete", "epochs", "wall_time_s", "train_samples",
                                 "hardware", "torch", "bf16_autocast")}
    if s.get("wall_time_s"):
        out["tokens_per_s"] = round(s["tokens_seen"] / s["wall_time_s"])
        out["target_tokens_per_s"] = round(s["target_tokens_seen"] / s["wall_time_s"])
    if rows:
        tail = rows[len(rows) // 5:] or rows
        out["log_rows"] = len(rows)
        out["median_log_tokens_per_s"] = statistics.median(float(r["tokens_per_s"])
                                                           for r in tail)
        out["last_log"] = {k: v for k, v in rows[-1].items() if v}
    if vrows:
        out["val_rows"] = len(vrows)
        out["last_val"] = {k: v for k, v in vrows[-1].items() if v}
    if s.get("args"):
        out["args"] = {k: s["args"].get(k) for k in ("lr", "batch_tokens", "total_tokens",
                                                      "warmup_tokens", "min_lr_ratio",
                                                      "curriculum", "time_budget_min",
                                                      "ckpt_min", "val_samples", "data",
                                                      "init_from", "device", "no_bf16")}
    return out


def summary(work: Path) -> dict:
    facts = work / "facts"
    out = {"stages": read_json(facts / "stages.json") or {}}
    for name in ("env", "gen", "plan", "bench"):
        v = read_json(facts / f"{name}.json")
        if v is not None:
            out[name] = v
    for kind in KINDS:
        k = {}
        for tag in ("calibration", "val_before", "val_after"):
            v = read_json(facts / f"{tag}-{kind}.json")
            if v is not None:
                k[tag] = v
        if (work / f"run-{kind}").exists():
            k["run"] = run_facts(work / f"run-{kind}")
        before, after = k.get("val_before", {}), k.get("val_after", {})
        key = LOSS_KEY[kind]
        if key in before and key in after:
            k["val_loss_key"] = key
            k["val_loss_before"], k["val_loss_after"] = before[key], after[key]
            k["improved"] = after[key] < before[key]
        if k:
            out[kind] = k
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    v = sub.add_parser("valloss")
    v.add_argument("model_dir", type=Path)
    v.add_argument("val_dir", type=Path)
    v.add_argument("--samples", type=int, default=512)
    v.add_argument("--device", default="cpu")
    v.add_argument("--batch-tokens", type=int, default=8192)
    v.add_argument("--no-bf16", action="store_true")
    v.add_argument("--threads", type=int, default=0)
    v.add_argument("--out", type=Path)
    r = sub.add_parser("rate")
    r.add_argument("log_csv", type=Path)
    r.add_argument("--skip", type=float, default=0.3)
    s = sub.add_parser("summary")
    s.add_argument("work", type=Path)
    s.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    if a.cmd == "valloss":
        import torch

        if a.threads:
            torch.set_num_threads(a.threads)
        res = valloss(a.model_dir, a.val_dir, a.samples, a.device, a.batch_tokens,
                      not a.no_bf16)
    elif a.cmd == "rate":
        res = rate(a.log_csv, a.skip)
    else:
        res = summary(a.work)
    text = json.dumps(res, indent=2) + "\n"
    if getattr(a, "out", None):
        tmp = a.out.with_name(a.out.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(a.out)
    print(text, end="")


if __name__ == "__main__":
    main()

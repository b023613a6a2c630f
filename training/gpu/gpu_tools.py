"""Helpers of ``training/gpu/run.sh`` (and ``land.sh``): validation of a model directory, the
calibrated training rate, and the run's JSON summary.

    python3 training/gpu/gpu_tools.py valloss MODEL_DIR VAL_DIR [--samples 512] [--device cuda]
        [--batch-tokens 8192] [--no-bf16] [--out FILE.json]
    python3 training/gpu/gpu_tools.py rate RUN_DIR/log.csv [--skip 0.3]
    python3 training/gpu/gpu_tools.py summary WORK_DIR [--out FILE.json]
    python3 training/gpu/gpu_tools.py compare KIND FILES_DIR LAND_DIR [--bin MESHPAD] [--cpu]
    python3 training/gpu/gpu_tools.py note KIND FILES_DIR LAND_DIR

``valloss`` computes exactly what ``train.py`` writes to ``val.csv`` (its own ``validate``: the
first ``--samples`` of VAL_DIR, length-bucketed batches, bf16 autocast unless ``--no-bf16``), but
for an exported model directory, so the shipped model and a new export are measured by the same
code on the same samples and device. ``rate`` prints the median supervised tokens/s of a
calibration run's log rows after the first ``--skip`` share. ``summary`` gathers ``WORK/facts/``
and the runs' ``summary.json`` / ``log.csv`` into one small JSON object. ``compare`` (for
``land.sh``) says whether a returned model beats the one in ``models/KIND`` on the run's
validation loss: the run's own before/after figures when they were measured on exactly these two
files (sha256), else both measured again here on the CPU on the same validation samples.
``note`` writes the model card's data note from the run's summary.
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
ROOT = HERE.parent.parent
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


# ---- compare, note (land.sh) ------------------------------------------------------------

def compare(kind: str, files: Path, land: Path, meshpad: str, cpu: bool) -> dict:
    import shlex
    import subprocess

    s = read_json(files / "summary.json") or {}
    k = s.get(kind, {})
    key = LOSS_KEY[kind]
    shipped = ROOT / "models" / kind
    new = land / f"run-{kind}" / "export"
    have = {"shipped": sha256(shipped / "model.safetensors"),
            "new": sha256(new / "model.safetensors")}
    before, after = k.get("val_before", {}), k.get("val_after", {})
    same = (before.get("sha256") == have["shipped"] and after.get("sha256") == have["new"]
            and key in before and key in after)
    if same and not cpu:
        return {"kind": kind, "key": key, "before": before[key], "after": after[key],
                "improved": after[key] < before[key], "basis": f"the run's own validation on "
                f"{before.get('device')}, {before.get('samples')} samples"}
    why = ("--cpu" if cpu else "the run's before/after figures are missing or were measured on "
           "other files (a killed run, or models/" + kind + " changed since)")
    cmd = (s.get("gen") or {}).get(f"val_{kind}")
    if not cmd:
        raise SystemExit(f"{kind}: the run's summary names no validation set")
    val = land / f"val_{kind}"
    if not (val / "manifest.json").exists():
        args = shlex.split(cmd)[1:]  # drop "meshpad"
        subprocess.run([meshpad, *args, "--out", str(val)], check=True)
    samples = int(before.get("samples") or after.get("samples") or 512)
    bt = int(before.get("batch_tokens") or after.get("batch_tokens") or 8192)
    b = valloss(shipped, val, samples, "cpu", bt, False)
    a = valloss(new, val, samples, "cpu", bt, False)
    return {"kind": kind, "key": key, "before": b[key], "after": a[key],
            "improved": a[key] < b[key],
            "basis": f"measured again here on the CPU (fp32), {samples} samples: {why}",
            "run_figures": {"before": before.get(key), "after": after.get(key)}}


def note(kind: str, files: Path, land: Path) -> str:
    s = read_json(files / "summary.json") or {}
    k, gen, env = s.get(kind, {}), s.get("gen") or {}, s.get("env") or {}
    rs = read_json(land / f"run-{kind}" / "summary.json") or {}
    data = (gen.get(f"train_{kind}") or "?").replace("meshpad dataset ", "meshpad dataset ")
    count = data.split("--count ")[1].split()[0] if "--count " in data else "?"
    if kind == "addition":
        what = f"{int(count):,} fresh training samples ({data}; augmented, 30% from scratch)"
    else:
        what = f"{int(count):,} fresh clean edit samples ({data})"
    wall = rs.get("wall_time_s") or 0
    sup = rs.get("target_tokens_seen") or 0
    dev = env.get("device_name", rs.get("hardware", "?"))
    parts = [what,
             f"trained on one {dev} (training/gpu/run.sh) for {wall / 60:.1f} min: "
             f"{sup:,} supervised tokens, {sup / max(wall, 1e-9):,.0f} per s, "
             f"{rs.get('epochs', 0)} full pass(es) over the set, the schedule "
             + ("complete" if rs.get("complete") else "not complete"),
             "warm start (--init-from) from the previous shipped model"]
    key = LOSS_KEY[kind]
    c = read_json(land / f"compare-{kind}.json")
    vb = k.get("val_before", {})
    if c:
        parts.append(f"val {key} {c['before']:.4f} (previous model) -> {c['after']:.4f} on "
                     f"{gen.get(f'val_{kind}', '?')}, {c['basis']}")
    elif "val_loss_before" in k and "val_loss_after" in k:
        parts.append(f"val {key} {k['val_loss_before']:.4f} -> {k['val_loss_after']:.4f} on "
                     f"{vb.get('samples')} val samples ({gen.get(f'val_{kind}', '?')}), "
                     f"the shipped and the new bf16 weights measured alike")
    thr = land / f"run-{kind}" / "threshold.json"
    if kind == "deletion" and thr.exists():
        t = read_json(thr) or {}
        parts.append(f"delete_threshold {t.get('best_threshold')} tuned by "
                     f"training/tune_threshold.py on 256 clean edit val samples (--seed 2 "
                     f"--no-augment --scratch-fraction 0), vertex F1 {t.get('val_vertex_f1')}")
    return "; ".join(parts)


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
    c = sub.add_parser("compare")
    c.add_argument("kind", choices=KINDS)
    c.add_argument("files", type=Path)
    c.add_argument("land", type=Path)
    c.add_argument("--bin", default="target/release/meshpad")
    c.add_argument("--cpu", action="store_true", help="measure both again here on the CPU")
    c.add_argument("--out", type=Path)
    n = sub.add_parser("note")
    n.add_argument("kind", choices=KINDS)
    n.add_argument("files", type=Path)
    n.add_argument("land", type=Path)
    a = ap.parse_args(argv)
    if a.cmd == "note":
        print(note(a.kind, a.files, a.land))
        return
    if a.cmd == "compare":
        res = compare(a.kind, a.files, a.land, a.bin, a.cpu)
    elif a.cmd == "valloss":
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

"""Why the shipped addition model makes fewer faces one token per step than with the speculator.

    python3 training/one_token_check.py [--model models/addition] [--val /work/train/ds/val] \
        [--samples 30] [--seeds 1] [--engine [--engine-seeds N]] [--engine-only] \
        [--json OUT.json]

On ``--samples`` from-scratch validation sketches (every 7th from-scratch sample of ``--val``,
read with ``shards.py``) this runs PyTorch ``AdditionModel.generate`` (float32 from the shipped
BF16 weights) at the shipped settings (temperature 0.8, top-k 8, top-p 1, 768 faces:
``pipeline/src/settings.rs``) with and without the speculator, seeds ``0..--seeds``, and reports:

- faces and tokens per output, and how outputs end (``eos`` chosen while more was allowed, or
  forced by the face limit / sequence length);
- the head's eos probability at every vertex boundary where eos is allowed (softmax of the
  masked logits at temperature 1, and in the distribution actually sampled: temperature 0.8,
  top-k 8), by the number of faces generated so far;
- on each mode's own outputs, teacher forced: how often the head's greedy y / z is the token
  chosen, and the mean NLL of the chosen y / z under the head and under the speculator;
- the teacher-forced losses of the head at y and z targets against the speculator's, on the
  first 256 validation samples (``collate_addition``), as a like-for-like version of the
  ``head`` / ``spec_y`` / ``spec_z`` columns of the training log (whose ``head`` averages over
  every target, x, ``&`` and eos included).

``--engine`` also decodes the same sketches with the engine (the ignored test
``sampled_statistics`` of ``engine/tests/generation_parity.rs``, run through cargo with the
caller's ``CARGO_TARGET_DIR``) and reports its means beside PyTorch's (the RNGs differ, so only
the distributions compare).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))

import meshpad_model as mm  # noqa: E402
from make_generation_fixture import traced_generate  # noqa: E402
from shards import Shards, collate_addition  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SHIPPED = dict(temperature=0.8, top_k=8, top_p=1.0, face_limit=768)
BUCKETS = (0, 10, 20, 40, 80, 160, 320, 10_000)


def count_faces(tokens) -> int:
    faces, coords = 0, 0
    for t in list(tokens) + [mm.SPLIT]:
        if t == mm.SPLIT or t == mm.EOS:
            faces += max(0, coords // 3 - 2)
            coords = 0
        elif mm.is_coord(t):
            coords += 1
    return faces


def eos_by_faces(out, trace):
    """``(faces so far, p_eos)`` at every boundary where eos was allowed."""
    rows, coords, faces_done, run_v = [], 0, 0, 0
    for tok, r in zip(out, trace):
        if r["eos_allowed"]:
            rows.append((faces_done, r["p_eos"], r["p_eos_sampled"]))
        if tok == mm.SPLIT:
            run_v = 0
        elif mm.is_coord(tok):
            coords += 1
            if coords % 3 == 0:
                run_v += 1
                if run_v >= 3:
                    faces_done += 1
    return rows


@torch.inference_mode()
def choice_agreement(model, bitmap, view, out):
    """Teacher forced over ``[bos] out``: per vertex, the head's and the speculator's view of
    the y and z that were chosen."""
    body = [t for t in out if t != mm.EOS]
    toks, runs, segs = mm.addition_layout([], body, with_eos=False)
    tt, rt, st = (torch.as_tensor(a)[None] for a in (toks, runs, segs))
    sp = mm.speculator_positions(runs, segs)
    sp = sp[sp + 3 < len(toks)]
    vf = torch.from_numpy(mm.view_features([tuple(view)]))
    o = model(bitmap[None], tt, rt, st, torch.zeros(len(sp), dtype=torch.long),
              torch.as_tensor(sp), view=vf)
    lp = F.log_softmax(o["logits"][0].float(), -1)
    sy, sz = (F.log_softmax(o[k].float(), -1) for k in ("spec_y", "spec_z"))
    x, y, z = sp + 1, sp + 2, sp + 3
    yt, zt = torch.as_tensor(toks[y]), torch.as_tensor(toks[z])
    ar = torch.arange(len(sp))
    return {
        "vertices": len(sp),
        "head_argmax_y": (lp[x].argmax(-1) == yt).float().sum().item(),
        "head_argmax_z": (lp[y].argmax(-1) == zt).float().sum().item(),
        "spec_argmax_y": (sy.argmax(-1) == yt).float().sum().item(),
        "spec_argmax_z": (sz.argmax(-1) == zt).float().sum().item(),
        "head_nll_y": -lp[x, yt].sum().item(),
        "head_nll_z": -lp[y, zt].sum().item(),
        "spec_nll_y": -sy[ar, yt].sum().item(),
        "spec_nll_z": -sz[ar, zt].sum().item(),
    }


@torch.inference_mode()
def slot_losses(model, sh, n: int, batch: int = 16):
    """Teacher-forced CE on the first ``n`` validation samples: head by target kind, spec."""
    sums = {k: [0.0, 0] for k in ("x", "y", "z", "split", "eos", "spec_y", "spec_z")}
    kind = {4: "x", 7: "x", 5: "y", 8: "y", 6: "z", 9: "z", mm.RUN_SPLIT: "split",
            mm.RUN_EOS: "eos"}
    for s in range(0, n, batch):
        ids = list(range(s, min(n, s + batch)))
        b = collate_addition(sh, ids)
        o = model(b["bitmap"], b["tokens"], b["runs"], b["segs"], b["spec_b"], b["spec_t"],
                  view=b["view"])
        tg = b["targets"]
        ce = F.cross_entropy(o["logits"].float().transpose(1, 2), tg.clamp(min=0),
                             reduction="none")
        # the run id of the target token is the run id one position on
        nxt = torch.roll(b["runs"], -1, 1)
        for rid, k in kind.items():
            m = (tg != -100) & (nxt == rid)
            sums[k][0] += ce[m].sum().item()
            sums[k][1] += int(m.sum())
        for k in ("spec_y", "spec_z"):
            c = F.cross_entropy(o[k].float(), b[k], reduction="sum")
            sums[k][0] += c.item()
            sums[k][1] += len(b[k])
    return {k: (v[0] / max(v[1], 1), v[1]) for k, v in sums.items()}


def pick_scratch(sh: Shards, n: int) -> list:
    return [i for i in range(0, sh.count, 7) if len(sh.kept_tokens(i)) == 0][:n]


def run_engine(sh, ids, seeds):
    from safetensors.numpy import save_file

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "inputs.safetensors"
        t = {}
        for k, i in enumerate(ids):
            t[f"sketch_{k}"] = sh.bitmaps([i])[0].astype(np.uint8)
            t[f"view_{k}"] = np.asarray(sh.view[i], np.float32)
        save_file(t, str(path), metadata={"samples": str(len(ids)), "seeds": str(seeds)})
        cmd = ["cargo", "test", "-q", "-p", "meshpad-engine", "--test", "generation_parity",
               "--", "--ignored", "--exact", "sampled_statistics", "--nocapture"]
        env = dict(os.environ, MESHPAD_STATS_INPUT=str(path))
        t0 = time.time()
        r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, check=True)
        rows = [json.loads(l) for l in r.stdout.splitlines() if l.startswith('{"engine"')]
        return rows, time.time() - t0


def summarise(rows):
    faces = np.array([r["faces"] for r in rows], float)
    return {"n": len(rows), "mean_faces": faces.mean(), "median_faces": float(np.median(faces)),
            "mean_tokens": float(np.mean([r["tokens"] for r in rows]))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=str(REPO / "models" / "addition"))
    ap.add_argument("--val", default="/work/train/ds/val")
    ap.add_argument("--samples", type=int, default=30)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--loss-samples", type=int, default=256)
    ap.add_argument("--engine", action="store_true")
    ap.add_argument("--engine-seeds", type=int, default=None,
                    help="seeds per sketch for the engine (default: --seeds)")
    ap.add_argument("--engine-only", action="store_true",
                    help="skip PyTorch; only the engine's figures")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    torch.set_num_threads(2)
    model = mm.load_model_dir(args.model, dtype=torch.float32)
    sh = Shards.load(args.val)
    ids = pick_scratch(sh, args.samples)
    report = {"samples": len(ids), "seeds": args.seeds, "settings": SHIPPED, "modes": {}}
    t0 = time.time()
    for mode, spec in (("speculator", True), ("one_token", False)):
        if args.engine_only:
            report["modes"][mode] = {}
            continue
        gens, eos_rows, agree = [], [], {}
        for i in ids:
            bitmap = torch.from_numpy(sh.bitmaps([i])[0])
            view = sh.view[i]
            for seed in range(args.seeds):
                out, trace = traced_generate(model, bitmap, [], view, use_speculator=spec,
                                             grammar=True, seed=seed, **SHIPPED)
                last = trace[-1]
                ended = ("eos" if last["n_allowed"] > 1 else "forced") \
                    if out[-1] == mm.EOS else "budget"
                gens.append({"sample": int(i), "seed": seed, "faces": count_faces(out),
                             "tokens": len(out) - (out[-1] == mm.EOS), "ended": ended,
                             "p_eos_at_end": last["p_eos"]})
                print(f"[{time.time() - t0:.0f}s] {mode} {json.dumps(gens[-1])}", flush=True)
                eos_rows += eos_by_faces(out, trace)
                for k, v in choice_agreement(model, bitmap, view, out).items():
                    agree[k] = agree.get(k, 0) + v
        nv = max(agree["vertices"], 1)
        fr = np.array(eos_rows) if eos_rows else np.zeros((0, 3))
        by = {}
        for lo, hi in zip(BUCKETS[:-1], BUCKETS[1:]):
            m = (fr[:, 0] >= lo) & (fr[:, 0] < hi)
            if m.any():
                by[f"{lo}-{hi - 1}"] = {"boundaries": int(m.sum()),
                                        "mean_p_eos": float(fr[m, 1].mean()),
                                        "mean_p_eos_sampled": float(fr[m, 2].mean())}
        report["modes"][mode] = {
            **summarise(gens),
            "ended": {e: sum(g["ended"] == e for g in gens) for e in ("eos", "forced", "budget")},
            "boundaries_with_eos_allowed": len(eos_rows),
            "mean_p_eos_per_boundary": float(fr[:, 1].mean()) if len(fr) else None,
            "mean_p_eos_sampled_per_boundary": float(fr[:, 2].mean()) if len(fr) else None,
            "p_eos_by_faces_so_far": by,
            "teacher_forced_on_own_outputs": {
                "vertices": agree["vertices"],
                **{k: agree[k] / nv for k in agree if k != "vertices"},
            },
            "generations": gens,
        }
        print(f"[{time.time() - t0:.0f}s] {mode}: " + json.dumps(
            {k: v for k, v in report["modes"][mode].items() if k != "generations"}), flush=True)
    if not args.engine_only:
        report["pytorch_seconds"] = time.time() - t0
        report["val_slot_losses"] = slot_losses(model, sh, min(args.loss_samples, sh.count))
        print("teacher-forced val CE (nats, count):", json.dumps(report["val_slot_losses"]))
    if args.engine or args.engine_only:
        seeds = args.engine_seeds or args.seeds
        report["engine_seeds"] = seeds
        rows, secs = run_engine(sh, ids, seeds)
        report["engine_seconds"] = secs
        for mode, spec in (("speculator", True), ("one_token", False)):
            r = [x for x in rows if x["speculator"] == spec]
            e = summarise(r)
            e["finish"] = {f: sum(x["finish"] == f for x in r)
                           for f in sorted({x["finish"] for x in r})}
            e["per_sample_mean_faces"] = [
                float(np.mean([x["faces"] for x in r if x["sample"] == k])) for k in range(len(ids))]
            report["modes"][mode]["engine"] = e
            print(f"engine {mode}: {json.dumps(e)}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

"""Shards, losses, a training step, the CLI (checkpoint/resume/export), fixtures and the bench."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import meshpad_model as mm
import train
from conftest import SMALL, TRAINING
from export import export_model, load_checkpoint_model
from shards import Shards, collate_addition, collate_deletion, make_batches


def test_shards_load_and_collate_align_targets(synth_dir):
    sh = Shards.load(synth_dir)
    assert sh.count == 96
    ids = [0, 1, 2, 3]
    b = collate_addition(sh, ids)
    for r, i in enumerate(ids):
        kept, tgt = sh.kept_tokens(i), sh.target_tokens(i)
        row = b["tokens"][r].numpy()
        k = len(kept)
        assert row[k] == mm.BOS and (row[:k] == kept).all()
        assert (row[k + 1 : k + 1 + len(tgt)] == tgt).all() and row[k + 1 + len(tgt)] == mm.EOS
        # head targets: exactly the next tokens of the generated segment
        t = b["targets"][r].numpy()
        sup = np.nonzero(t != -100)[0]
        assert sup.tolist() == list(range(k, k + len(tgt) + 1))
        assert (t[sup] == row[sup + 1]).all()
    # speculator positions point at the token before an x coordinate of the generated segment
    sb, st = b["spec_b"], b["spec_t"]
    assert (b["runs"][sb, st + 1] % 3 == 1).all()  # 4 or 7
    assert (b["segs"][sb, st] == 1).all()
    assert torch.equal(b["spec_y"], b["tokens"][sb, st + 2])
    assert torch.equal(b["spec_z"], b["tokens"][sb, st + 3])
    bm = b["bitmap"]
    assert bm.shape == (4, 2, 128, 128) and set(bm.unique().tolist()) <= {0.0, 1.0}


def test_deletion_collate_labels_follow_del_labels(synth_dir):
    sh = Shards.load(synth_dir)
    b = collate_deletion(sh, [5, 6])
    for r, i in enumerate([5, 6]):
        lab = sh.del_token_labels(i)
        occ = b["occ_t"][b["occ_b"] == r].numpy()
        assert (b["labels"][b["occ_b"] == r].numpy() == (lab[occ - 1] == 1)).all()
        assert len(occ) == int((lab != 2).sum()) // 3


def test_batches_respect_the_token_budget_and_cover_every_sample():
    rng = np.random.default_rng(0)
    lengths = rng.integers(50, 2049, size=500)
    batches = make_batches(lengths, 8192, 64, rng, pool=128)
    flat = sorted(i for bt in batches for i in bt)
    assert flat == list(range(500))
    for bt in batches:
        assert len(bt) == 1 or len(bt) * (max(lengths[bt]) + 64) <= 8192


def test_lr_schedule_warms_up_and_ends_at_the_floor():
    lr = [train.lr_at(f, 1e-3, 0.1, 0.1) for f in np.linspace(0, 1, 101)]
    assert lr[0] < lr[5] < lr[10]
    assert abs(lr[10] - 1e-3) < 1e-9
    assert all(a >= b for a, b in zip(lr[10:], lr[11:]))
    assert abs(lr[-1] - 1e-4) < 1e-12
    assert train.lr_at(2.0, 1e-3, 0.1, 0.1) == pytest.approx(1e-4)


@pytest.mark.parametrize("model_type", ["addition", "deletion"])
def test_training_steps_reduce_the_loss(synth_dir, model_type):
    sh = Shards.load(synth_dir)
    cfg = mm.MeshPadConfig.default(model_type, **SMALL)
    torch.manual_seed(0)
    m = mm.build_model(cfg)
    m.init_weights(0)
    opt = torch.optim.AdamW(m.parameters(), lr=3e-3)
    ids = list(range(8))
    if model_type == "addition":
        b = collate_addition(sh, ids)
        fn = lambda: train.addition_losses(m, b, 1.0)  # noqa: E731
    else:
        b = collate_deletion(sh, ids)
        fn = lambda: train.deletion_losses(m, b)  # noqa: E731
    losses = []
    for _ in range(15):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = fn()
        out["loss"].backward()
        opt.step()
        opt.zero_grad()
        losses.append(float(out["loss"].detach()))
    assert losses[-1] < 0.8 * losses[0], losses


def test_export_round_trip_preserves_outputs(tmp_path):
    cfg = mm.MeshPadConfig.default("addition", **SMALL)
    m = mm.AdditionModel(cfg)
    m.init_weights(1)
    for dtype in (torch.float32, torch.bfloat16, torch.float16):
        out = export_model(m, tmp_path / str(dtype), dtype)
        back = mm.load_model_dir(out)
        assert next(back.parameters()).dtype == dtype
        assert json.loads((out / "config.json").read_text()) == cfg.to_dict()
    back = mm.load_model_dir(tmp_path / str(torch.float32))
    x = torch.zeros(1, 2, 128, 128)
    t = torch.tensor([[mm.BOS, 10, 11, 12]])
    r = torch.tensor([[0, 4, 5, 6]])
    s = torch.ones_like(t)
    m.eval()
    with torch.no_grad():
        assert torch.equal(m(x, t, r, s)["logits"], back(x, t, r, s)["logits"])


def test_load_rejects_wrong_tensor_names(tmp_path):
    from safetensors.torch import save_file

    cfg = mm.MeshPadConfig.default("deletion", **SMALL)
    m = mm.DeletionModel(cfg)
    mm.save_model_dir(m, tmp_path, torch.float32)
    sd = {k: v for k, v in m.state_dict().items() if k != "ln_f.bias"}
    save_file(sd, str(tmp_path / "model.safetensors"))
    with pytest.raises(ValueError, match="ln_f.bias"):
        mm.load_model_dir(tmp_path)


def test_cli_trains_checkpoints_resumes_and_exports(synth_dir, tmp_path):
    run = tmp_path / "run"
    args = ["--model", "addition", "--data", str(synth_dir), "--val", str(synth_dir),
            "--out", str(run), "--log-every", "1", "--val-samples", "16",
            "--batch-tokens", "2048", "--threads", "1", "--d-model", "32", "--n-heads", "4",
            "--d-ff", "64", "--layers", "1", "--sketch-layers", "1"]
    train.main([*args, "--max-steps", "3"])
    for f in ("checkpoint.pt", "log.csv", "val.csv", "loss.png", "summary.json",
              "export/config.json", "export/model.safetensors"):
        assert (run / f).exists(), f
    train.main([*args, "--max-steps", "6", "--resume"])
    rows = list(csv.DictReader(open(run / "log.csv")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    assert json.loads((run / "summary.json").read_text())["steps"] == 6
    m = load_checkpoint_model(run)
    assert m.cfg.d_model == 32
    exported = mm.load_model_dir(run / "export")
    assert next(exported.parameters()).dtype == torch.bfloat16


def test_committed_fixtures_are_what_make_fixtures_writes(tmp_path):
    import make_fixtures

    make_fixtures.main(["--out", str(tmp_path)])
    committed = make_fixtures.DEFAULT_OUT
    for sub in ("addition", "deletion"):
        for f in ("config.json", "model.safetensors", "fixture.safetensors"):
            assert (tmp_path / sub / f).read_bytes() == (committed / sub / f).read_bytes(), f
    total = sum(p.stat().st_size for p in committed.rglob("*") if p.is_file())
    assert total < 1_000_000


def test_bench_reference_prints_one_json_line(tmp_path):
    script = str(TRAINING / "bench_reference.py")
    subprocess.run([sys.executable, script, "--random-init", str(tmp_path / "m")], check=True,
                   capture_output=True)
    # shrink the run: 20 tokens, 5 warm-up
    out = subprocess.run([sys.executable, script, str(tmp_path / "m"), "--tokens", "20",
                          "--warmup", "5", "--threads", "1"], check=True, capture_output=True,
                         text=True).stdout.strip().splitlines()
    assert len(out) == 1
    res = json.loads(out[0])
    assert res["threads"] == 1 and res["dtype"] == "BF16" and res["tokens"] == 20
    assert res["reference_tokens_per_s"] > 0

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
from conftest import SMALL, TRAINING, VIEW
from export import export_model, load_checkpoint_model
from shards import Shards, ShardError, collate_addition, collate_deletion, make_batches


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
    # every sketch travels with its view (v1 shards have it too)
    assert sh.del_features is None
    assert b["view"].dtype == torch.float32 and b["view"].shape == (4, 8)
    assert torch.equal(b["view"], torch.from_numpy(mm.view_features(sh.view[ids])))


def test_deletion_collate_labels_follow_del_labels(synth_dir):
    sh = Shards.load(synth_dir)
    b = collate_deletion(sh, [5, 6])
    assert b["features"] is None and b["view"].shape == (2, 8)
    for r, i in enumerate([5, 6]):
        lab = sh.del_token_labels(i)
        occ = b["occ_t"][b["occ_b"] == r].numpy()
        assert (b["labels"][b["occ_b"] == r].numpy() == (lab[occ - 1] == 1)).all()
        assert len(occ) == int((lab != 2).sum()) // 3


def test_v1_shards_refuse_vertex_features(synth_dir):
    sh = Shards.load(synth_dir)
    with pytest.raises(ShardError, match="no del_features.*v1"):
        collate_deletion(sh, [0, 1], mm.VERTEX_FEATURES)


def test_v2_shards_round_trip_del_features_through_collate(synth_dir, synth_v2_dir):
    v1, sh = Shards.load(synth_dir), Shards.load(synth_v2_dir)
    manifest = json.loads((synth_v2_dir / "manifest.json").read_text())
    assert manifest["format_version"] == 3
    # the same samples as the v1 set, plus del_features aligned with del_tokens
    assert np.array_equal(sh.dele[0], v1.dele[0]) and np.array_equal(sh.view, v1.view)
    assert sh.del_features.dtype == np.uint8
    assert sh.del_features.shape == (len(sh.dele[0]), mm.VERTEX_FEATURES)
    limits = np.array(mm.VERTEX_FEATURE_DIVISORS)
    ids = [5, 6, 7, 40, 95]  # across shards
    b = collate_deletion(sh, ids, mm.VERTEX_FEATURES)
    f = b["features"]
    assert f.dtype == torch.float32 and f.shape == (*b["tokens"].shape, mm.VERTEX_FEATURES)
    for r, i in enumerate(ids):
        toks, o = sh.del_tokens(i), sh.dele[1]
        counts = sh.del_features[o[i] : o[i + 1]]
        # the definition: values within their divisors, zero on `&`, one vector per vertex
        assert (counts <= limits).all() and (counts[toks == mm.SPLIT] == 0).all()
        coord = np.flatnonzero(toks != mm.SPLIT).reshape(-1, 3)
        assert all((counts[c] == counts[c[0]]).all() for c in coord)
        n = int(b["lengths"][r])
        row = f[r].numpy()
        assert (row[0] == 0).all() and (row[n - 1] == 0).all() and (row[n:] == 0).all()
        np.testing.assert_array_equal(row[1 : n - 1], counts / limits.astype(np.float32))
    assert f.max() > 0
    # a six-feature model gets the first six columns
    b6 = collate_deletion(sh, ids, 6)["features"]
    np.testing.assert_array_equal(b6.numpy(), f[..., :6].numpy())
    # and without vertex features the v3 set collates like the v1 one
    b0, b1 = collate_deletion(sh, ids), collate_deletion(v1, ids)
    assert b0["features"] is None
    assert all(torch.equal(b0[k], b1[k]) for k in ("tokens", "runs", "labels", "view"))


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
def test_training_steps_reduce_the_loss(synth_v2_dir, model_type):
    sh = Shards.load(synth_v2_dir)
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
        b = collate_deletion(sh, ids, cfg.vertex_features)
        assert b["features"] is not None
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
    v = torch.from_numpy(mm.view_features([VIEW]))
    m.eval()
    with torch.no_grad():
        assert torch.equal(m(x, t, r, s, view=v)["logits"], back(x, t, r, s, view=v)["logits"])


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
            "--d-ff", "64", "--layers", "1", "--sketch-layers", "1", "--total-tokens", "20000"]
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
    assert res["view"] == [-45.0, 30.0]  # the top-front-left evaluation view by default


def test_bench_reference_decodes_from_the_given_view(tmp_path, capsys):
    import bench_reference as br

    cfg = mm.MeshPadConfig.default("addition", **SMALL)
    m = mm.AdditionModel(cfg)
    m.init_weights(2)
    mm.save_model_dir(m, tmp_path, torch.float32)
    # the prefill gets the view features of --view (negative azimuth written either way)
    m = m.eval()
    seen = []
    prefill = m.prefill
    m.prefill = lambda *a: seen.append(a[3]) or prefill(*a)  # noqa: E731
    br.decode(m, torch.zeros(2, 128, 128), 3, torch.float32, br.view_tensor(m, (-45.0, 30.0)))
    assert torch.equal(seen[0], torch.from_numpy(mm.view_features([(-45.0, 30.0)])))
    for form in (["--view", "-12.5,40"], ["--view=-12.5,40"]):
        br.main([str(tmp_path), "--tokens", "4", "--warmup", "1", "--threads", "1", *form])
        res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert res["view"] == [-12.5, 40.0]
    with pytest.raises(SystemExit):
        br.main([str(tmp_path), "--view", "-12.5"])


def v1_model_dir(model_type, out: Path, seed: int):
    """A model directory as schema 1 wrote it (no view / vertex inputs, ``schema_version`` 1);
    returns the in-memory network that computes what it did."""
    cfg = mm.MeshPadConfig.default(model_type, **SMALL, view_features=0, vertex_features=0)
    old = mm.build_model(cfg)
    old.init_weights(seed)
    with torch.no_grad():  # non-trivial norms and biases, so that a missed copy shows
        for k, p in old.named_parameters():
            if k.endswith("bias") or ".ln" in k or k.startswith("ln_f"):
                p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(7)))
    mm.save_model_dir(old, out, torch.float32)
    d = json.loads((out / "config.json").read_text())
    d["schema_version"] = 1
    del d["view_features"], d["vertex_features"]
    (out / "config.json").write_text(json.dumps(d, indent=2) + "\n")
    return old.eval()


@pytest.mark.parametrize("model_type", ["addition", "deletion"])
def test_warm_start_from_schema_1_reproduces_it_at_step_0(tmp_path, model_type):
    old = v1_model_dir(model_type, tmp_path / "v1", seed=3)
    new = mm.build_model(mm.MeshPadConfig.default(model_type, **SMALL))
    new.init_weights(0)  # the new projections start random ...
    assert new.sketch.view.weight.abs().sum() > 0
    info = train.warm_start(new, tmp_path / "v1")
    new.eval()
    want_new = ["sketch.view.weight", "sketch.view.bias"]
    if model_type == "deletion":
        want_new.append("embed.vertex.weight")
    assert sorted(info["new"]) == sorted(want_new)  # ... and the warm start zeroes them
    assert info["copied"] == len(old.state_dict()) and info["config"]["schema_version"] == 1
    sd = new.state_dict()
    assert all(sd[k].abs().sum() == 0 for k in want_new)
    assert all(torch.equal(sd[k], v) for k, v in old.state_dict().items())
    rng = np.random.default_rng(4)
    from synth_data import random_runs, random_window_counts, random_sketch_bits, runs_to_tokens

    bitmap = torch.from_numpy(random_sketch_bits(rng).astype(np.float32))
    s = runs_to_tokens(random_runs(rng, 3))
    with torch.no_grad():
        if model_type == "addition":
            kw = dict(kept=s[:9].tolist(), max_new_tokens=40, use_speculator=True)
            assert new.generate(bitmap, view=VIEW, **kw) == old.generate(bitmap, **kw)
            toks, runs, segs = (torch.from_numpy(a)[None] for a in mm.addition_layout(s[:9], s))
            v = torch.from_numpy(mm.view_features([(30.0, 5.0)]))
            assert torch.equal(new(bitmap[None], toks, runs, segs, view=v)["logits"],
                               old(bitmap[None], toks, runs, segs)["logits"])
        else:
            got = new.vertex_logits(bitmap, s.tolist(), view=VIEW,
                                    counts=random_window_counts(rng, s))
            assert torch.equal(got, old.vertex_logits(bitmap, s.tolist()))


def test_warm_start_widens_a_six_feature_deletion_model(tmp_path):
    old = mm.DeletionModel(mm.MeshPadConfig.default("deletion", vertex_features=6, **SMALL))
    old.init_weights(8)
    mm.save_model_dir(old, tmp_path / "six", torch.float32)
    new = mm.build_model(mm.MeshPadConfig.default("deletion", **SMALL))
    new.init_weights(0)
    info = train.warm_start(new, tmp_path / "six")
    w = new.state_dict()["embed.vertex.weight"]
    assert w.shape[1] == mm.VERTEX_FEATURES and info["new"] == ["embed.vertex.weight[:, 6:]"]
    assert torch.equal(w[:, :6], old.state_dict()["embed.vertex.weight"])
    assert w[:, 6:].abs().sum() == 0
    # at step 0 the widened model computes what the old one did, whatever the new inputs say
    from synth_data import random_runs, random_window_counts, random_sketch_bits, runs_to_tokens

    rng = np.random.default_rng(9)
    bitmap = torch.from_numpy(random_sketch_bits(rng).astype(np.float32))
    s = runs_to_tokens(random_runs(rng, 3))
    counts = random_window_counts(rng, s)
    with torch.no_grad():
        got = new.eval().vertex_logits(bitmap, s.tolist(), view=VIEW, counts=counts)
        want = old.eval().vertex_logits(bitmap, s.tolist(), view=VIEW, counts=counts)
    assert torch.equal(got, want)


def test_warm_start_rejects_other_sizes(tmp_path):
    v1_model_dir("deletion", tmp_path / "v1", seed=1)
    other = mm.build_model(mm.MeshPadConfig.default("deletion", **{**SMALL, "d_ff": 96}))
    with pytest.raises(SystemExit, match="mlp.fc1.weight"):
        train.warm_start(other, tmp_path / "v1")


def test_cli_warm_starts_a_deletion_run_on_v2_shards(synth_v2_dir, tmp_path):
    import model_card

    v1_model_dir("deletion", tmp_path / "v1", seed=5)
    run = tmp_path / "run"
    # sizes come from the model warm-started from (the --d-model etc. defaults are ignored)
    train.main(["--model", "deletion", "--data", str(synth_v2_dir), "--val", str(synth_v2_dir),
                "--out", str(run), "--log-every", "1", "--val-samples", "8",
                "--batch-tokens", "2048", "--threads", "1", "--max-steps", "2",
                "--total-tokens", "5000", "--init-from", str(tmp_path / "v1")])
    summary = json.loads((run / "summary.json").read_text())
    assert summary["init_from"]["config"]["schema_version"] == 1
    assert "embed.vertex.weight" in summary["init_from"]["new"]
    exported = mm.load_model_dir(run / "export")
    assert exported.cfg.d_model == SMALL["d_model"] and exported.cfg.vertex_features == 9
    model_card.main([str(run), str(tmp_path / "card")])
    card = (tmp_path / "card" / "MODEL_CARD.md").read_text()
    assert "warm start from" in card and "vertex features" in card
    assert "`embed.vertex.weight` (zero)" in card


def test_tune_threshold_runs_v2_models_on_v2_shards(synth_dir, synth_v2_dir, tmp_path, capsys):
    import tune_threshold

    m = mm.DeletionModel(mm.MeshPadConfig.default("deletion", **SMALL))
    m.init_weights(6)
    mm.save_model_dir(m, tmp_path, torch.float32)
    tune_threshold.main([str(tmp_path), "--data", str(synth_v2_dir), "--limit", "4", "--write"])
    res = json.loads([ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")][0])
    assert 0 < res["best_threshold"] < 1
    assert mm.load_model_dir(tmp_path).cfg.delete_threshold == res["best_threshold"]
    # the per-sample inputs are the sample's view and its vertex features
    sh = Shards.load(synth_v2_dir)
    kw = tune_threshold.sample_inputs(m, sh, 7)
    assert kw["view"] == [float(v) for v in sh.view[7]]
    assert np.array_equal(kw["counts"], sh.del_features[sh.dele[1][7] : sh.dele[1][8]])
    with pytest.raises(SystemExit, match="no del_features"):
        tune_threshold.main([str(tmp_path), "--data", str(synth_dir), "--limit", "2"])


def test_export_refuses_a_schema_1_checkpoint_with_the_way_forward(tmp_path):
    cfg = mm.MeshPadConfig.default("addition", **SMALL).to_dict()
    torch.save({"config": {**cfg, "schema_version": 1}, "model": {}}, tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError, match="schema_version 1.*--init-from"):
        load_checkpoint_model(tmp_path)

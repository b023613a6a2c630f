"""Reference model: tensor names, layouts, KV-cache decoding, generation."""

import numpy as np
import pytest
import torch

import meshpad_model as mm
from conftest import SMALL, VIEW
from make_fixtures import fixture_init
from synth_data import random_runs, random_window_counts, runs_to_tokens, random_sketch_bits


def spec_shapes(cfg):
    """Shapes of MODEL_SPEC.md section 5, written out independently of the module code."""
    d, f, v, p = cfg.d_model, cfg.d_ff, cfg.vocab_size, cfg.n_prefix
    pp = cfg.sketch_channels * cfg.patch_size**2
    s = {"sketch.patch.weight": [d, pp], "sketch.patch.bias": [d], "sketch.pos": [p, d],
         "sketch.ln_f.weight": [d], "sketch.ln_f.bias": [d], "embed.token": [v, d],
         "embed.run": [10, d], "embed.segment": [2, d], "embed.pos": [cfg.max_seq_len, d],
         "ln_f.weight": [d], "ln_f.bias": [d]}
    blocks = [f"sketch.layers.{i}" for i in range(cfg.sketch_layers)]
    blocks += [f"layers.{i}" for i in range(cfg.layers)]
    for b in blocks:
        for ln in ("ln1", "ln2"):
            s[f"{b}.{ln}.weight"] = [d]
            s[f"{b}.{ln}.bias"] = [d]
        for m in "qkvo":
            s[f"{b}.attn.{m}.weight"] = [d, d]
            s[f"{b}.attn.{m}.bias"] = [d]
        s[f"{b}.mlp.fc1.weight"], s[f"{b}.mlp.fc1.bias"] = [f, d], [f]
        s[f"{b}.mlp.fc2.weight"], s[f"{b}.mlp.fc2.bias"] = [d, f], [d]
    if cfg.view_features:
        s["sketch.view.weight"], s["sketch.view.bias"] = [d, 8], [d]
    if cfg.vertex_features:
        s["embed.vertex.weight"] = [d, cfg.vertex_features]
    if cfg.model_type == "addition":
        s["head.weight"] = [v, d]
        for j in range(2):
            s[f"spec.proj.{j}.weight"] = [d, d]
            s[f"spec.head.{j}.weight"] = [v, d]
            s[f"spec.emb.{j}.weight"] = [v, d]
            s[f"spec.ln.{j}.weight"] = [d]
            s[f"spec.ln.{j}.bias"] = [d]
    else:
        s["del_head.fc1.weight"], s["del_head.fc1.bias"] = [d, 3 * d], [d]
        s["del_head.fc2.weight"], s["del_head.fc2.bias"] = [1, d], [1]
    return s


@pytest.mark.parametrize("model_type", ["addition", "deletion"])
@pytest.mark.parametrize("small", [False, True])
def test_state_dict_names_and_shapes_are_the_spec(model_type, small):
    cfg = mm.MeshPadConfig.default(model_type, **(SMALL if small else {}))
    sd = mm.build_model(cfg).state_dict()
    want = spec_shapes(cfg)
    assert {k: list(v.shape) for k, v in sd.items()} == want
    assert set(mm.spec_tensor_names(cfg)) == set(want)


def test_default_config_matches_spec_example():
    cfg = mm.MeshPadConfig.default("addition")
    d = cfg.to_dict()
    assert d["d_model"] == 256 and d["n_heads"] == 8 and d["layers"] == 4
    assert abs(d["speculator"]["emb_scale"] - 7.28) < 0.01
    assert "delete_threshold" not in d
    assert mm.MeshPadConfig.from_dict(d) == cfg
    dd = mm.MeshPadConfig.default("deletion").to_dict()
    assert dd["delete_threshold"] == 0.5 and "speculator" not in dd


def test_config_inputs_of_schema_2():
    add, dele = mm.MeshPadConfig.default("addition"), mm.MeshPadConfig.default("deletion")
    assert (add.view_features, add.vertex_features) == (8, 0)
    assert (dele.view_features, dele.vertex_features) == (8, 9)
    # a 6-feature deletion config (window counts only) still loads
    assert mm.MeshPadConfig.default("deletion", vertex_features=6).vertex_features == 6
    for k, v in (("view_features", 7), ("vertex_features", 5)):
        with pytest.raises(ValueError, match=k):
            mm.MeshPadConfig.default("deletion", **{k: v})
    with pytest.raises(ValueError, match="vertex_features"):
        mm.MeshPadConfig.default("addition", vertex_features=6)


def test_view_and_vertex_feature_values():
    f = mm.view_features([[0.0, 30.0], [-90.0, 0.0]])
    assert f.dtype == np.float32 and f.shape == (2, 8)
    np.testing.assert_allclose(f[0], [0, 1, 0.5, np.sqrt(0.75), 0, 1, np.sqrt(0.75), 0.5],
                               atol=1e-7)
    np.testing.assert_allclose(f[1], [-1, 0, 0, 1, 0, -1, 0, 1], atol=1e-7)
    v = mm.vertex_feature_values(np.array([[3, 0, 7, 1, 13, 2, 31, 4, 1]], np.uint8))
    assert v.dtype == np.float32
    np.testing.assert_allclose(v[0], [1, 0, 1, 1 / 7, 1, 2 / 13, 1, 4 / 31, 1], rtol=1e-7)
    # a six-feature model reads the first six values; format v2 rows are six wide
    np.testing.assert_array_equal(mm.vertex_feature_values(v * 0 + 1, 6).shape, (1, 6))
    six = mm.vertex_feature_values(np.array([[3, 0, 7, 1, 13, 2]], np.uint8))
    np.testing.assert_allclose(six[0], [1, 0, 1, 1 / 7, 1, 2 / 13], rtol=1e-7)
    with pytest.raises(ValueError):
        mm.vertex_feature_values(np.zeros((1, 6), np.uint8), 9)


def test_config_rejects_unknown_fields_and_versions():
    d = mm.MeshPadConfig.default("addition").to_dict()
    with pytest.raises(ValueError):
        mm.MeshPadConfig.from_dict({**d, "bogus": 1})
    with pytest.raises(ValueError):
        mm.MeshPadConfig.from_dict({**d, "schema_version": 1})
    with pytest.raises(ValueError):
        mm.MeshPadConfig.from_dict({**d, "sequence_layout": "other"})


def test_run_ids_restart_at_split_and_segment():
    c = lambda n: [10] * n  # noqa: E731 - n coordinate tokens
    seg = np.array(c(12) + [mm.SPLIT] + c(9))
    want = [4, 5, 6] * 3 + [7, 8, 9] + [3] + [4, 5, 6] * 3
    assert mm.run_ids(seg).tolist() == want
    toks, runs, segs = mm.addition_layout(c(6), c(3))
    assert runs.tolist() == [4, 5, 6, 4, 5, 6, 0, 4, 5, 6, 1]
    assert segs.tolist() == [0] * 6 + [1] * 5
    tr = mm.RunTracker()
    assert [tr.push(int(t)) for t in [mm.BOS, *seg.tolist(), mm.EOS]] == [0, *want, 1]


def test_speculator_positions_and_occurrences():
    kept = [10] * 9
    target = [11] * 9 + [mm.SPLIT] + [12] * 9
    toks, runs, segs = mm.addition_layout(kept, target)
    sp = mm.speculator_positions(runs, segs)
    # bos at 9 -> x at 10; then z tokens at 12, 15 -> x at 13, 16; & at 19 -> 20, 23, 26
    assert sp.tolist() == [9, 12, 15, 19, 22, 25]
    assert all(runs[t + 1] in mm.RUN_X_IDS for t in sp)
    dt, dr = mm.deletion_layout(target)
    assert mm.vertex_occurrences(dr).tolist() == [1, 4, 7, 11, 14, 17]


def small_addition(seed=0, **over):
    cfg = mm.MeshPadConfig.default("addition", **SMALL, **over)
    m = mm.AdditionModel(cfg)
    fixture_init(m, seed)
    return m.eval()


def test_kv_cache_decode_equals_full_forward():
    m = small_addition().double()
    rng = np.random.default_rng(5)
    kept = runs_to_tokens(random_runs(rng, 2))
    target = runs_to_tokens(random_runs(rng, 3))
    toks, runs, segs = mm.addition_layout(kept, target)
    bitmap = torch.from_numpy(random_sketch_bits(rng).astype(np.float64))[None]
    vf = torch.from_numpy(mm.view_features([VIEW])).double()
    with torch.no_grad():
        full = m(bitmap, torch.from_numpy(toks)[None], torch.from_numpy(runs)[None],
                 torch.from_numpy(segs)[None], view=vf)["logits"][0, len(kept):]
        for chunk in (1, 3):  # one token per step, and one vertex per step
            cache = m.new_cache(len(toks))
            hs = [m.prefill(bitmap, kept.tolist(), cache, vf)]
            gen = toks[len(kept) + 1:]
            for i in range(0, len(gen), chunk):
                sl = slice(len(kept) + 1 + i, len(kept) + 1 + i + chunk)
                hs.append(m.step(cache, torch.from_numpy(toks[sl])[None],
                                 torch.from_numpy(runs[sl])[None],
                                 torch.from_numpy(segs[sl])[None])[0])
            inc = m.head(torch.cat(hs, 0))
            assert inc.shape == full.shape
            assert (inc - full).abs().max().item() < 1e-10


def check_grammar(seq, max_len):
    """The generated segment decodes to triangles: runs of >= 3 vertices, no degenerate face."""
    assert len(seq) <= max_len
    body = seq[:-1] if seq and seq[-1] == mm.EOS else seq
    assert mm.BOS not in body and mm.PAD not in body and mm.EOS not in body
    runs, cur = [], []
    for t in body:
        if t == mm.SPLIT:
            runs.append(cur)
            cur = []
        else:
            cur.append(t)
    runs.append(cur)
    for r in runs:
        assert len(r) % 3 == 0 and len(r) >= 9, r
        vs = [tuple(r[i:i + 3]) for i in range(0, len(r), 3)]
        for i in range(2, len(vs)):
            assert len({vs[i - 2], vs[i - 1], vs[i]}) == 3


@pytest.mark.parametrize("spec", [False, True])
def test_generate_follows_grammar_and_is_seeded(spec):
    m = small_addition(1)
    bitmap = torch.from_numpy(random_sketch_bits(np.random.default_rng(2)).astype(np.float32))
    kw = dict(kept=[10, 11, 12] * 3, max_new_tokens=60, use_speculator=spec, view=VIEW)
    greedy = m.generate(bitmap, **kw)
    check_grammar(greedy, 60)
    a = m.generate(bitmap, temperature=1.0, top_k=20, top_p=0.9, seed=7, **kw)
    b = m.generate(bitmap, temperature=1.0, top_k=20, top_p=0.9, seed=7, **kw)
    assert a == b
    check_grammar(a, 60)


def test_generate_without_grammar_respects_the_budget():
    m = small_addition(3)
    seq = m.generate(torch.zeros(2, 128, 128), max_new_tokens=30, grammar=False, view=VIEW)
    assert 0 < len(seq) <= 30 and all(0 <= t < 132 for t in seq)
    assert mm.EOS not in seq[:-1]


def test_deletion_logits_one_per_occurrence_and_padding_invariant():
    cfg = mm.MeshPadConfig.default("deletion", **SMALL)
    m = mm.DeletionModel(cfg)
    fixture_init(m, 4)
    m.eval()
    rng = np.random.default_rng(6)
    s = runs_to_tokens(random_runs(rng, 2))
    bitmap = torch.from_numpy(random_sketch_bits(rng).astype(np.float32))
    counts = random_window_counts(rng, s)
    single = m.vertex_logits(bitmap, s.tolist(), view=VIEW, counts=counts)
    assert single.shape == ((len(s) - int((s == mm.SPLIT).sum())) // 3,)
    # the same sample right-padded in a batch with a longer one gives the same logits
    toks, runs = mm.deletion_layout(s)
    t = len(toks) + 7
    tb = torch.full((2, t), mm.PAD)
    rb = torch.full((2, t), mm.RUN_PAD)
    tb[0, : len(toks)], rb[0, : len(toks)] = torch.from_numpy(toks), torch.from_numpy(runs)
    s2 = runs_to_tokens(random_runs(rng, 2, 5, 5))[: t - 2]
    t2, r2 = mm.deletion_layout(s2)
    tb[1, : len(t2)], rb[1, : len(t2)] = torch.from_numpy(t2), torch.from_numpy(r2)
    fb = torch.zeros(2, t, mm.VERTEX_FEATURES)
    fb[0, 1 : len(toks) - 1] = torch.from_numpy(mm.vertex_feature_values(counts))
    fb[1, 1 : len(t2) - 1] = torch.from_numpy(
        mm.vertex_feature_values(random_window_counts(rng, s2)))
    vb = torch.from_numpy(mm.view_features([VIEW, (30.0, 10.0)]))
    occ = torch.from_numpy(mm.vertex_occurrences(runs))
    with torch.no_grad():
        batched = m(bitmap[None].expand(2, -1, -1, -1), tb, rb, torch.zeros_like(occ), occ,
                    torch.tensor([len(toks), len(t2)]), view=vb, feats=fb)
    assert torch.allclose(batched, single, atol=1e-5)


def test_fast_prefix_lm_attention_equals_the_explicit_mask():
    m = small_addition(8).double()
    rng = np.random.default_rng(9)
    toks, runs, segs = mm.addition_layout(runs_to_tokens(random_runs(rng, 2)),
                                          runs_to_tokens(random_runs(rng, 2)))
    bitmap = torch.from_numpy(random_sketch_bits(rng).astype(np.float64))[None]
    args = (bitmap, torch.from_numpy(toks)[None], torch.from_numpy(runs)[None],
            torch.from_numpy(segs)[None])
    vf = torch.from_numpy(mm.view_features([VIEW])).double()
    with torch.no_grad():
        fast = m.hidden(*args, prefix_lm=True, view=vf)
        mask = mm.prefix_lm_mask(m.cfg.n_prefix, len(toks))
        slow = m.hidden(*args, mask=mask, view=vf)
        # and the mask itself: prefix rows see the prefix only, token rows are causal
        p = m.cfg.n_prefix
        assert mask[:p, :p].all() and not mask[:p, p:].any()
        assert mask[p:, :p].all() and torch.equal(mask[p:, p:], torch.ones(len(toks), len(toks),
                                                                             dtype=torch.bool).tril())
    assert (fast - slow).abs().max().item() < 1e-10


@pytest.mark.parametrize("spec", [False, True])
def test_grammar_face_limit_stops_after_the_first_triangle(spec):
    m = small_addition(5)
    bitmap = torch.zeros(2, 128, 128)
    seq = m.generate(bitmap, max_new_tokens=100, face_limit=1, use_speculator=spec,
                     temperature=1.0, seed=3, view=VIEW)
    assert len(seq) == 10 and seq[-1] == mm.EOS
    check_grammar(seq, 100)


def small_deletion(seed=4, **over):
    cfg = mm.MeshPadConfig.default("deletion", **SMALL, **over)
    m = mm.DeletionModel(cfg)
    fixture_init(m, seed)
    return m.eval()


def addition_inputs(seed):
    rng = np.random.default_rng(seed)
    kept = runs_to_tokens(random_runs(rng, 2))
    target = runs_to_tokens(random_runs(rng, 2))
    toks, runs, segs = mm.addition_layout(kept, target)
    bitmap = torch.from_numpy(random_sketch_bits(rng).astype(np.float32))
    return bitmap, [torch.from_numpy(a)[None] for a in (toks, runs, segs)]


def test_camera_conditioned_models_depend_on_the_view():
    m = small_addition(2)
    bitmap, (t, r, g) = addition_inputs(11)
    views = [VIEW, (45.0, 30.0), (-45.0, 10.0)]
    with torch.no_grad():
        out = [m(bitmap[None], t, r, g, view=torch.from_numpy(mm.view_features([v])))["logits"]
               for v in views]
        again = m(bitmap[None], t, r, g, view=torch.from_numpy(mm.view_features([VIEW])))
    assert torch.equal(again["logits"], out[0])
    for o in out[1:]:
        assert (o - out[0]).abs().max().item() > 1e-2
    with pytest.raises(ValueError, match="view"):
        m(bitmap[None], t, r, g)
    # generation: the view reaches the prefill
    kw = dict(kept=[10, 11, 12] * 3, max_new_tokens=30, temperature=1.0, seed=1)
    gens = {tuple(m.generate(bitmap, view=v, **kw)) for v in views}
    assert len(gens) > 1

    d = small_deletion(3)
    rng = np.random.default_rng(12)
    s = runs_to_tokens(random_runs(rng, 2))
    counts = random_window_counts(rng, s)
    a = d.vertex_logits(bitmap, s.tolist(), view=VIEW, counts=counts)
    b = d.vertex_logits(bitmap, s.tolist(), view=(45.0, 30.0), counts=counts)
    c = d.vertex_logits(bitmap, s.tolist(), view=VIEW, counts=np.zeros_like(counts))
    assert (a - b).abs().max().item() > 1e-2 and (a - c).abs().max().item() > 1e-2
    with pytest.raises(ValueError, match="view"):
        d.vertex_logits(bitmap, s.tolist(), counts=counts)
    with pytest.raises(ValueError, match="vertex features"):
        d.vertex_logits(bitmap, s.tolist(), view=VIEW)


def copy_into_v2(old, new):
    """``old``'s tensors into ``new`` by name; the new input projections zeroed."""
    src = old.state_dict()
    with torch.no_grad():
        for k, p in new.state_dict().items():
            if k in src:
                p.copy_(src[k])
            else:
                assert k.startswith(("sketch.view.", "embed.vertex.")), k
                p.zero_()


def test_zero_view_and_vertex_weights_are_a_no_op():
    """A v2 model whose new projections are zero computes exactly what the model without them
    does, for every view and every vertex feature: what a warm start relies on."""
    old = small_addition(6, view_features=0)
    new = small_addition(7)
    copy_into_v2(old, new)
    bitmap, (t, r, g) = addition_inputs(13)
    with torch.no_grad():
        want = old(bitmap[None], t, r, g)["logits"]
        for v in (VIEW, (80.0, 55.0)):
            got = new(bitmap[None], t, r, g, view=torch.from_numpy(mm.view_features([v])))
            assert torch.equal(got["logits"], want)
    kw = dict(kept=[10, 11, 12] * 3, max_new_tokens=30, use_speculator=True)
    assert new.generate(bitmap, view=(10.0, 5.0), **kw) == old.generate(bitmap, **kw)

    old_d = small_deletion(8, view_features=0, vertex_features=0)
    new_d = small_deletion(9)
    copy_into_v2(old_d, new_d)
    rng = np.random.default_rng(14)
    s = runs_to_tokens(random_runs(rng, 3))
    want = old_d.vertex_logits(bitmap, s.tolist())
    got = new_d.vertex_logits(bitmap, s.tolist(), view=(-20.0, 40.0),
                              counts=random_window_counts(rng, s))
    assert torch.equal(got, want)

"""An independent numpy reading of MODEL_SPEC.md, checked against the committed fixtures.

Written from the spec text only (loops and plain matrices, no code shared with
``meshpad_model.py``), so the fixtures the engine is held to are also held to the spec.
"""

import json
import math

import numpy as np
import pytest
from safetensors.numpy import load_file

from make_fixtures import DEFAULT_OUT


def ln(x, w, b, eps):
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    return (x - mu) / np.sqrt(var + eps) * w + b


def gelu(x):
    return 0.5 * x * (1 + np.tanh(math.sqrt(2 / math.pi) * (x + 0.044715 * x**3)))


def lin(w, x, b=None):
    y = x @ w.T
    return y if b is None else y + b


def block(W, p, x, allowed, cfg):
    eps, hn = cfg["ln_eps"], cfg["n_heads"]
    a = ln(x, W[f"{p}.ln1.weight"], W[f"{p}.ln1.bias"], eps)
    q, k, v = (lin(W[f"{p}.attn.{m}.weight"], a, W[f"{p}.attn.{m}.bias"]) for m in "qkv")
    dh = x.shape[1] // hn
    heads = []
    for h in range(hn):
        sl = slice(h * dh, (h + 1) * dh)
        s = q[:, sl] @ k[:, sl].T / math.sqrt(dh)
        s = np.where(allowed, s, -np.inf)
        s = np.exp(s - s.max(1, keepdims=True))
        heads.append((s / s.sum(1, keepdims=True)) @ v[:, sl])
    x = x + lin(W[f"{p}.attn.o.weight"], np.concatenate(heads, 1), W[f"{p}.attn.o.bias"])
    m = ln(x, W[f"{p}.ln2.weight"], W[f"{p}.ln2.bias"], eps)
    m = lin(W[f"{p}.mlp.fc2.weight"], gelu(lin(W[f"{p}.mlp.fc1.weight"], m,
                                                W[f"{p}.mlp.fc1.bias"])), W[f"{p}.mlp.fc2.bias"])
    return x + m


def run_ids(segment):
    """Spec section 1, by its words: runs restart at `&` and at the segment start."""
    out, coords = [], 0
    for t in segment:
        if t == 131:
            out.append(3)
            coords = 0
        else:
            vertex, c = divmod(coords, 3)
            out.append((4 if vertex < 3 else 7) + c)
            coords += 1
    return out


def view_features(azimuth_deg, elevation_deg):
    """Spec section 2.4: the 8 camera features, computed in f64 and rounded to f32."""
    a = float(azimuth_deg) * (math.pi / 180.0)
    e = float(elevation_deg) * (math.pi / 180.0)
    f = [math.sin(a), math.cos(a), math.sin(e), math.cos(e),
         math.sin(2 * a), math.cos(2 * a), math.sin(2 * e), math.cos(2 * e)]
    return np.array(f, np.float32).astype(np.float64)


# Spec section 2.3: window radii 1, 3, 6 -> divisors 2r+1 per (keep, edit) pair.
COUNT_DIVISORS = np.array([3, 3, 7, 7, 13, 13, 31, 31, 1], np.float32)


def vertex_features(counts):
    """``[len(S), 9]`` vertex features -> ``value / divisor`` (f32 division, spec 2.3)."""
    return (np.asarray(counts).astype(np.float32) / COUNT_DIVISORS).astype(np.float64)


def sketch_prefix(W, cfg, bitmap, view=None):
    """``view``: the (azimuth, elevation) of a camera-conditioned model (``view_features`` 8);
    ``W_view vf + b`` is added to every prefix row before the sketch layers."""
    p, s = cfg["patch_size"], cfg["image_size"]
    rows = []
    for pr in range(s // p):
        for pc in range(s // p):
            rows.append(bitmap[:, pr * p:(pr + 1) * p, pc * p:(pc + 1) * p].reshape(-1))
    e = lin(W["sketch.patch.weight"], np.stack(rows), W["sketch.patch.bias"]) + W["sketch.pos"]
    if cfg["view_features"]:
        assert cfg["view_features"] == 8 and view is not None
        vf = view_features(*view)
        e = e + (W["sketch.view.weight"] @ vf + W["sketch.view.bias"])[None, :]
    else:
        assert "sketch.view.weight" not in W
    full = np.ones((len(rows), len(rows)), bool)
    for i in range(cfg["sketch_layers"]):
        e = block(W, f"sketch.layers.{i}", e, full, cfg)
    return ln(e, W["sketch.ln_f.weight"], W["sketch.ln_f.bias"], cfg["ln_eps"])


def decoder(W, cfg, prefix, toks, runs, segs, allowed, feats=None):
    """``feats [T, 6]``: deletion vertex features per token position (zeros on bos/eos/&)."""
    emb = (W["embed.token"][toks] + W["embed.run"][runs] + W["embed.segment"][segs]
           + W["embed.pos"][np.arange(len(toks))])
    if cfg.get("vertex_features", 0):
        assert feats is not None and feats.shape == (len(toks), cfg["vertex_features"])
        emb = emb + feats @ W["embed.vertex.weight"].T
    else:
        assert feats is None and "embed.vertex.weight" not in W
    x = np.concatenate([prefix, emb])
    for i in range(cfg["layers"]):
        x = block(W, f"layers.{i}", x, allowed, cfg)
    h = ln(x, W["ln_f.weight"], W["ln_f.bias"], cfg["ln_eps"])
    return h[len(prefix):]


def load(sub):
    d = DEFAULT_OUT / sub
    cfg = json.loads((d / "config.json").read_text())
    W = {k: v.astype(np.float64) for k, v in load_file(str(d / "model.safetensors")).items()}
    return cfg, W, load_file(str(d / "fixture.safetensors"))


def test_addition_fixture_matches_the_spec():
    cfg, W, fx = load("addition")
    kept, gen = fx["kept"].tolist(), fx["gen"].tolist()
    assert gen[0] == 0 and gen[-1] == 1 and len(kept) > 0
    toks = kept + gen
    runs = run_ids(kept) + [0] + run_ids(gen[1:-1]) + [1]
    segs = [0] * len(kept) + [1] * len(gen)
    assert cfg["view_features"] == 8 and cfg["vertex_features"] == 0
    view = fx["view"].astype(np.float64)
    assert view.shape == (2,)
    bitmap = fx["sketch"].astype(np.float64)
    prefix = sketch_prefix(W, cfg, bitmap, view)
    P, T = len(prefix), len(toks)
    allowed = np.zeros((P + T, P + T), bool)
    allowed[:, :P] = True
    for i in range(T):
        allowed[P + i, P:P + i + 1] = True
    h = decoder(W, cfg, prefix, np.array(toks), np.array(runs), np.array(segs), allowed)
    logits = h @ W["head.weight"].T
    assert np.abs(logits - fx["logits"]).max() < 1e-5
    # the camera term is exercised: without it (or with another view) the logits are far off
    for other in (None, view + [90.0, 0.0]):
        W0 = W if other is not None else {**W, "sketch.view.weight": 0 * W["sketch.view.weight"],
                                          "sketch.view.bias": 0 * W["sketch.view.bias"]}
        p0 = sketch_prefix(W0, cfg, bitmap, view if other is None else other)
        h0 = decoder(W, cfg, p0, np.array(toks), np.array(runs), np.array(segs), allowed)
        assert np.abs(h0 @ W["head.weight"].T - fx["logits"]).max() > 1e-2

    alpha = cfg["speculator"]["emb_scale"]
    eps = cfg["ln_eps"]

    def rms(u, j):
        return u / np.sqrt((u**2).mean(-1, keepdims=True) + eps) * W[f"spec.ln.{j}.weight"] + \
            W[f"spec.ln.{j}.bias"]

    pos = fx["spec_pos"].tolist()
    assert pos, "the fixture has speculator positions"
    for n, t in enumerate(pos):
        assert segs[t] == 1 and runs[t + 1] in (4, 7)  # next token is an x coordinate
        x, y = fx["spec_x"][n], fx["spec_y"][n]
        assert x == toks[t + 1] and y == toks[t + 2]
        s1 = gelu(rms(W["spec.proj.0.weight"] @ h[t] + alpha * W["spec.emb.0.weight"][x], 0))
        s2 = gelu(rms(W["spec.proj.1.weight"] @ s1 + alpha * W["spec.emb.1.weight"][y], 1))
        assert np.abs(W["spec.head.0.weight"] @ s1 - fx["spec_logits_y"][n]).max() < 1e-5
        assert np.abs(W["spec.head.1.weight"] @ s2 - fx["spec_logits_z"][n]).max() < 1e-5
    # every position whose next token is an x of the generated segment is listed
    want = [t for t in range(len(toks) - 3) if segs[t] == 1 and runs[t + 1] in (4, 7)]
    assert pos == want


def test_deletion_fixture_matches_the_spec():
    cfg, W, fx = load("deletion")
    toks = fx["tokens"].tolist()
    assert toks[0] == 0 and toks[-1] == 1
    runs = [0] + run_ids(toks[1:-1]) + [1]
    assert cfg["view_features"] == 8 and cfg["vertex_features"] == 9
    view = fx["view"].astype(np.float64)
    counts = fx["counts"]
    body = np.array(toks[1:-1])
    # the fixture's counts are valid vertex features (section 2.3): one row per token of S,
    # each within its range, zero on `&`, the same for the three tokens of a vertex
    assert counts.shape == (len(body), 9)
    assert (counts.astype(np.int64) <= COUNT_DIVISORS.astype(np.int64)).all()
    assert (counts[body == 131] == 0).all()
    coord = np.flatnonzero(body != 131).reshape(-1, 3)
    assert all((counts[o] == counts[o[0]]).all() for o in coord)
    assert counts.max() > 0
    # x_t += W_vertex f_t, f = counts / divisors on the tokens of S, zeros on bos and eos
    f = np.zeros((len(toks), 9))
    f[1:-1] = vertex_features(counts)
    bitmap = fx["sketch"].astype(np.float64)
    n = len(toks) + (cfg["image_size"] // cfg["patch_size"]) ** 2
    occ = [t for t in range(len(toks)) if runs[t] in (4, 7)]

    def logits(view, f):
        prefix = sketch_prefix(W, cfg, bitmap, view)
        h = decoder(W, cfg, prefix, np.array(toks), np.array(runs), np.zeros(len(toks), int),
                    np.ones((n, n), bool), f)
        feats = np.stack([np.concatenate([h[t], h[t + 1], h[t + 2]]) for t in occ])
        return lin(W["del_head.fc2.weight"], gelu(lin(W["del_head.fc1.weight"], feats,
                                                       W["del_head.fc1.bias"])),
                   W["del_head.fc2.bias"])[:, 0]

    logit = logits(view, f)
    assert logit.shape == fx["vertex_logits"].shape
    assert np.abs(logit - fx["vertex_logits"]).max() < 1e-5
    # both new terms are exercised: another view, or no vertex features, is far off
    assert np.abs(logits(view + [90.0, 0.0], f) - fx["vertex_logits"]).max() > 1e-2
    assert np.abs(logits(view, 0 * f) - fx["vertex_logits"]).max() > 1e-2


@pytest.mark.parametrize("sub", ["addition", "deletion"])
def test_fixture_models_are_f32_and_name_complete(sub):
    cfg, W, _ = load(sub)
    raw = load_file(str(DEFAULT_OUT / sub / "model.safetensors"))
    assert {v.dtype for v in raw.values()} == {np.dtype("float32")}
    assert cfg["model_type"] == sub and cfg["schema_version"] == 2
    assert cfg["view_features"] == 8 and "sketch.view.weight" in raw
    assert cfg["vertex_features"] == (9 if sub == "deletion" else 0)
    assert ("embed.vertex.weight" in raw) == (sub == "deletion")
    fx = load_file(str(DEFAULT_OUT / sub / "fixture.safetensors"))
    assert fx["view"].dtype == np.float32 and fx["view"].shape == (2,)
    if sub == "deletion":
        assert fx["counts"].dtype == np.uint8

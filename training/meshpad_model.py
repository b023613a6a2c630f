"""MeshPad reference networks in PyTorch (schema version 2, sequence layout ``amt-v1``).

This file is the executable form of ``engine/MODEL_SPEC.md``: the training code trains these
modules, ``export.py`` dumps their ``state_dict`` unchanged (module and parameter names are chosen so
that the state-dict keys *are* the spec's tensor names), and ``make_fixtures.py`` uses them as the
oracle that the Rust engine's parity test is held to.

Contents, in reading order:

* token constants and the numpy helpers that build the two sequence layouts (run ids, segment
  ids, speculator positions, vertex occurrences);
* :class:`MeshPadConfig`, mirroring ``config.json``;
* the building blocks (:class:`Attention`, :class:`Mlp`, :class:`Block`, :class:`SketchEncoder`,
  :class:`Embeddings`, :class:`Speculator`, :class:`DeletionHead`);
* :class:`AdditionModel` (training forward, KV-cache prefill/step, :meth:`AdditionModel.generate`)
  and :class:`DeletionModel` (per-occurrence logits);
* loading and saving a model directory (``config.json`` + ``model.safetensors``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

# ---------------------------------------------------------------------------------------------
# Tokens (spec section 1)
# ---------------------------------------------------------------------------------------------

BOS = 0
EOS = 1
PAD = 2
COORD_OFFSET = 3
SPLIT = 131

RUN_BOS = 0
RUN_EOS = 1
RUN_PAD = 2
RUN_SPLIT = 3
# Position-in-run ids of an x coordinate (first three vertices of a run / later vertices).
RUN_X_IDS = (4, 7)

SCHEMA_VERSION = 2
SEQUENCE_LAYOUT = "amt-v1"

# Camera conditioning (spec section 2.4): a sketch always travels with its view.
VIEW_FEATURES = 8
# Deletion vertex features (spec section 2.3): per channel (keep, edit) and window radius, the
# count of stroke pixels in the (2r+1)^2 window around the vertex's projection, clipped to 2r+1;
# per channel the Chebyshev distance to the nearest stroke pixel, clipped to 31; and whether the
# mesh's own render hides the vertex. A model with 6 reads the first six (window counts only).
VERTEX_FEATURE_RADII = (1, 3, 6)
STROKE_DISTANCE_MAX = 31
VERTEX_FEATURE_DIVISORS = tuple(
    [2 * r + 1 for r in VERTEX_FEATURE_RADII for _ in range(2)]
    + [STROKE_DISTANCE_MAX, STROKE_DISTANCE_MAX, 1])
VERTEX_FEATURES = len(VERTEX_FEATURE_DIVISORS)
VERTEX_FEATURE_WIDTHS = (6, VERTEX_FEATURES)


def view_features(views) -> np.ndarray:
    """``[N, 2]`` (azimuth, elevation in degrees) -> ``[N, 8]`` float32
    ``sin a, cos a, sin e, cos e, sin 2a, cos 2a, sin 2e, cos 2e`` (computed in f64)."""
    v = np.radians(np.asarray(views, dtype=np.float64).reshape(-1, 2))
    a, e = v[:, 0], v[:, 1]
    cols = [np.sin(a), np.cos(a), np.sin(e), np.cos(e),
            np.sin(2 * a), np.cos(2 * a), np.sin(2 * e), np.cos(2 * e)]
    return np.stack(cols, 1).astype(np.float32)


def vertex_feature_values(counts, width: int | None = None) -> np.ndarray:
    """``[*, F]`` u8 vertex features (order keep r1, edit r1, keep r3, edit r3, keep r6, edit r6,
    keep distance, edit distance, hidden; F = 9, or 6 in shard format v2) -> float32
    ``value / VERTEX_FEATURE_DIVISORS`` in [0, 1], the first ``width`` columns (all by default).
    """
    c = np.asarray(counts)
    width = c.shape[-1] if width is None else width
    if width > c.shape[-1]:
        raise ValueError(f"{c.shape[-1]} vertex features given, {width} wanted")
    div = np.asarray(VERTEX_FEATURE_DIVISORS[:width], np.float32)
    return c[..., :width].astype(np.float32) / div


def is_coord(tok: int) -> bool:
    """True for a coordinate token (ids 3..=130)."""
    return COORD_OFFSET <= tok < SPLIT


def run_ids(segment: np.ndarray) -> np.ndarray:
    """Position-in-run ids of a segment made of coordinate and ``&`` tokens (no bos/eos).

    Runs restart at every ``&`` and at the start of the segment; x, y, z of the first three
    vertices of a run get 4, 5, 6, later vertices 7, 8, 9, and ``&`` gets 3. Vectorised because the
    training loader calls it for every sample.
    """
    seg = np.asarray(segment, dtype=np.int64)
    if seg.size == 0:
        return np.zeros(0, dtype=np.int64)
    is_split = seg == SPLIT
    is_c = ~is_split
    # coordinates strictly before position i, and the same count at the last `&` at or before i
    before = np.cumsum(is_c) - is_c
    run_start = np.maximum.accumulate(np.where(is_split, before, 0))
    k = before - run_start
    ids = np.where(k // 3 < 3, 4 + k % 3, 7 + k % 3)
    ids[is_split] = RUN_SPLIT
    return ids.astype(np.int64)


class RunTracker:
    """Incremental position-in-run ids for a generated segment (used while decoding)."""

    def __init__(self) -> None:
        self.coords_in_run = 0

    def push(self, tok: int) -> int:
        """Returns the run id of ``tok`` and advances the state."""
        if tok == BOS:
            self.coords_in_run = 0
            return RUN_BOS
        if tok == EOS:
            return RUN_EOS
        if tok == PAD:
            return RUN_PAD
        if tok == SPLIT:
            self.coords_in_run = 0
            return RUN_SPLIT
        k = self.coords_in_run
        self.coords_in_run += 1
        return 4 + k % 3 if k // 3 < 3 else 7 + k % 3


def addition_layout(kept: Sequence[int], target: Sequence[int], with_eos: bool = True):
    """Token, run and segment ids of ``[S_k] [bos] [S_r] [eos]`` (spec section 2).

    Returns three int64 arrays of equal length; the sketch prefix is not included.
    """
    kept = np.asarray(kept, dtype=np.int64)
    target = np.asarray(target, dtype=np.int64)
    tail = [EOS] if with_eos else []
    tail_run = [RUN_EOS] if with_eos else []
    tokens = np.concatenate([kept, [BOS], target, tail]).astype(np.int64)
    runs = np.concatenate([run_ids(kept), [RUN_BOS], run_ids(target), tail_run]).astype(np.int64)
    segs = np.concatenate(
        [np.zeros(len(kept), np.int64), np.ones(len(target) + 1 + len(tail), np.int64)]
    )
    return tokens, runs, segs


def deletion_layout(tokens: Sequence[int]):
    """Token and run ids of ``[bos] [S] [eos]`` (all segment 0)."""
    s = np.asarray(tokens, dtype=np.int64)
    toks = np.concatenate([[BOS], s, [EOS]]).astype(np.int64)
    runs = np.concatenate([[RUN_BOS], run_ids(s), [RUN_EOS]]).astype(np.int64)
    return toks, runs


def speculator_positions(runs: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Token positions ``t`` of the generated segment whose next token is an x coordinate.

    ``t`` is the position whose hidden state feeds the speculator; ``t+1`` (x) and ``t+2`` (y)
    are its teacher-forced inputs and ``t+2``, ``t+3`` its targets, so ``t+3`` must exist.
    """
    runs = np.asarray(runs)
    segs = np.asarray(segs)
    n = len(runs)
    if n < 4:
        return np.zeros(0, dtype=np.int64)
    t = np.arange(n - 3)
    nxt = runs[1 : n - 2]
    ok = ((nxt == RUN_X_IDS[0]) | (nxt == RUN_X_IDS[1])) & (segs[t] == 1) & (segs[t + 1] == 1)
    return t[ok].astype(np.int64)


def vertex_occurrences(runs: np.ndarray) -> np.ndarray:
    """Token positions of the x coordinate of every vertex occurrence, in sequence order.

    Only complete vertices count (x, y, z all present), so a truncated sequence cannot index
    past its end.
    """
    runs = np.asarray(runs)
    n = len(runs)
    if n < 3:
        return np.zeros(0, dtype=np.int64)
    x = runs[: n - 2]
    ok = ((x == RUN_X_IDS[0]) | (x == RUN_X_IDS[1])) & (runs[2:] == x + 2)
    return np.nonzero(ok)[0].astype(np.int64)


# ---------------------------------------------------------------------------------------------
# Configuration (spec section 5)
# ---------------------------------------------------------------------------------------------


def default_emb_scale(d_model: int, n_predict: int) -> float:
    """The MLP speculator's embedding scale ``sqrt((1 - sw^2) d / 2) / sw``."""
    sw = 0.5 ** (0.5 / n_predict)
    return math.sqrt((1.0 - sw * sw) * d_model / 2.0) / sw


@dataclass
class SpeculatorConfig:
    """``config.json``'s ``speculator`` object."""

    n_predict: int = 2
    emb_scale: float = 7.28


@dataclass
class MeshPadConfig:
    """Mirror of a model directory's ``config.json`` (field names and defaults as in the spec)."""

    schema_version: int = SCHEMA_VERSION
    model_type: str = "addition"
    sequence_layout: str = SEQUENCE_LAYOUT
    vocab_size: int = 132
    quant_bins: int = 128
    run_vocab: int = 10
    segment_vocab: int = 2
    image_size: int = 128
    patch_size: int = 16
    sketch_channels: int = 2
    d_model: int = 256
    n_heads: int = 8
    d_ff: int = 1024
    sketch_layers: int = 2
    layers: int = 4
    max_seq_len: int = 2048
    ln_eps: float = 1e-5
    view_features: int = VIEW_FEATURES
    vertex_features: int = 0
    speculator: Optional[SpeculatorConfig] = field(default=None)
    delete_threshold: Optional[float] = None

    @staticmethod
    def default(model_type: str, **overrides) -> "MeshPadConfig":
        """The spec's default configuration for ``model_type`` with optional field overrides."""
        cfg = MeshPadConfig(model_type=model_type, **overrides)
        if model_type == "addition" and cfg.speculator is None:
            cfg.speculator = SpeculatorConfig(
                n_predict=2, emb_scale=round(default_emb_scale(cfg.d_model, 2), 4)
            )
        if model_type == "deletion" and cfg.delete_threshold is None:
            cfg.delete_threshold = 0.5
        if model_type == "deletion" and "vertex_features" not in overrides:
            cfg.vertex_features = VERTEX_FEATURES
        cfg.validate()
        return cfg

    @property
    def n_prefix(self) -> int:
        """Sketch prefix length ``P = (image_size / patch_size)^2``."""
        return (self.image_size // self.patch_size) ** 2

    @property
    def head_dim(self) -> int:
        return self.d_model // self.n_heads

    def validate(self) -> None:
        """Raises ``ValueError`` naming the first field that breaks the spec's constraints."""
        if self.schema_version != SCHEMA_VERSION:
            raise ValueError(f"schema_version {self.schema_version} != {SCHEMA_VERSION}")
        if self.sequence_layout != SEQUENCE_LAYOUT:
            raise ValueError(f"sequence_layout {self.sequence_layout!r} != {SEQUENCE_LAYOUT!r}")
        if self.model_type not in ("addition", "deletion"):
            raise ValueError(f"model_type {self.model_type!r}")
        if self.vocab_size != 132 or self.run_vocab != 10 or self.segment_vocab != 2:
            raise ValueError("vocab_size/run_vocab/segment_vocab must be 132/10/2 for amt-v1")
        if self.d_model % self.n_heads:
            raise ValueError("d_model must be a multiple of n_heads")
        if self.image_size % self.patch_size:
            raise ValueError("image_size must be a multiple of patch_size")
        if self.model_type == "addition" and self.speculator is None:
            raise ValueError("addition models need a speculator object")
        if self.view_features not in (0, VIEW_FEATURES):
            raise ValueError(f"view_features must be 0 or {VIEW_FEATURES}")
        if self.vertex_features not in (0,) + VERTEX_FEATURE_WIDTHS:
            raise ValueError(f"vertex_features must be 0 or one of {VERTEX_FEATURE_WIDTHS}")
        if self.model_type == "addition" and self.vertex_features:
            raise ValueError("vertex_features is a deletion-model input")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if self.model_type == "addition":
            d.pop("delete_threshold")
        else:
            d.pop("speculator")
        return d

    @staticmethod
    def from_dict(d: dict) -> "MeshPadConfig":
        d = dict(d)
        spec = d.pop("speculator", None)
        known = {f.name for f in dataclasses.fields(MeshPadConfig)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown config fields {sorted(unknown)}")
        cfg = MeshPadConfig(**d, speculator=SpeculatorConfig(**spec) if spec else None)
        cfg.validate()
        return cfg

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @staticmethod
    def load(path: Path) -> "MeshPadConfig":
        return MeshPadConfig.from_dict(json.loads(Path(path).read_text()))


# ---------------------------------------------------------------------------------------------
# Building blocks (spec section 3)
# ---------------------------------------------------------------------------------------------


def gelu(x: torch.Tensor) -> torch.Tensor:
    """GELU, tanh approximation (the spec's formula)."""
    return F.gelu(x, approximate="tanh")


class KVCache:
    """Pre-allocated per-layer keys and values ``[B, H, max_len, dh]`` and the filled length."""

    def __init__(self, cfg: MeshPadConfig, batch: int, max_len: int, dtype, device) -> None:
        shape = (batch, cfg.n_heads, max_len, cfg.head_dim)
        self.k = [torch.zeros(shape, dtype=dtype, device=device) for _ in range(cfg.layers)]
        self.v = [torch.zeros(shape, dtype=dtype, device=device) for _ in range(cfg.layers)]
        self.length = 0
        self.max_len = max_len


class Attention(nn.Module):
    """Multi-head attention with separate q/k/v/o projections (names as in the spec)."""

    def __init__(self, d: int, n_heads: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.o = nn.Linear(d, d)

    def forward(self, x, mask=None, cache: Optional[tuple] = None, start: int = 0,
                prefix_lm: int = 0):
        """``mask``: boolean, True = may attend. ``prefix_lm = P > 0`` (with ``start == 0`` and no
        mask) selects the addition layout's prefix-LM attention without materialising a mask."""
        b, t, d = x.shape
        h = self.n_heads
        if torch.is_grad_enabled():
            # Training: one GEMM for q, k and v. The weights stay separate tensors (spec names)
            # and are concatenated here, which autograd handles; it saves passes over x.
            w = torch.cat([self.q.weight, self.k.weight, self.v.weight], 0)
            bias = torch.cat([self.q.bias, self.k.bias, self.v.bias], 0)
            qkv = F.linear(x, w, bias).view(b, t, 3, h, d // h).permute(2, 0, 3, 1, 4)
            q, k, v = qkv.unbind(0)  # backward is one stack, not three zero-fill + add
        else:
            # Inference: no per-call weight copy (decode steps are bound by reading weights).
            q = self.q(x).view(b, t, h, d // h).transpose(1, 2)
            k = self.k(x).view(b, t, h, d // h).transpose(1, 2)
            v = self.v(x).view(b, t, h, d // h).transpose(1, 2)
        if cache is not None:
            kc, vc = cache
            kc[:, :, start : start + t] = k
            vc[:, :, start : start + t] = v
            k = kc[:, :, : start + t]
            v = vc[:, :, : start + t]
        if prefix_lm and mask is None and start == 0:
            # Causal attention is the prefix-LM mask everywhere except inside the P x P prefix
            # block, where the prefix attends bidirectionally: recompute those P rows. A causal
            # kernel skips the masked half (an explicit mask is ~1.7x slower at 2k tokens).
            o = F.scaled_dot_product_attention(q, k, v, is_causal=True)
            p = prefix_lm
            op = F.scaled_dot_product_attention(q[:, :, :p], k[:, :, :p], v[:, :, :p])
            o = torch.cat([op, o[:, :, p:]], 2)
        else:
            o = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        return self.o(o.transpose(1, 2).reshape(b, t, d))


class Mlp(nn.Module):
    def __init__(self, d: int, d_ff: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(d, d_ff)
        self.fc2 = nn.Linear(d_ff, d)

    def forward(self, x):
        return self.fc2(gelu(self.fc1(x)))


class Block(nn.Module):
    """Pre-LN transformer block: ``x += attn(ln1(x)); x += mlp(ln2(x))``."""

    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(cfg.d_model, eps=cfg.ln_eps)
        self.attn = Attention(cfg.d_model, cfg.n_heads)
        self.ln2 = nn.LayerNorm(cfg.d_model, eps=cfg.ln_eps)
        self.mlp = Mlp(cfg.d_model, cfg.d_ff)

    def forward(self, x, mask=None, cache=None, start: int = 0, prefix_lm: int = 0):
        x = x + self.attn(self.ln1(x), mask, cache, start, prefix_lm)
        return x + self.mlp(self.ln2(x))


class SketchEncoder(nn.Module):
    """ViT-style encoder of the ``[2, S, S]`` keep/edit bitmap into ``P`` prefix embeddings."""

    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__()
        self.patch_size = cfg.patch_size
        self.patch = nn.Linear(cfg.sketch_channels * cfg.patch_size**2, cfg.d_model)
        self.pos = nn.Parameter(torch.zeros(cfg.n_prefix, cfg.d_model))
        self.view = nn.Linear(cfg.view_features, cfg.d_model) if cfg.view_features else None
        self.layers = nn.ModuleList(Block(cfg) for _ in range(cfg.sketch_layers))
        self.ln_f = nn.LayerNorm(cfg.d_model, eps=cfg.ln_eps)

    def patches(self, bitmap: torch.Tensor) -> torch.Tensor:
        """``[B, C, S, S]`` -> ``[B, P, C p p]``: row-major patches, each in (c, row, col) order."""
        b, c, s, _ = bitmap.shape
        p = self.patch_size
        n = s // p
        x = bitmap.reshape(b, c, n, p, n, p).permute(0, 2, 4, 1, 3, 5)
        return x.reshape(b, n * n, c * p * p)

    def forward(self, bitmap: torch.Tensor, view: Optional[torch.Tensor] = None) -> torch.Tensor:
        """``view [B, 8]``: :func:`view_features` of each sketch's camera (when configured)."""
        e = self.patch(self.patches(bitmap)) + self.pos
        if self.view is not None:
            if view is None:
                raise ValueError("this model is camera-conditioned: pass the view features")
            e = e + self.view(view.to(e.dtype))[:, None, :]
        for layer in self.layers:
            e = layer(e)
        return self.ln_f(e)


class Embeddings(nn.Module):
    """Token + position-in-run + segment + position embeddings (bare parameters, no ``.weight``)."""

    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.token = nn.Parameter(torch.zeros(cfg.vocab_size, d))
        self.run = nn.Parameter(torch.zeros(cfg.run_vocab, d))
        self.segment = nn.Parameter(torch.zeros(cfg.segment_vocab, d))
        self.pos = nn.Parameter(torch.zeros(cfg.max_seq_len, d))
        self.vertex = nn.Linear(cfg.vertex_features, d, bias=False) if cfg.vertex_features else None

    def forward(self, tokens, runs, segs, pos, feats=None):
        """``feats [B, T, F]``: vertex features per token (deletion models with
        ``vertex_features``; zeros on tokens that are not a vertex coordinate)."""
        x = (
            F.embedding(tokens, self.token)
            + F.embedding(runs, self.run)
            + F.embedding(segs, self.segment)
            + F.embedding(pos, self.pos)
        )
        if self.vertex is not None:
            if feats is None:
                raise ValueError("this model takes vertex features: pass them")
            x = x + self.vertex(feats.to(x.dtype))
        return x


class RmsLn(nn.Module):
    """``u / sqrt(mean(u^2) + eps) * weight + bias`` (the speculator's norm)."""

    def __init__(self, d: int, eps: float) -> None:
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(d))
        self.bias = nn.Parameter(torch.zeros(d))

    def forward(self, u):
        # half-precision inputs (bf16 autocast) are normalised in f32; f32/f64 stay as they are
        dt = torch.float32 if u.dtype in (torch.bfloat16, torch.float16) else u.dtype
        uf = u.to(dt)
        uf = uf * torch.rsqrt(uf.pow(2).mean(-1, keepdim=True) + self.eps)
        return (uf * self.weight.to(dt) + self.bias.to(dt)).to(u.dtype)


class Speculator(nn.Module):
    """Vertex-aligned MLP speculator: from ``h_t`` and x predicts y, then from that and y predicts z."""

    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__()
        if cfg.speculator is None:
            raise ValueError("the speculator needs config.speculator")
        n, d, v = cfg.speculator.n_predict, cfg.d_model, cfg.vocab_size
        self.alpha = cfg.speculator.emb_scale
        self.proj = nn.ModuleList(nn.Linear(d, d, bias=False) for _ in range(n))
        self.head = nn.ModuleList(nn.Linear(d, v, bias=False) for _ in range(n))
        self.emb = nn.ModuleList(nn.Embedding(v, d) for _ in range(n))
        self.ln = nn.ModuleList(RmsLn(d, cfg.ln_eps) for _ in range(n))

    def step(self, j: int, state, tok):
        """One speculator head: returns ``(new_state, logits)``."""
        s = gelu(self.ln[j](self.proj[j](state) + self.alpha * self.emb[j](tok)))
        return s, self.head[j](s)

    def forward(self, s0, toks: Sequence[torch.Tensor]):
        """Teacher-forced logits of all heads; ``toks[j]`` is head ``j``'s input token."""
        out = []
        s = s0
        for j, tok in enumerate(toks):
            s, logits = self.step(j, s, tok)
            out.append(logits)
        return out


class DeletionHead(nn.Module):
    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__()
        self.fc1 = nn.Linear(3 * cfg.d_model, cfg.d_model)
        self.fc2 = nn.Linear(cfg.d_model, 1)

    def forward(self, feats):
        return self.fc2(gelu(self.fc1(feats))).squeeze(-1)


# ---------------------------------------------------------------------------------------------
# Networks
# ---------------------------------------------------------------------------------------------


def prefix_lm_mask(n_prefix: int, n_tokens: int, device=None) -> torch.Tensor:
    """Boolean ``[P+T, P+T]`` mask (True = may attend) of the addition layout.

    Every position sees the prefix; a token sees tokens at or before it; prefix rows see only
    the prefix. Right padding needs no extra mask: no real token precedes a pad.
    """
    n = n_prefix + n_tokens
    i = torch.arange(n, device=device)
    causal = i[None, :] <= i[:, None]
    return causal | (i[None, :] < n_prefix)


class _Backbone(nn.Module):
    """Sketch encoder, embeddings, decoder layers and final norm shared by both networks."""

    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        self.sketch = SketchEncoder(cfg)
        self.embed = Embeddings(cfg)
        self.layers = nn.ModuleList(Block(cfg) for _ in range(cfg.layers))
        self.ln_f = nn.LayerNorm(cfg.d_model, eps=cfg.ln_eps)

    def init_weights(self, seed: Optional[int] = None, std: float = 0.02) -> None:
        """GPT-2 style initialisation: N(0, std) weights, zero biases, unit norms, scaled residuals."""
        g = torch.Generator().manual_seed(seed) if seed is not None else None
        resid_std = std / math.sqrt(2 * max(1, self.cfg.layers + self.cfg.sketch_layers))
        with torch.no_grad():
            for name, p in self.named_parameters():
                leaf = name.rsplit(".", 1)[-1]
                if ".ln" in name or name.startswith("ln_f") or "ln_f." in name:
                    p.fill_(1.0 if leaf == "weight" else 0.0)
                elif leaf == "bias":
                    p.zero_()
                elif name.endswith("attn.o.weight") or name.endswith("mlp.fc2.weight"):
                    p.copy_(torch.randn(p.shape, generator=g) * resid_std)
                else:
                    p.copy_(torch.randn(p.shape, generator=g) * std)

    def hidden(self, bitmap, tokens, runs, segs, mask=None, prefix_lm: bool = False,
               view=None, feats=None):
        """``ln_f`` output at the token positions, ``[B, T, d]``.

        ``prefix_lm`` selects the addition layout's attention; otherwise ``mask`` (None = full).
        """
        b, t = tokens.shape
        pos = torch.arange(t, device=tokens.device).expand(b, t)
        x = torch.cat([self.sketch(bitmap, view), self.embed(tokens, runs, segs, pos, feats)], 1)
        p = self.cfg.n_prefix if prefix_lm else 0
        for layer in self.layers:
            x = layer(x, mask, prefix_lm=p)
        return self.ln_f(x[:, self.cfg.n_prefix :])


class AdditionModel(_Backbone):
    """Prefix-LM decoder that generates ``S_r`` given the sketch and ``S_k``; ``head`` + ``spec``."""

    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__(cfg)
        if cfg.model_type != "addition":
            raise ValueError("AdditionModel needs model_type 'addition'")
        self.head = nn.Linear(cfg.d_model, cfg.vocab_size, bias=False)
        self.spec = Speculator(cfg)

    # ---- training / full-layout forward -----------------------------------------------------

    def forward(self, bitmap, tokens, runs, segs, spec_b=None, spec_t=None, view=None):
        """Full-layout forward.

        ``bitmap [B, 2, S, S]``, ``tokens/runs/segs [B, T]`` (right-padded). Returns a dict with
        ``logits [B, T, V]`` (head, next token at every position) and, when ``spec_b``/``spec_t``
        (flat batch and token indices of speculator positions) are given, ``spec_y`` and
        ``spec_z`` ``[n, V]`` teacher-forced on ``tokens[t+1]`` (x) and ``tokens[t+2]`` (y).
        """
        h = self.hidden(bitmap, tokens, runs, segs, prefix_lm=True, view=view)
        out = {"h": h, "logits": self.head(h)}
        if spec_b is not None:
            s0 = h[spec_b, spec_t]
            ly, lz = self.spec(s0, [tokens[spec_b, spec_t + 1], tokens[spec_b, spec_t + 2]])
            out["spec_y"], out["spec_z"] = ly, lz
        return out

    # ---- incremental decoding -----------------------------------------------------------------

    def new_cache(self, max_tokens: Optional[int] = None, batch: int = 1) -> KVCache:
        p = next(self.parameters())
        n = self.cfg.n_prefix + (max_tokens or self.cfg.max_seq_len)
        return KVCache(self.cfg, batch, n, p.dtype, p.device)

    def prefill(self, bitmap, kept: Sequence[int], cache: KVCache, view=None) -> torch.Tensor:
        """Runs ``[prefix] [S_k] [bos]`` into an empty cache; returns ``h`` at bos, ``[B, d]``."""
        dev = cache.k[0].device
        toks, runs, segs = addition_layout(kept, [], with_eos=False)
        b = bitmap.shape[0]
        toks_t = torch.as_tensor(toks, device=dev).expand(b, -1)
        runs_t = torch.as_tensor(runs, device=dev).expand(b, -1)
        segs_t = torch.as_tensor(segs, device=dev).expand(b, -1)
        t = toks_t.shape[1]
        pos = torch.arange(t, device=dev).expand(b, t)
        x = torch.cat([self.sketch(bitmap, view), self.embed(toks_t, runs_t, segs_t, pos)], 1)
        for i, layer in enumerate(self.layers):
            x = layer(x, None, (cache.k[i], cache.v[i]), 0, self.cfg.n_prefix)
        cache.length = x.shape[1]
        return self.ln_f(x[:, -1])

    def step(self, cache: KVCache, tokens, runs, segs) -> torch.Tensor:
        """Feeds ``n`` new tokens ``[B, n]`` after the cache; returns ``h`` ``[B, n, d]``."""
        b, n = tokens.shape
        start = cache.length
        if start + n > cache.max_len:
            raise ValueError("KV cache full")
        pos0 = start - self.cfg.n_prefix
        pos = torch.arange(pos0, pos0 + n, device=tokens.device).expand(b, n)
        x = self.embed(tokens, runs, segs, pos)
        mask = None
        if n > 1:
            i = torch.arange(start + n, device=tokens.device)
            mask = i[None, :] <= (start + torch.arange(n, device=tokens.device))[:, None]
        for i, layer in enumerate(self.layers):
            x = layer(x, mask, (cache.k[i], cache.v[i]), start)
        cache.length = start + n
        return self.ln_f(x)

    @torch.inference_mode()
    def generate(
        self,
        bitmap: torch.Tensor,
        kept: Sequence[int] = (),
        max_new_tokens: Optional[int] = None,
        temperature: float = 0.0,
        top_k: int = 0,
        top_p: float = 1.0,
        use_speculator: bool = False,
        grammar: bool = True,
        face_limit: Optional[int] = None,
        seed: int = 0,
        view: Optional[Sequence[float]] = None,
    ) -> list:
        """Generates ``S_r`` (ending with eos when the model stops) for one ``[2, S, S]`` bitmap.

        ``temperature <= 0`` is greedy. With ``use_speculator`` one step feeds a whole vertex
        (spec section 4). ``grammar`` applies the spec's mask so the output decodes to triangles.
        ``view`` is the sketch's (azimuth, elevation) in degrees (camera-conditioned models).
        """
        gen = torch.Generator(device="cpu").manual_seed(seed)
        sampler = Sampler(temperature, top_k, top_p, gen)
        budget = self.cfg.max_seq_len - len(kept) - 1
        if max_new_tokens is not None:
            budget = min(budget, max_new_tokens)
        cache = self.new_cache(len(kept) + 1 + budget + 3)
        dev = cache.k[0].device
        gram = Grammar(budget, face_limit) if grammar else None
        tracker = RunTracker()
        tracker.push(BOS)
        vf = None if view is None else torch.from_numpy(view_features([view])).to(dev)
        h = self.prefill(bitmap[None].to(next(self.parameters()).dtype), kept, cache, vf)[0]
        out: list = []

        def feed(toks: list) -> torch.Tensor:
            runs = [tracker.push(t) for t in toks]
            tt = torch.tensor([toks], device=dev)
            rt = torch.tensor([runs], device=dev)
            st = torch.ones_like(tt)
            return self.step(cache, tt, rt, st)[0]

        while len(out) < budget:
            logits = self.head(h).float()
            if gram is not None:
                logits = gram.mask(logits, 0)
            tok = sampler(logits)
            if tok == EOS:
                out.append(tok)
                break
            if not use_speculator or not is_coord(tok) or len(out) + 3 > budget:
                out.append(tok)
                if gram is not None:
                    gram.push(tok)
                if len(out) >= budget:
                    break
                h = feed([tok])[-1]
                continue
            # speculator: y then z from the hidden state that produced x
            if gram is not None:
                gram.push(tok)
            x_t = torch.tensor([tok], device=dev)
            s, ly = self.spec.step(0, h[None], x_t)
            ly = ly[0].float()
            if gram is not None:
                ly = gram.mask(ly, 1)
            y = sampler(ly)
            if gram is not None:
                gram.push(y)
            s, lz = self.spec.step(1, s, torch.tensor([y], device=dev))
            lz = lz[0].float()
            if gram is not None:
                lz = gram.mask(lz, 2)
            z = sampler(lz)
            if gram is not None:
                gram.push(z)
            out.extend([tok, y, z])
            if len(out) >= budget:
                break
            h = feed([tok, y, z])[-1]
        return out


class DeletionModel(_Backbone):
    """Bidirectional encoder that scores every vertex occurrence of ``[bos] S [eos]``."""

    def __init__(self, cfg: MeshPadConfig) -> None:
        super().__init__(cfg)
        if cfg.model_type != "deletion":
            raise ValueError("DeletionModel needs model_type 'deletion'")
        self.del_head = DeletionHead(cfg)

    def forward(self, bitmap, tokens, runs, occ_b, occ_t, lengths=None, view=None, feats=None):
        """Per-occurrence delete logits ``[n]`` at flat indices ``(occ_b, occ_t)`` of x tokens.

        ``lengths [B]`` (real tokens per row) masks right padding out of the keys; ``None``
        means no padding.
        """
        b, t = tokens.shape
        mask = None
        if lengths is not None:
            n = self.cfg.n_prefix + t
            valid = torch.arange(n, device=tokens.device)[None, :] < (
                self.cfg.n_prefix + lengths[:, None]
            )
            mask = valid[:, None, None, :]
        segs = torch.zeros_like(tokens)
        h = self.hidden(bitmap, tokens, runs, segs, mask, view=view, feats=feats)
        feats = torch.cat([h[occ_b, occ_t], h[occ_b, occ_t + 1], h[occ_b, occ_t + 2]], -1)
        return self.del_head(feats)

    @torch.inference_mode()
    def vertex_logits(self, bitmap: torch.Tensor, tokens: Sequence[int], view=None,
                      counts=None) -> torch.Tensor:
        """Logits of every vertex occurrence of ``S = tokens`` for one ``[2, S, S]`` bitmap.

        ``view``: (azimuth, elevation) in degrees; ``counts``: ``[len(S), F]`` u8 vertex
        features (spec section 2.3, F >= the model's ``vertex_features``; the first ones are
        read) when the model takes vertex features.
        """
        dev = next(self.parameters()).device
        toks, runs = deletion_layout(tokens)
        occ = torch.as_tensor(vertex_occurrences(runs), device=dev)
        tt = torch.as_tensor(toks, device=dev)[None]
        rt = torch.as_tensor(runs, device=dev)[None]
        dtype = next(self.parameters()).dtype
        vf = None if view is None else torch.from_numpy(view_features([view])).to(dev)
        feats = None
        if counts is not None:
            f = np.zeros((len(toks), self.cfg.vertex_features), np.float32)
            f[1:-1] = vertex_feature_values(counts, self.cfg.vertex_features)
            feats = torch.from_numpy(f)[None].to(dev)
        return self.forward(bitmap[None].to(dtype), tt, rt, torch.zeros_like(occ), occ,
                            view=vf, feats=feats)


# ---------------------------------------------------------------------------------------------
# Sampling and the grammar mask (spec section 4)
# ---------------------------------------------------------------------------------------------


class Sampler:
    """Greedy (temperature <= 0) or temperature / top-k / top-p sampling with a seeded RNG."""

    def __init__(self, temperature: float, top_k: int, top_p: float, gen: torch.Generator):
        self.temperature, self.top_k, self.top_p, self.gen = temperature, top_k, top_p, gen

    def probs(self, logits: torch.Tensor) -> torch.Tensor:
        """The distribution sampled from at temperature > 0 (temperature, then top-k, then
        top-p), in ``logits``' dtype."""
        logits = logits / self.temperature
        if self.top_k > 0:
            kth = torch.topk(logits, min(self.top_k, logits.numel())).values[-1]
            logits = logits.masked_fill(logits < kth, float("-inf"))
        probs = torch.softmax(logits, -1)
        if self.top_p < 1.0:
            sp, idx = torch.sort(probs, descending=True)
            keep = torch.cumsum(sp, 0) - sp < self.top_p
            keep[0] = True
            filt = torch.zeros_like(probs)
            filt[idx[keep]] = sp[keep]
            probs = filt / filt.sum()
        return probs

    def __call__(self, logits: torch.Tensor) -> int:
        logits = logits.float().cpu()
        if self.temperature <= 0:
            return int(torch.argmax(logits))
        return int(torch.multinomial(self.probs(logits), 1, generator=self.gen))


class Grammar:
    """State of the spec's grammar mask over the generated segment."""

    def __init__(self, budget: int, face_limit: Optional[int]) -> None:
        self.budget = budget
        self.face_limit = face_limit
        self.length = 0
        self.coords = []  # coordinates of the vertex being emitted
        self.run = []  # vertices of the current run
        self.faces = 0

    def push(self, tok: int) -> None:
        self.length += 1
        if tok == SPLIT:
            self.run = []
            return
        self.coords.append(tok)
        if len(self.coords) == 3:
            v = tuple(self.coords)
            self.coords = []
            self.run.append(v)
            if len(self.run) >= 3:
                self.faces += 1

    def mask(self, logits: torch.Tensor, which: int) -> torch.Tensor:
        """Masks ``logits`` for the next token; ``which`` is the coordinate slot expected (0 = x or
        control, 1 = y, 2 = z)."""
        allowed = torch.zeros(logits.shape[-1], dtype=torch.bool)
        allowed[COORD_OFFSET:SPLIT] = True
        if which == 0 and not self.coords:
            room = self.budget - self.length
            if len(self.run) >= 3:
                allowed[EOS] = True
                # a new run needs 3 vertices and still room for eos
                allowed[SPLIT] = room >= 1 + 9 + 1
                if (self.face_limit is not None and self.faces >= self.face_limit) or room < 3 + 1:
                    allowed[:] = False
                    allowed[EOS] = True
            elif room < 3:
                allowed[:] = False
                allowed[EOS] = True  # cannot finish the run: stop (the run is then invalid)
        elif which == 2 or len(self.coords) == 2:
            x, y = self.coords[-2], self.coords[-1]
            for v in self.run[-2:]:
                if v[0] == x and v[1] == y:
                    allowed[v[2]] = False
        return logits.masked_fill(~allowed.to(logits.device), float("-inf"))


# ---------------------------------------------------------------------------------------------
# Model directories
# ---------------------------------------------------------------------------------------------

_DTYPES = {"F32": torch.float32, "BF16": torch.bfloat16, "F16": torch.float16}


def build_model(cfg: MeshPadConfig) -> _Backbone:
    """An uninitialised (zero-filled) network of ``cfg.model_type``."""
    return AdditionModel(cfg) if cfg.model_type == "addition" else DeletionModel(cfg)


def spec_tensor_names(cfg: MeshPadConfig) -> list:
    """The tensor names of spec section 5 for ``cfg``, in spec order."""
    def block(p):
        names = []
        for ln in ("ln1", "ln2"):
            names += [f"{p}.{ln}.weight", f"{p}.{ln}.bias"]
        for m in "qkvo":
            names += [f"{p}.attn.{m}.weight", f"{p}.attn.{m}.bias"]
        for fc in ("fc1", "fc2"):
            names += [f"{p}.mlp.{fc}.weight", f"{p}.mlp.{fc}.bias"]
        return names

    names = ["sketch.patch.weight", "sketch.patch.bias", "sketch.pos"]
    if cfg.view_features:
        names += ["sketch.view.weight", "sketch.view.bias"]
    for i in range(cfg.sketch_layers):
        names += block(f"sketch.layers.{i}")
    names += ["sketch.ln_f.weight", "sketch.ln_f.bias"]
    names += ["embed.token", "embed.run", "embed.segment", "embed.pos"]
    if cfg.vertex_features:
        names += ["embed.vertex.weight"]
    for i in range(cfg.layers):
        names += block(f"layers.{i}")
    names += ["ln_f.weight", "ln_f.bias"]
    if cfg.model_type == "addition":
        names += ["head.weight"]
        for j in range(cfg.speculator.n_predict):
            names += [f"spec.proj.{j}.weight", f"spec.head.{j}.weight", f"spec.emb.{j}.weight"]
            names += [f"spec.ln.{j}.weight", f"spec.ln.{j}.bias"]
    else:
        names += ["del_head.fc1.weight", "del_head.fc1.bias"]
        names += ["del_head.fc2.weight", "del_head.fc2.bias"]
    return names


def save_model_dir(model: _Backbone, out_dir, dtype: torch.dtype = torch.bfloat16) -> None:
    """Writes ``config.json`` and ``model.safetensors`` (every tensor in ``dtype``)."""
    from safetensors.torch import save_file

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model.cfg.save(out / "config.json")
    sd = {k: v.detach().to("cpu", dtype).contiguous() for k, v in model.state_dict().items()}
    save_file(sd, str(out / "model.safetensors"), metadata={"format": "pt"})


def load_model_dir(model_dir, dtype: Optional[torch.dtype] = None, device="cpu") -> _Backbone:
    """Loads a model directory; ``dtype=None`` keeps the file's dtype (F32, BF16 or F16)."""
    from safetensors import safe_open

    d = Path(model_dir)
    cfg = MeshPadConfig.load(d / "config.json")
    model = build_model(cfg)
    tensors = {}
    with safe_open(str(d / "model.safetensors"), framework="pt") as f:
        for k in f.keys():
            tensors[k] = f.get_tensor(k)
    expected = set(spec_tensor_names(cfg))
    if set(tensors) != expected:
        missing = sorted(expected - set(tensors))
        extra = sorted(set(tensors) - expected)
        raise ValueError(f"tensor names differ from the spec: missing {missing}, extra {extra}")
    dtypes = {t.dtype for t in tensors.values()}
    if len(dtypes) != 1:
        raise ValueError(f"mixed dtypes in {d}: {dtypes}")
    file_dtype = dtypes.pop()
    model.load_state_dict(tensors, strict=True)
    model.to(device=device, dtype=dtype or file_dtype)
    model.eval()
    return model

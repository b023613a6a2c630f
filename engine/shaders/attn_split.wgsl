// Split-KV attention for single query rows over long caches (decode): workgroup z takes keys
// [z * chunk, (z + 1) * chunk) of the row's visible range and writes its partial softmax
// state (max, sum, unnormalised output) for `attn_combine` to merge, so a long cache is
// spread over many workgroups instead of one per row and head.
// Prepended: DH, TK (keys per tile), KS (= DH + 1), K_LEN, DPT (values per thread).
// items[items_off + 4 i ..] = (slot, qkv row, visible positions).

struct Params {
    d: u32,
    dh: u32,
    heads: u32,
    layers: u32,
    layer: u32,
    cap: u32,
    items_off: u32,
    scale: f32,
    chunk: u32,
    splits: u32,
}

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> items: array<u32>;
@group(0) @binding(2) var<storage, read> kc: array<f32>;
@group(0) @binding(3) var<storage, read> vc: array<f32>;
@group(0) @binding(4) var<storage, read_write> part: array<f32>;
var<immediate> pc: Params;

const WG: u32 = 64u;
const MASKED: f32 = -3.0e38;

var<workgroup> Qs: array<f32, DH>;
var<workgroup> Ks: array<f32, K_LEN>;
var<workgroup> Ss: array<f32, TK>;
var<workgroup> Ps: array<f32, TK>;

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_index) t: u32, @builtin(workgroup_id) wg: vec3<u32>) {
    let it = pc.items_off + 4u * wg.x;
    let head = wg.y;
    let split = wg.z;
    let slot = items[it];
    let row = items[it + 1u];
    let vis = items[it + 2u];
    let dh = pc.dh;
    let kvbase = ((slot * pc.layers + pc.layer) * pc.heads + head) * pc.cap * dh;
    let k_beg = split * pc.chunk;
    let k_end = min(vis, k_beg + pc.chunk);

    for (var e = t; e < DH; e += WG) {
        var q = 0.0;
        if e < dh {
            q = qkv[row * 3u * pc.d + head * dh + e] * pc.scale;
        }
        Qs[e] = q;
    }

    var m = MASKED;
    var l = 0.0;
    var acc: array<f32, DPT>;
    for (var k0 = k_beg; k0 < k_end; k0 += TK) {
        let valid = min(TK, k_end - k0);
        for (var i = t; i < TK * DH; i += WG) {
            let j = i / DH;
            let e = i % DH;
            var kv = 0.0;
            if j < valid && e < dh {
                kv = kc[kvbase + (k0 + j) * dh + e];
            }
            Ks[j * KS + e] = kv;
        }
        workgroupBarrier();
        if t < TK {
            var s = MASKED;
            if t < valid {
                s = 0.0;
                for (var e = 0u; e < DH; e += 1u) {
                    s = fma(Qs[e], Ks[t * KS + e], s);
                }
            }
            Ss[t] = s;
        }
        workgroupBarrier();
        var tmax = MASKED;
        for (var j = 0u; j < valid; j += 1u) {
            tmax = max(tmax, Ss[j]);
        }
        let m_new = max(m, tmax);
        if t < TK {
            var p = 0.0;
            if t < valid {
                p = exp(Ss[t] - m_new);
            }
            Ps[t] = p;
        }
        workgroupBarrier();
        let alpha = exp(m - m_new);
        var psum = 0.0;
        for (var j = 0u; j < valid; j += 1u) {
            psum += Ps[j];
        }
        l = fma(l, alpha, psum);
        for (var i = 0u; i < DPT; i += 1u) {
            let e = t + WG * i;
            var a = acc[i] * alpha;
            if e < dh {
                for (var j = 0u; j < valid; j += 1u) {
                    a = fma(Ps[j], vc[kvbase + (k0 + j) * dh + e], a);
                }
            }
            acc[i] = a;
        }
        m = m_new;
        workgroupBarrier();
    }
    let ps = dh + 2u;
    let o = ((wg.x * pc.heads + head) * pc.splits + split) * ps;
    if t == 0u {
        part[o] = m;
        part[o + 1u] = l;
    }
    for (var i = 0u; i < DPT; i += 1u) {
        let e = t + WG * i;
        if e < dh {
            part[o + 2u + e] = acc[i];
        }
    }
}

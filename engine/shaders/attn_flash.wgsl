// Fused attention over the KV cache for blocks of up to BQ query rows of one sequence and one
// head: key/value tiles of BK positions pass through workgroup memory once per block, scores
// never leave the workgroup, and the softmax is accumulated online (running max and sum).
// Prepended: DH (head-size bound), BQ, BK, KS (= DH + 1: padded rows), Q_LEN, K_LEN, V_LEN,
// S_LEN, DPT (output values per thread). Runtime dh <= DH; the padding is zero.
// items[items_off + 8 i ..] = (slot, first qkv row, rows, first position, prefix).

struct Params {
    d: u32,
    dh: u32,
    heads: u32,
    layers: u32,
    layer: u32,
    cap: u32,
    items_off: u32,
    scale: f32,
}

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> items: array<u32>;
@group(0) @binding(2) var<storage, read> kc: array<f32>;
@group(0) @binding(3) var<storage, read> vc: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
var<immediate> pc: Params;

const WG: u32 = 128u;
const TPR: u32 = WG / BQ;
const SPT: u32 = BK / TPR;
// Below any score; marks keys a row does not see.
const MASKED: f32 = -3.0e38;

var<workgroup> Qs: array<f32, Q_LEN>;
var<workgroup> Ks: array<f32, K_LEN>;
var<workgroup> Vs: array<f32, V_LEN>;
var<workgroup> Ss: array<f32, S_LEN>;

// Positions visible to the row at `pos`: the whole prefix, and causal beyond it.
fn visible(pos: u32, prefix: u32) -> u32 {
    return min(max(prefix, pos + 1u), pc.cap);
}

@compute @workgroup_size(128)
fn main(@builtin(local_invocation_index) t: u32, @builtin(workgroup_id) wg: vec3<u32>) {
    let it = pc.items_off + 8u * wg.x;
    let head = wg.y;
    let slot = items[it];
    let row0 = items[it + 1u];
    let nrows = items[it + 2u];
    let pos0 = items[it + 3u];
    let prefix = items[it + 4u];
    let dh = pc.dh;
    let r = t / TPR;
    let lane = t % TPR;
    let kvbase = ((slot * pc.layers + pc.layer) * pc.heads + head) * pc.cap * dh;
    let vis_all = visible(pos0 + nrows - 1u, prefix);
    var vis = 0u;
    if r < nrows {
        vis = visible(pos0 + r, prefix);
    }

    for (var i = t; i < BQ * DH; i += WG) {
        let qr = i / DH;
        let e = i % DH;
        var q = 0.0;
        if qr < nrows && e < dh {
            q = qkv[(row0 + qr) * 3u * pc.d + head * dh + e] * pc.scale;
        }
        Qs[qr * KS + e] = q;
    }

    var m = MASKED;
    var l = 0.0;
    var acc: array<f32, DPT>;
    for (var k0 = 0u; k0 < vis_all; k0 += BK) {
        for (var i = t; i < BK * DH; i += WG) {
            let j = i / DH;
            let e = i % DH;
            var kv = 0.0;
            var vv = 0.0;
            if k0 + j < vis_all && e < dh {
                let at = kvbase + (k0 + j) * dh + e;
                kv = kc[at];
                vv = vc[at];
            }
            Ks[j * KS + e] = kv;
            Vs[j * DH + e] = vv;
        }
        workgroupBarrier();
        for (var i = 0u; i < SPT; i += 1u) {
            let j = lane + TPR * i;
            var s = MASKED;
            if k0 + j < vis {
                s = 0.0;
                for (var e = 0u; e < DH; e += 1u) {
                    s = fma(Qs[r * KS + e], Ks[j * KS + e], s);
                }
            }
            Ss[r * BK + j] = s;
        }
        workgroupBarrier();
        var tmax = MASKED;
        for (var j = 0u; j < BK; j += 1u) {
            tmax = max(tmax, Ss[r * BK + j]);
        }
        if tmax > MASKED {
            let m_new = max(m, tmax);
            let alpha = exp(m - m_new);
            l *= alpha;
            for (var i = 0u; i < DPT; i += 1u) {
                acc[i] *= alpha;
            }
            for (var j = 0u; j < BK; j += 1u) {
                let s = Ss[r * BK + j];
                if s > MASKED {
                    let p = exp(s - m_new);
                    l += p;
                    for (var i = 0u; i < DPT; i += 1u) {
                        acc[i] = fma(p, Vs[j * DH + lane + TPR * i], acc[i]);
                    }
                }
            }
            m = m_new;
        }
        workgroupBarrier();
    }
    if r < nrows {
        let inv = 1.0 / l;
        let o = (row0 + r) * pc.d + head * dh;
        for (var i = 0u; i < DPT; i += 1u) {
            let e = lane + TPR * i;
            if e < dh {
                out[o + e] = acc[i] * inv;
            }
        }
    }
}

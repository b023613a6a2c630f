// Merges the split-KV partial states of `attn_split` into each row's output:
// out = sum_s e^(m_s - M) acc_s / sum_s e^(m_s - M) l_s, M = max_s m_s.

struct Params {
    d: u32,
    dh: u32,
    heads: u32,
    splits: u32,
    items_off: u32,
}

@group(0) @binding(0) var<storage, read> part: array<f32>;
@group(0) @binding(1) var<storage, read> items: array<u32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
var<immediate> pc: Params;

@compute @workgroup_size(128)
fn main(@builtin(local_invocation_index) t: u32, @builtin(workgroup_id) wg: vec3<u32>) {
    let head = wg.y;
    let row = items[pc.items_off + 4u * wg.x + 1u];
    let ps = pc.dh + 2u;
    let base = (wg.x * pc.heads + head) * pc.splits * ps;
    var mx = -3.0e38;
    for (var s = 0u; s < pc.splits; s += 1u) {
        mx = max(mx, part[base + s * ps]);
    }
    for (var e = t; e < pc.dh; e += 128u) {
        var num = 0.0;
        var den = 0.0;
        for (var s = 0u; s < pc.splits; s += 1u) {
            let o = base + s * ps;
            let l = part[o + 1u];
            if l > 0.0 {
                let w = exp(part[o] - mx);
                den = fma(w, l, den);
                num = fma(w, part[o + 2u + e], num);
            }
        }
        out[row * pc.d + head * pc.dh + e] = num / den;
    }
}

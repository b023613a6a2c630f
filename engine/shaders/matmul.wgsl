// out = act(x W^T + bias) for many rows: BM x BN output tiles per workgroup of 16 x 16
// threads, each thread TM x TN outputs, K in steps of 16 through workgroup memory.
// Prepended: W_BF16, BM, BN, TM, TN, A_LEN, B_LEN, ACC_LEN.
// W is [n, ks] (ks >= k, zero padded); bf16 stores two values per word, low half first.

struct Params {
    m: u32,
    n: u32,
    k: u32,
    ks: u32,
    flags: u32, // bit 0: bias, bit 1: GELU
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w: array<u32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
var<immediate> pc: Params;

const BK: u32 = 16u;
var<workgroup> As: array<f32, A_LEN>; // [BK][BM]
var<workgroup> Bs: array<f32, B_LEN>; // [BK][BN]

fn weight(n: u32, k: u32) -> f32 {
    let i = n * pc.ks + k;
    if W_BF16 {
        let word = w[i >> 1u];
        return bitcast<f32>(((word >> ((i & 1u) * 16u)) & 0xffffu) << 16u);
    }
    return bitcast<f32>(w[i]);
}

fn gelu(v: f32) -> f32 {
    // tanh saturates long before 10; the clamp keeps exp-based tanh from inf / inf.
    let t = clamp(0.7978846 * (v + 0.044715 * v * v * v), -10.0, 10.0);
    return 0.5 * v * (1.0 + tanh(t));
}

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wg: vec3<u32>) {
    let m0 = wg.y * BM;
    let n0 = wg.x * BN;
    let tx = li % 16u;
    let ty = li / 16u;
    var acc: array<f32, ACC_LEN>;
    for (var k0 = 0u; k0 < pc.k; k0 += BK) {
        for (var i = li; i < BM * BK; i += 256u) {
            let r = i / BK;
            let kk = i % BK;
            let gm = m0 + r;
            let gk = k0 + kk;
            var a = 0.0;
            if gm < pc.m && gk < pc.k {
                a = x[gm * pc.k + gk];
            }
            As[kk * BM + r] = a;
        }
        for (var i = li; i < BN * BK; i += 256u) {
            let c = i / BK;
            let kk = i % BK;
            let gn = n0 + c;
            let gk = k0 + kk;
            var bv = 0.0;
            if gn < pc.n && gk < pc.k {
                bv = weight(gn, gk);
            }
            Bs[kk * BN + c] = bv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk += 1u) {
            var a: array<f32, TM>;
            var bv: array<f32, TN>;
            for (var i = 0u; i < TM; i += 1u) {
                a[i] = As[kk * BM + ty + 16u * i];
            }
            for (var j = 0u; j < TN; j += 1u) {
                bv[j] = Bs[kk * BN + tx + 16u * j];
            }
            for (var i = 0u; i < TM; i += 1u) {
                for (var j = 0u; j < TN; j += 1u) {
                    acc[i * TN + j] = fma(a[i], bv[j], acc[i * TN + j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < TM; i += 1u) {
        let r = m0 + ty + 16u * i;
        for (var j = 0u; j < TN; j += 1u) {
            let c = n0 + tx + 16u * j;
            if r < pc.m && c < pc.n {
                var v = acc[i * TN + j];
                if (pc.flags & 1u) != 0u {
                    v += bias[c];
                }
                if (pc.flags & 2u) != 0u {
                    v = gelu(v);
                }
                out[r * pc.n + c] = v;
            }
        }
    }
}

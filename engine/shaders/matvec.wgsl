// out = act(x W^T + bias) for at most MR rows (decode): each workgroup computes 8 outputs,
// 32 threads per output stride over k (adjacent threads read adjacent weights), every weight
// is read once for all rows, and the 32 partial sums meet in workgroup memory.
// Prepended: W_BF16, MR, RED_LEN (= 256 * MR).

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

const TPO: u32 = 32u;
var<workgroup> red: array<f32, RED_LEN>;

fn gelu(v: f32) -> f32 {
    let t = clamp(0.7978846 * (v + 0.044715 * v * v * v), -10.0, 10.0);
    return 0.5 * v * (1.0 + tanh(t));
}

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) li: u32, @builtin(workgroup_id) wg: vec3<u32>) {
    let n = wg.x * 8u + li / TPO;
    let lane = li % TPO;
    var acc: array<f32, MR>;
    if n < pc.n {
        let base = n * pc.ks;
        if W_BF16 {
            // ks is even: a row starts on a word.
            let wb = base >> 1u;
            let pairs = (pc.k + 1u) >> 1u;
            for (var p = lane; p < pairs; p += TPO) {
                let word = w[wb + p];
                let w0 = bitcast<f32>(word << 16u);
                let w1 = bitcast<f32>(word & 0xffff0000u);
                let k0 = 2u * p;
                let has1 = k0 + 1u < pc.k;
                for (var r = 0u; r < MR; r += 1u) {
                    if r < pc.m {
                        var s = fma(x[r * pc.k + k0], w0, acc[r]);
                        if has1 {
                            s = fma(x[r * pc.k + k0 + 1u], w1, s);
                        }
                        acc[r] = s;
                    }
                }
            }
        } else {
            for (var kk = lane; kk < pc.k; kk += TPO) {
                let wv = bitcast<f32>(w[base + kk]);
                for (var r = 0u; r < MR; r += 1u) {
                    if r < pc.m {
                        acc[r] = fma(x[r * pc.k + kk], wv, acc[r]);
                    }
                }
            }
        }
    }
    for (var r = 0u; r < MR; r += 1u) {
        red[r * 256u + li] = acc[r];
    }
    workgroupBarrier();
    for (var s = TPO / 2u; s > 0u; s >>= 1u) {
        if lane < s {
            for (var r = 0u; r < MR; r += 1u) {
                red[r * 256u + li] += red[r * 256u + li + s];
            }
        }
        workgroupBarrier();
    }
    if lane == 0u && n < pc.n {
        for (var r = 0u; r < MR; r += 1u) {
            if r < pc.m {
                var v = red[r * 256u + li];
                if (pc.flags & 1u) != 0u {
                    v += bias[n];
                }
                if (pc.flags & 2u) != 0u {
                    v = gelu(v);
                }
                out[r * pc.n + n] = v;
            }
        }
    }
}

// Row kernels, one workgroup per row, matching the CPU backend's order of operations:
// mode 0: out = LN(x); mode 1: x += delta, out = LN(x);
// mode 2: u = x + alpha * table[ids[row]], out = GELU(u / sqrt(mean(u^2) + eps) * w + b).
// LN is two-pass (mean, then the mean of squared deviations), as on the CPU.

struct Params {
    d: u32,
    mode: u32,
    eps: f32,
    alpha: f32,
    ids_off: u32,
    rows: u32,
}

@group(0) @binding(0) var<storage, read_write> x: array<f32>;
@group(0) @binding(1) var<storage, read> delta: array<f32>;
@group(0) @binding(2) var<storage, read> wt: array<f32>;
@group(0) @binding(3) var<storage, read> bs: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
@group(0) @binding(5) var<storage, read> table: array<f32>;
@group(0) @binding(6) var<storage, read> ids: array<u32>;
var<immediate> pc: Params;

const WG: u32 = 256u;
var<workgroup> red: array<f32, WG>;

fn gelu(v: f32) -> f32 {
    let t = clamp(0.7978846 * (v + 0.044715 * v * v * v), -10.0, 10.0);
    return 0.5 * v * (1.0 + tanh(t));
}

// Sum of every thread's `v`; uniform control flow required.
fn reduce(li: u32, v: f32) -> f32 {
    red[li] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if li < s {
            red[li] += red[li + s];
        }
        workgroupBarrier();
    }
    let total = red[0];
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(256)
fn main(
    @builtin(local_invocation_index) li: u32,
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let row = wg.y * nwg.x + wg.x;
    if row >= pc.rows {
        return;
    }
    let d = pc.d;
    let base = row * d;
    if pc.mode == 2u {
        let e = ids[pc.ids_off + row] * d;
        var ss = 0.0;
        for (var i = li; i < d; i += WG) {
            let u = fma(pc.alpha, table[e + i], x[base + i]);
            out[base + i] = u;
            ss = fma(u, u, ss);
        }
        let rinv = 1.0 / sqrt(reduce(li, ss) / f32(d) + pc.eps);
        for (var i = li; i < d; i += WG) {
            out[base + i] = gelu(fma(out[base + i] * rinv, wt[i], bs[i]));
        }
        return;
    }
    var sum = 0.0;
    for (var i = li; i < d; i += WG) {
        var v = x[base + i];
        if pc.mode == 1u {
            v += delta[base + i];
            x[base + i] = v;
        }
        sum += v;
    }
    let mean = reduce(li, sum) / f32(d);
    var var_sum = 0.0;
    for (var i = li; i < d; i += WG) {
        let c = x[base + i] - mean;
        var_sum = fma(c, c, var_sum);
    }
    let rstd = 1.0 / sqrt(reduce(li, var_sum) / f32(d) + pc.eps);
    for (var i = li; i < d; i += WG) {
        out[base + i] = fma((x[base + i] - mean) * rstd, wt[i], bs[i]);
    }
}

// out[i] = x[starts[i] * d .. (starts[i] + width) * d] for `count` outputs of `wd` = width * d
// values each.

struct Params {
    count: u32,
    wd: u32,
    d: u32,
    starts_off: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> starts: array<u32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
var<immediate> pc: Params;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.y * nwg.x * 256u + gid.x;
    if i >= pc.count * pc.wd {
        return;
    }
    let o = i / pc.wd;
    let e = i % pc.wd;
    out[i] = x[starts[pc.starts_off + o] * pc.d + e];
}

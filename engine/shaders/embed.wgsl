// One table's share of the embedding sum: out[r] (+)= table[ids[r * tables + j]], the first
// table starting from zero; the host runs one dispatch per table in order, so the sum is
// accumulated in the same order as on the CPU.

struct Params {
    rows: u32,
    d: u32,
    tables: u32,
    j: u32,
    ids_off: u32,
}

@group(0) @binding(0) var<storage, read> table: array<f32>;
@group(0) @binding(1) var<storage, read> ids: array<u32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
var<immediate> pc: Params;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.y * nwg.x * 256u + gid.x;
    if i >= pc.rows * pc.d {
        return;
    }
    let r = i / pc.d;
    let c = i % pc.d;
    let id = ids[pc.ids_off + r * pc.tables + pc.j];
    var acc = 0.0;
    if pc.j != 0u {
        acc = out[i];
    }
    out[i] = acc + table[id * pc.d + c];
}

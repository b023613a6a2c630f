// Stores the keys and values of new rows into the cache before attention reads it.
// rows[items_off + 3 i ..] = (qkv row, slot, position); cache layout
// [slot][layer][head][position][dh] in `kc` and `vc`.

struct Params {
    count: u32,
    d: u32,
    dh: u32,
    heads: u32,
    layers: u32,
    layer: u32,
    cap: u32,
    items_off: u32,
}

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> items: array<u32>;
@group(0) @binding(2) var<storage, read_write> kc: array<f32>;
@group(0) @binding(3) var<storage, read_write> vc: array<f32>;
var<immediate> pc: Params;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.y * nwg.x * 256u + gid.x;
    if i >= pc.count * pc.d {
        return;
    }
    let it = i / pc.d;
    let c = i % pc.d;
    let row = items[pc.items_off + 3u * it];
    let slot = items[pc.items_off + 3u * it + 1u];
    let pos = items[pc.items_off + 3u * it + 2u];
    let head = c / pc.dh;
    let e = c % pc.dh;
    let at = (((slot * pc.layers + pc.layer) * pc.heads + head) * pc.cap + pos) * pc.dh + e;
    kc[at] = qkv[row * 3u * pc.d + pc.d + c];
    vc[at] = qkv[row * 3u * pc.d + 2u * pc.d + c];
}

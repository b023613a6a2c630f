//! Which kernel variant each operation runs, its push constants and its workgroup counts.

use ash::vk;

use super::pipelines::Pipelines;
use super::recorder::{Ctx, Recorder};
use crate::backend::{Act, AttnSeq, BackendResult};

/// Rows up to which `linear` runs the matrix-vector kernel (decode batches).
pub const MATVEC_ROWS: usize = 8;
/// Query rows per flash-attention workgroup (all head-size variants).
const FLASH_BQ: usize = 16;
/// Keys per tile of the split-KV kernel, per head-size variant (chunks are multiples).
const SPLIT_TILE: u32 = 64;
/// Workgroups the split-KV path aims for, enough to fill a large GPU.
const SPLIT_TARGET: usize = 512;

/// Head sizes with kernel variants; a head size runs on the smallest variant that holds it.
pub const HEAD_VARIANTS: [usize; 4] = [16, 32, 64, 128];

fn u(x: usize) -> u32 {
    u32::try_from(x).expect("size fits the kernels' 32-bit indices")
}

/// Workgroup counts for `groups` workgroups in a 1-D grid (folded into y past 65535).
fn grid(groups: usize) -> [u32; 3] {
    let g = u(groups);
    if g <= 65535 {
        [g, 1, 1]
    } else {
        [65535, g.div_ceil(65535), 1]
    }
}

/// Element offset (u32 words) of an upload's byte offset.
fn words(byte_offset: u64) -> u32 {
    u32::try_from(byte_offset / 4).expect("upload offset fits 32 bits")
}

/// A recorder borrowed for one operation.
pub struct K<'a> {
    pub rec: &'a mut Recorder,
    pub ctx: Ctx<'a>,
    pub pipes: &'a Pipelines,
}

/// Shapes of a `linear` call; `ks` is the weights' padded row stride in elements.
#[derive(Debug, Clone, Copy)]
pub struct LinearShape {
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub ks: usize,
    pub bf16: bool,
}

/// The KV cache's geometry.
#[derive(Debug, Clone, Copy)]
pub struct KvShape {
    pub layers: usize,
    pub heads: usize,
    pub dh: usize,
    pub cap: usize,
}

impl K<'_> {
    #[allow(clippy::too_many_arguments)]
    pub fn linear(
        &mut self,
        s: LinearShape,
        x: vk::Buffer,
        w: vk::Buffer,
        bias: Option<vk::Buffer>,
        act: Act,
        out: vk::Buffer,
    ) -> BackendResult<()> {
        if s.m == 0 || s.n == 0 {
            return Ok(());
        }
        let flags = u32::from(bias.is_some()) | if act == Act::Gelu { 2 } else { 0 };
        let push = [u(s.m), u(s.n), u(s.k), u(s.ks), flags];
        let wname = if s.bf16 { "bf16" } else { "f32" };
        let bufs = [x, w, bias.unwrap_or(x), out];
        if s.m <= MATVEC_ROWS {
            let mr = s.m.next_power_of_two();
            let p = self.pipes.get(&format!("matvec_{wname}_r{mr}"));
            return self
                .rec
                .dispatch(self.ctx, p, &bufs, &push, [u(s.n.div_ceil(8)), 1, 1]);
        }
        // 64x64 tiles where they still give the device enough workgroups, else 32x32.
        let big = s.m.div_ceil(64) * s.n.div_ceil(64) >= 128;
        let tile = if big { 64 } else { 32 };
        let p = self.pipes.get(&format!("matmul_{wname}_{tile}"));
        self.rec.dispatch(
            self.ctx,
            p,
            &bufs,
            &push,
            [u(s.n.div_ceil(tile)), u(s.m.div_ceil(tile)), 1],
        )
    }

    /// The row kernels of `norm.wgsl` (`mode` 0 LN, 1 add+LN, 2 speculator mix).
    #[allow(clippy::too_many_arguments)]
    pub fn norm(
        &mut self,
        mode: u32,
        rows: usize,
        d: usize,
        eps: f32,
        alpha: f32,
        bufs: [vk::Buffer; 7],
        ids_off: u64,
    ) -> BackendResult<()> {
        if rows == 0 {
            return Ok(());
        }
        let push = [
            u(d),
            mode,
            eps.to_bits(),
            alpha.to_bits(),
            words(ids_off),
            u(rows),
        ];
        let p = self.pipes.get("norm");
        self.rec.dispatch(self.ctx, p, &bufs, &push, grid(rows))
    }

    pub fn add(&mut self, n: usize, x: vk::Buffer, y: vk::Buffer) -> BackendResult<()> {
        let p = self.pipes.get("add");
        self.rec
            .dispatch(self.ctx, p, &[x, y], &[u(n)], grid(n.div_ceil(256)))
    }

    /// `out (+)= table[ids[r * tables + j]]`, one table per call, in order.
    #[allow(clippy::too_many_arguments)]
    pub fn embed(
        &mut self,
        rows: usize,
        d: usize,
        tables: usize,
        j: usize,
        table: vk::Buffer,
        ids: (vk::Buffer, u64),
        out: vk::Buffer,
    ) -> BackendResult<()> {
        let p = self.pipes.get("embed");
        let push = [u(rows), u(d), u(tables), u(j), words(ids.1)];
        self.rec.dispatch(
            self.ctx,
            p,
            &[table, ids.0, out],
            &push,
            grid((rows * d).div_ceil(256)),
        )
    }

    pub fn gather(
        &mut self,
        count: usize,
        wd: usize,
        d: usize,
        x: vk::Buffer,
        starts: (vk::Buffer, u64),
        out: vk::Buffer,
    ) -> BackendResult<()> {
        let p = self.pipes.get("gather");
        let push = [u(count), u(wd), u(d), words(starts.1)];
        self.rec.dispatch(
            self.ctx,
            p,
            &[x, starts.0, out],
            &push,
            grid((count * wd).div_ceil(256)),
        )
    }

    /// Stores the new rows' keys and values, then attends: the flash kernel over blocks of
    /// query rows, or for decode-sized calls (a few rows per sequence) the split-KV kernel
    /// and its combine pass.
    #[allow(clippy::too_many_arguments)]
    pub fn attention(
        &mut self,
        kv: KvShape,
        layer: usize,
        seqs: &[AttnSeq],
        qkv: vk::Buffer,
        kc: vk::Buffer,
        vc: vk::Buffer,
        out: vk::Buffer,
    ) -> BackendResult<()> {
        let d = kv.heads * kv.dh;
        let rows: usize = seqs.iter().map(|s| s.rows).sum();
        if rows == 0 || kv.heads == 0 {
            return Ok(());
        }
        let mut store = Vec::with_capacity(rows * 3);
        for s in seqs {
            for r in 0..s.rows {
                store.extend([u(s.row0 + r), u(s.slot), u(s.pos0 + r)]);
            }
        }
        let store_items = self.upload_words(&store)?;
        let common = [
            u(d),
            u(kv.dh),
            u(kv.heads),
            u(kv.layers),
            u(layer),
            u(kv.cap),
        ];
        let mut push: Vec<u32> = common.to_vec();
        push.push(words(store_items.1));
        let p = self.pipes.get("kv_store");
        // kv_store's parameters: count, d, dh, heads, layers, layer, cap, items_off.
        let mut kpush = vec![u(rows)];
        kpush.extend_from_slice(&[
            u(d),
            u(kv.dh),
            u(kv.heads),
            u(kv.layers),
            u(layer),
            u(kv.cap),
        ]);
        kpush.push(words(store_items.1));
        self.rec.dispatch(
            self.ctx,
            p,
            &[qkv, store_items.0, kc, vc],
            &kpush,
            grid((rows * d).div_ceil(256)),
        )?;

        let dh_v = HEAD_VARIANTS
            .into_iter()
            .find(|&v| v >= kv.dh)
            .expect("head size checked at cache creation");
        let scale = (1.0 / (kv.dh as f32).sqrt()).to_bits();
        let visible = |s: &AttnSeq, pos: usize| s.prefix.max(pos + 1).min(kv.cap);
        let decode = seqs.iter().all(|s| s.rows <= 4) && rows <= 64;
        if decode {
            let mut items = Vec::with_capacity(rows * 4);
            let mut max_vis = 0;
            for s in seqs {
                for r in 0..s.rows {
                    let vis = visible(s, s.pos0 + r);
                    max_vis = max_vis.max(vis);
                    items.extend([u(s.slot), u(s.row0 + r), u(vis), 0]);
                }
            }
            let tiles = max_vis.div_ceil(SPLIT_TILE as usize);
            let want = SPLIT_TARGET
                .div_ceil(rows * kv.heads)
                .clamp(1, tiles.max(1));
            let chunk = tiles.div_ceil(want) * SPLIT_TILE as usize;
            let splits = max_vis.div_ceil(chunk).max(1);
            let items = self.upload_words(&items)?;
            let part_bytes = (rows * kv.heads * splits * (kv.dh + 2) * 4) as u64;
            let part = self.rec.scratch(self.ctx, part_bytes)?;
            push.extend([scale, u(chunk), u(splits)]);
            push[6] = words(items.1);
            let p = self.pipes.get(&format!("attn_split_d{dh_v}"));
            self.rec.dispatch(
                self.ctx,
                p,
                &[qkv, items.0, kc, vc, part],
                &push,
                [u(rows), u(kv.heads), u(splits)],
            )?;
            let p = self.pipes.get("attn_combine");
            let cpush = [u(d), u(kv.dh), u(kv.heads), u(splits), words(items.1)];
            return self.rec.dispatch(
                self.ctx,
                p,
                &[part, items.0, out],
                &cpush,
                [u(rows), u(kv.heads), 1],
            );
        }
        let mut items = Vec::new();
        for s in seqs {
            let mut b = 0;
            while b < s.rows {
                let n = (s.rows - b).min(FLASH_BQ);
                items.extend([
                    u(s.slot),
                    u(s.row0 + b),
                    u(n),
                    u(s.pos0 + b),
                    u(s.prefix),
                    0,
                    0,
                    0,
                ]);
                b += n;
            }
        }
        let n_items = items.len() / 8;
        let items = self.upload_words(&items)?;
        push[6] = words(items.1);
        push.push(scale);
        let p = self.pipes.get(&format!("attn_flash_d{dh_v}"));
        self.rec.dispatch(
            self.ctx,
            p,
            &[qkv, items.0, kc, vc, out],
            &push,
            [u(n_items), u(kv.heads), 1],
        )
    }

    pub fn upload_words(&mut self, w: &[u32]) -> BackendResult<(vk::Buffer, u64)> {
        let bytes: Vec<u8> = w.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.rec.upload(self.ctx, &bytes)
    }
}

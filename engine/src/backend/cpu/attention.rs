//! Attention over the KV cache, fused: scores, online softmax and the weighted sum of values
//! in one pass over the keys, for a group of query rows of one head per task. Slots filled
//! from one prefill (the candidates of a request) are known as such (`Origin`), and their
//! rows attend over that prefix together, each tile read once for all of them.
//!
//! Cache layout, per slot: position-major tiles of 32 positions, each holding every layer
//! and head, `K[cap / 32][layer][head][dh][32]` (keys transposed within the tile) and
//! `V[cap / 32][layer][head][32][dh]` (values row-major). The scores of 32 consecutive keys
//! are `dh` broadcast-FMAs over one contiguous `dh * 128`-byte tile (no horizontal reductions
//! per key), and the weighted sum adds whole value rows. Position-major, a slot's used memory
//! is a prefix of its buffer proportional to its length, so the slot buffers can sit on
//! 2 MiB pages ([`HugeBuf`]) without faulting in the whole capacity: a batch's caches live in
//! L3 and are walked every step, and on 4 KiB pages every tile was a TLB entry of its own.
//! `cap` is a multiple of 32; lanes past the visible keys are masked to `-inf`.
//!
//! Keys and values are stored in f32 or in IEEE half precision ([`KvPrecision`]), widened
//! to f32 in registers; every score and sum is f32 either way. A batch's decode step reads
//! each sequence's whole cache once per layer, which at batch 8 moves more bytes than the
//! weights do, so f16 halves the step's largest memory stream. Rounding a key or value to
//! f16 changes it by at most 2^-11 relative (stored values beyond the f16 range would
//! saturate to infinity: the model's layer norms keep them far below 65504).
#![allow(unsafe_code)]
// Index loops over the small register arrays (rows x chunks) read like the math and unroll.
#![allow(clippy::needless_range_loop)]

use super::dispatch::{isa_entry, Isa};
use super::huge::HugeBuf;
use super::pool::ThreadPool;
use super::simd::{Simd, LANES};
pub use crate::backend::AttnSeq;
use half::slice::{HalfBitsSliceExt, HalfFloatSliceExt};
use std::sync::atomic::{AtomicU64, Ordering};

/// Largest head width the kernel supports.
pub const MAX_HEAD_DIM: usize = 256;

/// How the cache stores keys and values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum KvPrecision {
    /// f32: bit-for-bit what the PyTorch reference attends over (the parity tests' setting).
    F32,
    /// IEEE half precision: half the bytes per step; logits move by about 1e-4 to 1e-3.
    #[default]
    F16,
    /// 8-bit integers with one f32 scale per position, layer and head (its largest
    /// magnitude over 127, so that value is +-127 exactly): a quarter of f32's bytes plus
    /// 4 bytes per `dh` values; each value rounded to within half a step of 1/127 of its
    /// vector's largest magnitude.
    I8,
    /// bf16 (8 significant bits, 2^-9 relative), stored in pairs as `vdpbf16ps` reads them:
    /// scores and weighted sums are bf16 dot products with f32 sums, the queries and the
    /// softmax weights rounded to bf16 too. Only with `Isa::Avx512Bf16` and head widths that
    /// are multiples of 32 (the backend refuses it elsewhere).
    Bf16,
}

impl KvPrecision {
    /// Every precision.
    pub const ALL: [KvPrecision; 4] = [
        KvPrecision::F32,
        KvPrecision::F16,
        KvPrecision::I8,
        KvPrecision::Bf16,
    ];

    /// Name for reports and flags (`f32`, `f16`, `i8`, `bf16`).
    pub fn name(self) -> &'static str {
        match self {
            KvPrecision::F32 => "f32",
            KvPrecision::F16 => "f16",
            KvPrecision::I8 => "i8",
            KvPrecision::Bf16 => "bf16",
        }
    }

    /// Whether a cache of this precision can run on `isa` with heads of width `dh`.
    pub fn runs_on(self, isa: Isa, dh: usize) -> bool {
        self != KvPrecision::Bf16 || (isa.has_bf16_dot() && dh.is_multiple_of(LANES))
    }
}

/// A `--kv` value that is not one of the precisions.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown KV-cache precision {0:?} (one of f32, f16, i8, bf16)")]
pub struct UnknownKvPrecision(pub String);

impl std::str::FromStr for KvPrecision {
    type Err = UnknownKvPrecision;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        KvPrecision::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| UnknownKvPrecision(s.to_owned()))
    }
}

impl std::fmt::Display for KvPrecision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Rounds `xs` to 8 bits with one scale: `out[j] = round(xs[j] / scale)`, `scale = max|x| /
/// 127` (0 for an all-zero vector, whose values stay 0). Returns the scale; `out[j] * scale`
/// is the stored value.
pub(super) fn quantize_i8(xs: &[f32], out: &mut [i8]) -> f32 {
    let max = xs.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    if max == 0.0 || !max.is_finite() {
        out[..xs.len()].fill(0);
        return if max.is_finite() { 0.0 } else { f32::NAN };
    }
    let inv = 127.0 / max;
    for (o, &x) in out.iter_mut().zip(xs) {
        *o = (x * inv).round().clamp(-127.0, 127.0) as i8;
    }
    max / 127.0
}

/// A bf16 bit pattern of the bf16 cache (its own type, so that the kernels tell its pair
/// layout from the f16 cache's `u16`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(transparent)]
struct Bf16Bits(u16);

// SAFETY: a transparent wrapper of u16, for which every bit pattern is valid and zero is
// all-zero bytes.
unsafe impl bytemuck::Zeroable for Bf16Bits {}
// SAFETY: as above; no padding, `Copy`, `'static`.
unsafe impl bytemuck::Pod for Bf16Bits {}

/// One buffer of a slot in its storage type.
#[derive(Debug, Clone)]
enum Buf {
    F32(HugeBuf<f32>),
    F16(HugeBuf<u16>),
    I8(HugeBuf<i8>),
    Bf16(HugeBuf<Bf16Bits>),
}

impl Buf {
    fn zeroed(precision: KvPrecision, len: usize) -> Self {
        match precision {
            KvPrecision::F32 => Buf::F32(HugeBuf::zeroed(len)),
            KvPrecision::F16 => Buf::F16(HugeBuf::zeroed(len)),
            KvPrecision::I8 => Buf::I8(HugeBuf::zeroed(len)),
            KvPrecision::Bf16 => Buf::Bf16(HugeBuf::zeroed(len)),
        }
    }

    /// Stores key `key` (0..32) of the tile of one (layer, head) at `base`; returns its
    /// scale (1 where the storage has none). Keys are transposed within the tile: value `j`
    /// at `base + j * 32 + key`, or in the bf16 pair layout at `base + (j / 2) * 64 + key * 2
    /// + j % 2`.
    fn set_key(&mut self, base: usize, key: usize, xs: &[f32]) -> f32 {
        if let Buf::Bf16(b) = self {
            for (j, &x) in xs.iter().enumerate() {
                b[base + (j / 2) * 2 * LANES + key * 2 + j % 2] = bf16_bits(x);
            }
            return 1.0;
        }
        self.set_strided(base + key, LANES, xs)
    }

    /// Stores value row `key` (0..32) of the tile of one (layer, head) at `base`; returns its
    /// scale. Row-major (`base + key * dh + c`), or in the bf16 pair layout, positions in
    /// pairs: `base + (key / 2) * 2 * dh + c * 2 + key % 2`.
    fn set_value(&mut self, base: usize, key: usize, xs: &[f32]) -> f32 {
        let dh = xs.len();
        if let Buf::Bf16(b) = self {
            let at = base + (key / 2) * 2 * dh + key % 2;
            for (c, &x) in xs.iter().enumerate() {
                b[at + c * 2] = bf16_bits(x);
            }
            return 1.0;
        }
        self.set_row(base + key * dh, xs)
    }

    /// Stores `xs[j]` at `at + j * stride` (a key column of a transposed tile); returns the
    /// vector's scale (1 where the storage has none).
    fn set_strided(&mut self, at: usize, stride: usize, xs: &[f32]) -> f32 {
        match self {
            Buf::I8(b) => {
                let mut q = [0i8; MAX_HEAD_DIM];
                let scale = quantize_i8(xs, &mut q);
                for (j, &x) in q[..xs.len()].iter().enumerate() {
                    b[at + j * stride] = x;
                }
                return scale;
            }
            Buf::F32(b) => {
                for (j, &x) in xs.iter().enumerate() {
                    b[at + j * stride] = x;
                }
            }
            Buf::F16(b) => {
                // One vector conversion (F16C where available), then the scatter.
                let mut h = [half::f16::ZERO; MAX_HEAD_DIM];
                let h = &mut h[..xs.len()];
                h.convert_from_f32_slice(xs);
                for (j, x) in h.iter().enumerate() {
                    b[at + j * stride] = x.to_bits();
                }
            }
            Buf::Bf16(_) => unreachable!("bf16 keys are stored by `set_key`"),
        }
        1.0
    }

    /// Copies the first `n` values of `src` (same storage type).
    fn copy_prefix_from(&mut self, src: &Buf, n: usize) {
        match (self, src) {
            (Buf::F32(d), Buf::F32(s)) => d[..n].copy_from_slice(&s[..n]),
            (Buf::F16(d), Buf::F16(s)) => d[..n].copy_from_slice(&s[..n]),
            (Buf::I8(d), Buf::I8(s)) => d[..n].copy_from_slice(&s[..n]),
            (Buf::Bf16(d), Buf::Bf16(s)) => d[..n].copy_from_slice(&s[..n]),
            _ => panic!("kv copy: precision mismatch"),
        }
    }

    /// Stores `xs` at `at..` (a value row); returns its scale (1 where the storage has none).
    fn set_row(&mut self, at: usize, xs: &[f32]) -> f32 {
        match self {
            Buf::F32(b) => b[at..at + xs.len()].copy_from_slice(xs),
            Buf::I8(b) => return quantize_i8(xs, &mut b[at..at + xs.len()]),
            Buf::F16(b) => {
                let dst = &mut b[at..at + xs.len()];
                dst.reinterpret_cast_mut::<half::f16>()
                    .convert_from_f32_slice(xs);
            }
            Buf::Bf16(_) => unreachable!("bf16 values are stored by `set_value`"),
        }
        1.0
    }
}

/// One slot's cache: every layer's keys and values for one sequence.
#[derive(Debug, Clone)]
struct Slot {
    k: Buf,
    v: Buf,
    /// The i8 cache's scales of keys and values, `[cap / 32][layer][head][32]` (one per
    /// position, tile by tile like the values); empty for the other precisions.
    ks: HugeBuf<f32>,
    vs: HugeBuf<f32>,
    /// What positions `0..origin.len` hold.
    origin: Origin,
}

/// Names the contents of a slot's first positions: two slots with the same `id` hold the same
/// keys and values (bit for bit, every layer) at the positions below both their `len`s. A
/// prefill (a write from position 0) gives a slot a new id; a copied prefix takes its
/// source's; a write below `len` cuts `len` there, and a write at or above it changes
/// nothing the id names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Origin {
    id: u64,
    len: usize,
}

impl Origin {
    /// An id no other slot of any store has held.
    fn fresh(len: usize) -> Self {
        static NEXT: AtomicU64 = AtomicU64::new(1);
        Self {
            id: NEXT.fetch_add(1, Ordering::Relaxed),
            len,
        }
    }

    /// After positions `pos0..pos0 + rows` were written.
    fn written(&mut self, pos0: usize, rows: usize) {
        if pos0 == 0 {
            *self = Origin::fresh(rows);
        } else {
            self.len = self.len.min(pos0);
        }
    }
}

/// Key/value storage for a set of sequences ("slots"), each up to `capacity` positions.
#[derive(Debug, Clone)]
pub struct KvStore {
    precision: KvPrecision,
    layers: usize,
    heads: usize,
    dh: usize,
    cap: usize,
    slots: Vec<Slot>,
    /// The last attention call's tasks (kept for their buffers).
    plan: Plan,
}

impl KvStore {
    /// Storage for `slots` sequences of up to `capacity` positions each.
    pub fn new(
        precision: KvPrecision,
        layers: usize,
        heads: usize,
        dh: usize,
        capacity: usize,
        slots: usize,
    ) -> Self {
        let cap = capacity.div_ceil(LANES).max(1) * LANES;
        let mut s = Self {
            precision,
            layers,
            heads,
            dh,
            cap,
            slots: Vec::new(),
            plan: Plan::default(),
        };
        s.ensure_slots(slots);
        s
    }

    /// Grows to at least `slots` slots (allocates; not for the decode loop).
    pub fn ensure_slots(&mut self, slots: usize) {
        let per = self.layers * self.heads * self.dh * self.cap;
        let scales = if self.precision == KvPrecision::I8 {
            self.layers * self.heads * self.cap
        } else {
            0
        };
        while self.slots.len() < slots {
            self.slots.push(Slot {
                k: Buf::zeroed(self.precision, per),
                v: Buf::zeroed(self.precision, per),
                ks: HugeBuf::zeroed(scales),
                vs: HugeBuf::zeroed(scales),
                origin: Origin::fresh(0),
            });
        }
    }

    /// Copies the keys and values of positions `0..positions` of slot `src_slot` into slot
    /// `dst_slot`, from `src` (a store of the same shape and precision) or, with `None`, from
    /// this store (then the slots differ). Position-major, those positions are the first
    /// whole tiles of each buffer, so this is two contiguous copies; the rest of the last
    /// tile comes along and is never read (later positions are written before they are
    /// attended to).
    ///
    /// Panics on a shape, precision or slot mismatch, which the backend checks first.
    pub fn copy_prefix(
        &mut self,
        src: Option<&KvStore>,
        src_slot: usize,
        dst_slot: usize,
        positions: usize,
    ) {
        assert!(positions <= self.cap, "kv copy: positions");
        let n = positions.div_ceil(LANES) * self.tile_stride();
        let ns = if self.precision == KvPrecision::I8 {
            positions.div_ceil(LANES) * self.scale_stride()
        } else {
            0
        };
        match src {
            Some(s) => {
                assert!(
                    (s.precision, s.layers, s.heads, s.dh, s.cap)
                        == (self.precision, self.layers, self.heads, self.dh, self.cap),
                    "kv copy: shape"
                );
                let from = &s.slots[src_slot];
                let to = &mut self.slots[dst_slot];
                to.k.copy_prefix_from(&from.k, n);
                to.v.copy_prefix_from(&from.v, n);
                to.ks[..ns].copy_from_slice(&from.ks[..ns]);
                to.vs[..ns].copy_from_slice(&from.vs[..ns]);
                to.origin = Origin {
                    id: from.origin.id,
                    len: from.origin.len.min(positions),
                };
            }
            None => {
                assert_ne!(src_slot, dst_slot, "kv copy: same slot");
                let (lo, hi) = (src_slot.min(dst_slot), src_slot.max(dst_slot));
                let (a, b) = self.slots.split_at_mut(hi);
                let (low, high) = (&mut a[lo], &mut b[0]);
                let (from, to) = if src_slot < dst_slot {
                    (&*low, high)
                } else {
                    (&*high, low)
                };
                to.k.copy_prefix_from(&from.k, n);
                to.v.copy_prefix_from(&from.v, n);
                to.ks[..ns].copy_from_slice(&from.ks[..ns]);
                to.vs[..ns].copy_from_slice(&from.vs[..ns]);
                to.origin = Origin {
                    id: from.origin.id,
                    len: from.origin.len.min(positions),
                };
            }
        }
    }

    /// How keys and values are stored.
    pub fn precision(&self) -> KvPrecision {
        self.precision
    }

    /// Number of slots.
    pub fn slots(&self) -> usize {
        self.slots.len()
    }

    /// Positions per slot.
    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// Offset of (layer, head)'s part of the first position tile; tile `t` is
    /// [`Self::tile_stride`] further.
    fn head_offset(&self, layer: usize, head: usize) -> usize {
        (layer * self.heads + head) * self.dh * LANES
    }

    /// Values between consecutive 32-position tiles of one (layer, head).
    fn tile_stride(&self) -> usize {
        self.layers * self.heads * self.dh * LANES
    }

    /// Scales between consecutive 32-position tiles of one (layer, head) (i8 cache).
    fn scale_stride(&self) -> usize {
        self.layers * self.heads * LANES
    }
}

/// Writes the keys and values of `qkv` (`[rows, 3d]`: q, k, v) into the cache, then
/// computes `out` (`[rows, d]`) for every sequence of `seqs` at `layer`.
///
/// Sequences whose slots hold the same prefix (the candidates of one request, whose caches
/// were copied from one prefill: see `Origin`) attend over its whole tiles together, tile
/// by tile for all their rows, so that each tile is read from memory once per step instead
/// of once per candidate; each row then goes on over its own positions from the softmax
/// state it reached. A row goes through the same blocks in the same order either way, so its
/// output is bit for bit what attending alone gives.
///
/// Panics only on inconsistent sizes or positions, which the backend checks first.
pub fn attention(
    isa: Isa,
    pool: &ThreadPool,
    kv: &mut KvStore,
    layer: usize,
    qkv: &[f32],
    seqs: &[AttnSeq],
    out: &mut [f32],
) {
    let (h, dh) = (kv.heads, kv.dh);
    let d = h * dh;
    assert!(
        dh <= MAX_HEAD_DIM && layer < kv.layers,
        "attention: bad shape"
    );
    assert!(
        kv.precision.runs_on(isa, dh),
        "attention: a {} cache on {}",
        kv.precision.name(),
        isa.name()
    );
    let cap = kv.cap;
    for s in seqs {
        assert!(
            s.slot < kv.slots.len() && s.pos0 + s.rows <= cap,
            "attention: bad sequence"
        );
        assert!((s.row0 + s.rows) * 3 * d <= qkv.len() && (s.row0 + s.rows) * d <= out.len());
        let (ts, ss) = (kv.tile_stride(), kv.scale_stride());
        let slot = &mut kv.slots[s.slot];
        for r in 0..s.rows {
            let row = &qkv[(s.row0 + r) * 3 * d..(s.row0 + r + 1) * 3 * d];
            let pos = s.pos0 + r;
            for head in 0..h {
                let base = (layer * h + head) * dh * LANES + (pos / LANES) * ts;
                let k = &row[d + head * dh..d + (head + 1) * dh];
                let v = &row[2 * d + head * dh..2 * d + (head + 1) * dh];
                let k_scale = slot.k.set_key(base, pos % LANES, k);
                let v_scale = slot.v.set_value(base, pos % LANES, v);
                let at = (layer * h + head) * LANES + (pos / LANES) * ss + pos % LANES;
                if let (Some(a), Some(b)) = (slot.ks.get_mut(at), slot.vs.get_mut(at)) {
                    *a = k_scale;
                    *b = v_scale;
                }
            }
        }
        slot.origin.written(s.pos0, s.rows);
    }
    let mut plan = std::mem::take(&mut kv.plan);
    plan.build(&kv.slots, seqs, h);
    if !plan.work.is_empty() {
        let keys: usize = seqs.iter().map(|s| s.rows * (s.pos0 + s.rows)).sum();
        let threads = if keys * h * dh < 1 << 15 {
            1
        } else {
            pool.threads()
        };
        let tasks_total = plan.work.len();
        let kv_ref: &KvStore = kv;
        let out_ptr = OutPtr(out.as_mut_ptr());
        pool.run(threads, &|t| {
            let job = Job {
                kv: kv_ref,
                plan: &plan,
                layer,
                qkv,
                seqs,
                out: out_ptr,
                t0: tasks_total * t / threads,
                t1: tasks_total * (t + 1) / threads,
            };
            attention_task(isa, &job);
        });
    }
    kv.plan = plan;
}

/// Query rows attended together in one pass over the keys.
const GROUP: usize = 4;

/// Most rows of one shared task (a candidate's vertex step is 3 rows: five candidates).
const UNIT_ROWS: usize = 16;

/// Shared tiles walked by every row of a shared task before the next ones (8 tiles of f16
/// keys and values at `dh = 64` are 64 KiB: they stay in L2 while the rows pass over them).
const CHUNK_TILES: usize = 8;

/// The tasks of one attention call; built per call in buffers the store keeps, so that a
/// decode step allocates nothing once they have grown.
#[derive(Debug, Clone, Default)]
struct Plan {
    /// Every task; the threads take equal shares of it, in order.
    work: Vec<Work>,
    /// The sequences (indices into the call's `seqs`) of every shared unit, unit after unit.
    members: Vec<usize>,
    units: Vec<Unit>,
}

/// One task: a group of rows at one head.
#[derive(Debug, Clone, Copy)]
enum Work {
    /// Rows `group * GROUP..` (at most [`GROUP`]) of sequence `seq` over its own slot.
    Rows {
        seq: usize,
        head: usize,
        group: usize,
    },
    /// Every row of shared unit `unit`.
    Shared { unit: usize, head: usize },
}

/// Sequences whose slots hold the same keys and values over their first `tiles` tiles.
#[derive(Debug, Clone, Copy)]
struct Unit {
    /// Its sequences: `members[first..first + count]`.
    first: usize,
    count: usize,
    tiles: usize,
}

impl Plan {
    fn build(&mut self, slots: &[Slot], seqs: &[AttnSeq], heads: usize) {
        self.work.clear();
        self.members.clear();
        self.units.clear();
        // A sequence can attend over its slot's shared prefix with others when that prefix
        // has a whole tile and every row of it comes after the prefix (so sees all of it).
        let shares = |s: &AttnSeq| {
            let o = slots[s.slot].origin;
            o.len >= LANES && s.pos0 >= o.len && s.rows <= GROUP
        };
        for (i, si) in seqs.iter().enumerate() {
            if !shares(si) || self.members.contains(&i) {
                continue;
            }
            let id = slots[si.slot].origin.id;
            let first = self.members.len();
            let (mut rows, mut tiles) = (0, usize::MAX);
            for (j, sj) in seqs.iter().enumerate().skip(i) {
                let o = slots[sj.slot].origin;
                if o.id != id || !shares(sj) || self.members[..first].contains(&j) {
                    continue;
                }
                if rows + sj.rows > UNIT_ROWS {
                    break;
                }
                self.members.push(j);
                rows += sj.rows;
                tiles = tiles.min(o.len / LANES);
            }
            let count = self.members.len() - first;
            if count < 2 {
                // Alone, it is a plain task.
                self.members.truncate(first);
                continue;
            }
            self.units.push(Unit {
                first,
                count,
                tiles,
            });
        }
        // Head by head, so that each thread's share mixes shared and plain tasks alike.
        for head in 0..heads {
            for unit in 0..self.units.len() {
                self.work.push(Work::Shared { unit, head });
            }
            for (seq, s) in seqs.iter().enumerate() {
                if self.members.contains(&seq) {
                    continue;
                }
                for group in 0..s.rows.div_ceil(GROUP) {
                    self.work.push(Work::Rows { seq, head, group });
                }
            }
        }
    }
}

#[derive(Clone, Copy)]
struct OutPtr(*mut f32);
// SAFETY: every task writes the disjoint (row, head) slices of the output it owns, and the
// output borrow outlives the pool job.
unsafe impl Send for OutPtr {}
// SAFETY: as above.
unsafe impl Sync for OutPtr {}

struct Job<'a> {
    kv: &'a KvStore,
    plan: &'a Plan,
    layer: usize,
    qkv: &'a [f32],
    seqs: &'a [AttnSeq],
    out: OutPtr,
    t0: usize,
    t1: usize,
}

isa_entry!(
    /// One thread's share of the plan's tasks, compiled for `isa`.
    attention_task => attention_task_generic(j: &Job<'_>) -> ()
);

/// The rows of one task at one head: pre-scaled queries, visible key counts, output pointers.
struct Rows {
    q: [[f32; MAX_HEAD_DIM]; UNIT_ROWS],
    /// The same queries rounded to bf16 pairs (dimensions `2i`, `2i + 1`), for the bf16 cache.
    qb: [[u32; MAX_HEAD_DIM / 2]; UNIT_ROWS],
    visible: [usize; UNIT_ROWS],
    out: [*mut f32; UNIT_ROWS],
}

impl Rows {
    /// Puts row `r` of `seq` at `head` in place `k`.
    fn load(&mut self, k: usize, j: &Job<'_>, seq: &AttnSeq, r: usize, head: usize) {
        let (h, dh) = (j.kv.heads, j.kv.dh);
        let d = h * dh;
        let scale = 1.0 / (dh as f32).sqrt();
        let row = seq.row0 + r;
        let pos = seq.pos0 + r;
        self.visible[k] = (if pos < seq.prefix {
            seq.prefix
        } else {
            pos + 1
        })
        .min(j.kv.cap);
        let qs = &j.qkv[row * 3 * d + head * dh..row * 3 * d + (head + 1) * dh];
        for (dst, &src) in self.q[k].iter_mut().zip(qs) {
            *dst = src * scale;
        }
        if j.kv.precision == KvPrecision::Bf16 {
            let b = |x: f32| u32::from(half::bf16::from_f32(x).to_bits());
            let q = &self.q[k];
            for (i, pair) in self.qb[k][..dh / 2].iter_mut().enumerate() {
                *pair = b(q[2 * i]) | (b(q[2 * i + 1]) << 16);
            }
        }
        // SAFETY: (row, head) belongs to this task alone; the slice [row * d + head * dh,
        // +dh) lies inside `out` (checked by `attention`).
        self.out[k] = unsafe { j.out.0.add(row * d + head * dh) };
    }
}

/// One query row's online softmax so far: running maximum, running sum of exponentials, and
/// the unnormalised weighted sum of values.
#[derive(Clone, Copy)]
struct RowState<V: Copy, const NC: usize> {
    acc: [V; NC],
    m: f32,
    l: f32,
}

impl<V: Copy, const NC: usize> RowState<V, NC> {
    #[inline(always)]
    fn new<S: Simd<V = V>>(s: S) -> Self {
        Self {
            acc: [s.zero(); NC],
            m: f32::NEG_INFINITY,
            l: 0.0,
        }
    }
}

#[inline(always)]
fn attention_task_generic<S: Simd>(s: S, j: &Job<'_>) {
    if j.t0 >= j.t1 {
        return;
    }
    macro_rules! go {
        ($e:ty) => {
            match j.kv.dh.div_ceil(LANES) {
                1 => tasks::<S, $e, 1>(s, j),
                2 => tasks::<S, $e, 2>(s, j),
                3 | 4 => tasks::<S, $e, 4>(s, j),
                _ => tasks::<S, $e, 8>(s, j),
            }
        };
    }
    match j.kv.precision {
        KvPrecision::F32 => go!(f32),
        KvPrecision::F16 => go!(u16),
        KvPrecision::I8 => go!(i8),
        KvPrecision::Bf16 => go!(Bf16Bits),
    }
}

/// The keys and values of one (slot, layer, head): tiles `ts` apart, and for the i8 cache
/// their scales, `ss` apart.
#[derive(Clone, Copy)]
struct HeadKv<'a, E> {
    k: &'a [E],
    v: &'a [E],
    ks: &'a [f32],
    vs: &'a [f32],
    ts: usize,
    ss: usize,
}

/// The keys and values of (slot, the job's layer, head).
#[inline(always)]
fn head_kv<'a, E: KvElem>(j: &Job<'a>, slot: usize, head: usize) -> HeadKv<'a, E> {
    let base = j.kv.head_offset(j.layer, head);
    let tiles = j.kv.cap / LANES;
    let end = base + (tiles - 1) * j.kv.tile_stride() + j.kv.dh * LANES;
    let slot = &j.kv.slots[slot];
    let (ks, vs): (&[f32], &[f32]) = if E::SCALED {
        let sb = (j.layer * j.kv.heads + head) * LANES;
        let se = sb + (tiles - 1) * j.kv.scale_stride() + LANES;
        (&slot.ks[sb..se], &slot.vs[sb..se])
    } else {
        (&[], &[])
    };
    HeadKv {
        k: &E::of(&slot.k)[base..end],
        v: &E::of(&slot.v)[base..end],
        ks,
        vs,
        ts: j.kv.tile_stride(),
        ss: j.kv.scale_stride(),
    }
}

/// Runs the job's tasks; `NC` 32-lane chunks cover `dh`.
///
/// A plain task is a unit of one sequence with nothing shared, so both kinds run the same
/// segments: the shared tiles chunk by chunk (every row over each chunk while it is in
/// cache), then each member's rows over that member's own positions, after which its rows
/// are done.
#[inline(always)]
fn tasks<S: Simd, E: KvElem, const NC: usize>(s: S, j: &Job<'_>) {
    let dh = j.kv.dh;
    let mut g = Rows {
        q: [[0.0; MAX_HEAD_DIM]; UNIT_ROWS],
        qb: [[0; MAX_HEAD_DIM / 2]; UNIT_ROWS],
        visible: [0; UNIT_ROWS],
        out: [std::ptr::null_mut(); UNIT_ROWS],
    };
    let mut st = [RowState::<S::V, NC>::new(s); UNIT_ROWS];
    for &w in &j.plan.work[j.t0..j.t1] {
        let single;
        // (sequences, head, shared tiles, the row group of a plain task)
        let (members, head, tiles, group): (&[usize], usize, usize, Option<usize>) = match w {
            Work::Rows { seq, head, group } => {
                single = [seq];
                (&single, head, 0, Some(group))
            }
            Work::Shared { unit, head } => {
                let u = j.plan.units[unit];
                let m = &j.plan.members[u.first..u.first + u.count];
                (m, head, u.tiles, None)
            }
        };
        let rows_of = |seq: &AttnSeq| match group {
            Some(k) => k * GROUP..(k * GROUP + GROUP).min(seq.rows),
            None => 0..seq.rows,
        };
        let mut n = 0;
        for &m in members {
            let seq = &j.seqs[m];
            for r in rows_of(seq) {
                g.load(n, j, seq, r, head);
                st[n] = RowState::new(s);
                n += 1;
            }
        }
        let end = tiles * LANES;
        let chunk = CHUNK_TILES * LANES;
        let chunks = end.div_ceil(chunk);
        let mut r0 = 0;
        for k in 0..chunks + members.len() {
            let (rows, slot, b0, limit) = if k < chunks {
                // Every member's slot holds these tiles; the first one's are read.
                let slot = j.seqs[members[0]].slot;
                (0..n, slot, k * chunk, ((k + 1) * chunk).min(end))
            } else {
                let seq = &j.seqs[members[k - chunks]];
                let nr = rows_of(seq).len();
                r0 += nr;
                (r0 - nr..r0, seq.slot, end, usize::MAX)
            };
            let hk = head_kv::<E>(j, slot, head);
            passes(s, &g, rows.clone(), dh, hk, b0, limit, &mut st);
            if k >= chunks {
                for r in rows {
                    finish(s, &st[r], dh, g.out[r]);
                }
            }
        }
    }
}

/// The rows `rows` of `g` over the keys from `b0` (a multiple of 32) up to `limit` or each
/// pass's farthest visible key, whichever is nearer; `st` holds the state of `g`'s rows
/// from row 0.
///
/// Rows attend together, sharing each key and value load, as far as their score and
/// accumulator vectors fit the registers: four rows with AVX-512's 32, two with AVX2's 16
/// (a 32-lane vector is four AVX2 registers; three rows spilled every accumulator).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn passes<S: Simd, E: KvElem, const NC: usize>(
    s: S,
    g: &Rows,
    rows: std::ops::Range<usize>,
    dh: usize,
    hk: HeadKv<'_, E>,
    b0: usize,
    limit: usize,
    st: &mut [RowState<S::V, NC>],
) {
    let per_pass = if S::MR_MAX >= 4 { 4 } else { 2 };
    let mut r0 = rows.start;
    while r0 < rows.end {
        let n = (rows.end - r0).min(per_pass);
        let b1 = g.visible[r0..r0 + n]
            .iter()
            .copied()
            .max()
            .unwrap_or(0)
            .min(limit);
        let (q, vis, st) = ((&g.q[r0..], &g.qb[r0..]), &g.visible[r0..], &mut st[r0..]);
        match n {
            1 => attend::<S, E, NC, 1>(s, q, vis, dh, hk, b0, b1, st),
            2 => attend::<S, E, NC, 2>(s, q, vis, dh, hk, b0, b1, st),
            3 => attend::<S, E, NC, 3>(s, q, vis, dh, hk, b0, b1, st),
            _ => attend::<S, E, NC, 4>(s, q, vis, dh, hk, b0, b1, st),
        }
        r0 += n;
    }
}

/// Writes a row's output: its weighted sum of values over its sum of weights.
#[inline(always)]
fn finish<S: Simd, const NC: usize>(s: S, st: &RowState<S::V, NC>, dh: usize, out: *mut f32) {
    let inv = s.splat(if st.l > 0.0 { 1.0 / st.l } else { 0.0 });
    for (c, a) in st.acc.iter().enumerate() {
        let c0 = c * LANES;
        if c0 >= dh {
            break;
        }
        let valid = (dh - c0).min(LANES);
        // SAFETY: `out` is valid for dh values (set by the task for this row).
        unsafe { s.store_partial(out.add(c0), s.mul(*a, inv), valid) };
    }
}

/// A cache element type: f32, f16 bit patterns, i8 with scales, or bf16 in pairs.
trait KvElem: Copy {
    /// Whether values carry a per-position scale ([`HeadKv::ks`], [`HeadKv::vs`]).
    const SCALED: bool = false;
    /// Whether keys and values lie in the bf16 pair layout (`Buf::set_key`), read by
    /// [`Simd::dot_bf16`] instead of [`KvElem::load`].
    const PAIRED: bool = false;

    /// The values of a buffer of this type.
    fn of(buf: &Buf) -> &[Self];

    /// Loads 32 consecutive values as f32.
    ///
    /// # Safety
    /// `p` is valid for reading 32 values.
    unsafe fn load<S: Simd>(s: S, p: *const Self) -> S::V;

    /// Loads `n < 32` consecutive values as f32, zero above.
    ///
    /// # Safety
    /// `p` is valid for reading `n` values.
    unsafe fn load_partial<S: Simd>(s: S, p: *const Self, n: usize) -> S::V;
}

impl KvElem for f32 {
    #[inline(always)]
    fn of(buf: &Buf) -> &[Self] {
        match buf {
            Buf::F32(b) => b,
            Buf::F16(_) | Buf::I8(_) | Buf::Bf16(_) => unreachable!("a store holds one precision"),
        }
    }

    #[inline(always)]
    unsafe fn load<S: Simd>(s: S, p: *const Self) -> S::V {
        // SAFETY: forwarded contract.
        unsafe { s.load(p) }
    }

    #[inline(always)]
    unsafe fn load_partial<S: Simd>(s: S, p: *const Self, n: usize) -> S::V {
        // SAFETY: forwarded contract.
        unsafe { s.load_partial(p, n) }
    }
}

impl KvElem for u16 {
    #[inline(always)]
    fn of(buf: &Buf) -> &[Self] {
        match buf {
            Buf::F16(b) => b,
            Buf::F32(_) | Buf::I8(_) | Buf::Bf16(_) => unreachable!("a store holds one precision"),
        }
    }

    #[inline(always)]
    unsafe fn load<S: Simd>(s: S, p: *const Self) -> S::V {
        // SAFETY: forwarded contract.
        unsafe { s.load_f16(p) }
    }

    #[inline(always)]
    unsafe fn load_partial<S: Simd>(s: S, p: *const Self, n: usize) -> S::V {
        let mut tmp = [0u16; LANES];
        // SAFETY: the caller guarantees `n` readable values; `tmp` holds 32 >= n.
        unsafe {
            std::ptr::copy_nonoverlapping(p, tmp.as_mut_ptr(), n.min(LANES));
            s.load_f16(tmp.as_ptr())
        }
    }
}

impl KvElem for Bf16Bits {
    const PAIRED: bool = true;

    #[inline(always)]
    fn of(buf: &Buf) -> &[Self] {
        match buf {
            Buf::Bf16(b) => b,
            Buf::F32(_) | Buf::F16(_) | Buf::I8(_) => {
                unreachable!("a store holds one precision")
            }
        }
    }

    #[inline(always)]
    unsafe fn load<S: Simd>(_: S, _: *const Self) -> S::V {
        unreachable!("the pair layout is read by dot_bf16")
    }

    #[inline(always)]
    unsafe fn load_partial<S: Simd>(_: S, _: *const Self, _: usize) -> S::V {
        unreachable!("the pair layout is read by dot_bf16")
    }
}

/// `x` rounded to bf16 (nearest even).
fn bf16_bits(x: f32) -> Bf16Bits {
    Bf16Bits(half::bf16::from_f32(x).to_bits())
}

impl KvElem for i8 {
    const SCALED: bool = true;

    #[inline(always)]
    fn of(buf: &Buf) -> &[Self] {
        match buf {
            Buf::I8(b) => b,
            Buf::F32(_) | Buf::F16(_) | Buf::Bf16(_) => unreachable!("a store holds one precision"),
        }
    }

    #[inline(always)]
    unsafe fn load<S: Simd>(s: S, p: *const Self) -> S::V {
        // SAFETY: forwarded contract.
        unsafe { s.load_i8(p) }
    }

    #[inline(always)]
    unsafe fn load_partial<S: Simd>(s: S, p: *const Self, n: usize) -> S::V {
        let mut tmp = [0i8; LANES];
        // SAFETY: the caller guarantees `n` readable values; `tmp` holds 32 >= n.
        unsafe {
            std::ptr::copy_nonoverlapping(p, tmp.as_mut_ptr(), n.min(LANES));
            s.load_i8(tmp.as_ptr())
        }
    }
}

/// Hints the cache line of `buf[i]` into L1, unchecked: the callers' offsets are in bounds,
/// a prefetch of any address is harmless, and a bounds check would be a compare and branch
/// per prefetch (128 a tile).
#[inline(always)]
fn prefetch<T>(buf: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is only a hint and never faults, whatever the address; `wrapping_add`
    // keeps the pointer arithmetic defined.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
            buf.as_ptr().wrapping_add(i).cast(),
        );
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (buf, i);
}

/// Online-softmax attention of the `R` pre-scaled queries `q[..R]` over the keys at
/// positions `b0..b1` (`b0` a multiple of 32, `b1` at most the capacity), one pass over the
/// keys for all of them, carrying each row's state `st[r]` in and out; keys past a row's
/// `visible[r]` do not count. `NC` 32-lane chunks cover `dh`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn attend<S: Simd, E: KvElem, const NC: usize, const R: usize>(
    s: S,
    (qs, qbs): (&[[f32; MAX_HEAD_DIM]], &[[u32; MAX_HEAD_DIM / 2]]),
    visible: &[usize],
    dh: usize,
    hk: HeadKv<'_, E>,
    b0: usize,
    b1: usize,
    st: &mut [RowState<S::V, NC>],
) {
    let HeadKv {
        k: kt,
        v,
        ks,
        vs,
        ts,
        ss,
    } = hk;
    debug_assert!(b0.is_multiple_of(LANES) && b1 <= (kt.len() - dh * LANES) / ts * LANES + LANES);
    let mut acc = [[s.zero(); NC]; R];
    let mut m = [f32::NEG_INFINITY; R];
    let mut l = [0.0f32; R];
    for r in 0..R {
        acc[r] = st[r].acc;
        m[r] = st[r].m;
        l[r] = st[r].l;
    }
    let mut p = [[0.0f32; LANES]; R];
    // The weights of the bf16 cache, rounded to bf16 in pairs of positions.
    let mut pb = [[0u32; LANES / 2]; R];
    // The queries cut to `dh`, so that the key loop's index needs no bounds check.
    let mut q: [&[f32]; R] = [&[]; R];
    for r in 0..R {
        q[r] = &qs[r][..dh];
    }
    let mut b = b0;
    while b < b1 {
        let nb = (b1 - b).min(LANES);
        // The next block's key tile and value rows (both `32 * dh` contiguous values) are
        // fetched while this block computes: the cache of a batch lives in L3, and the
        // hardware prefetchers stop at every 4 KiB page (one key tile at dh = 32).
        let tb = (b / LANES) * ts;
        let next = (b + LANES < b1).then_some(tb + ts);
        let mut sc = [s.zero(); R];
        // One prefetch per cache line: 32 values are two lines in f32, one in f16.
        let wide = std::mem::size_of::<E>() > 2;
        // The bf16 pair layout: 64 values (two lines) per pair of dimensions, 32 keys each.
        for jp in 0..if E::PAIRED { dh / 2 } else { 0 } {
            let at = tb + jp * 2 * LANES;
            if let Some(o) = next {
                let o = o + jp * 2 * LANES;
                prefetch(kt, o);
                prefetch(kt, o + LANES);
                prefetch(v, o);
                prefetch(v, o + LANES);
            }
            for r in 0..R {
                // SAFETY: jp < dh / 2 and b / 32 < cap / 32, so the 64 values at
                // (b / 32) * ts + jp * 64 lie inside this tile of kt (32 * dh values); the
                // cache is bf16 only where the CPU has AVX512_BF16 (`attention`'s check).
                sc[r] = unsafe { s.dot_bf16(sc[r], qbs[r][jp], kt.as_ptr().add(at).cast()) };
            }
        }
        for jq in 0..if E::PAIRED { 0 } else { dh } {
            if let Some(o) = next {
                let o = o + jq * LANES;
                prefetch(kt, o);
                prefetch(v, o);
                if wide {
                    prefetch(kt, o + 16);
                    prefetch(v, o + 16);
                }
            }
            // SAFETY: jq < dh and b / 32 < cap / 32 (b is a multiple of 32 below
            // b1 <= cap), so the 32 keys of tile b / 32 at row jq, offset
            // (b / 32) * ts + jq * 32, lie inside kt ((cap / 32 - 1) * ts + dh * 32 values).
            let kv = unsafe { E::load(s, kt.as_ptr().add(tb + jq * LANES)) };
            for r in 0..R {
                sc[r] = s.fma(s.splat(q[r][jq]), kv, sc[r]);
            }
        }
        // The i8 cache's per-position scales: the keys' scale the scores (one product per
        // key, not per value), the values' scale each weight below.
        let sb = (b / LANES) * ss;
        let (k_scale, v_scale) = if E::SCALED {
            // SAFETY: b / 32 < cap / 32, so the 32 scales at (b / 32) * ss lie inside both
            // slices ((cap / 32 - 1) * ss + 32 values, `head_kv`).
            unsafe { (s.load(ks.as_ptr().add(sb)), s.load(vs.as_ptr().add(sb))) }
        } else {
            (s.zero(), s.zero())
        };
        if E::SCALED {
            for r in 0..R {
                sc[r] = s.mul(sc[r], k_scale);
            }
        }
        for r in 0..R {
            // Lanes past this row's visible keys (or past b1) do not count.
            let valid = visible[r].saturating_sub(b).min(LANES);
            let scr = if valid < LANES {
                s.mask_tail(sc[r], valid, f32::NEG_INFINITY)
            } else {
                sc[r]
            };
            let m_new = m[r].max(s.reduce_max(scr));
            if m_new == f32::NEG_INFINITY {
                // Nothing visible to this row in this block (and none before): p stays 0.
                p[r] = [0.0; LANES];
                pb[r] = [0; LANES / 2];
                continue;
            }
            let e = s.exp(s.sub(scr, s.splat(m_new)));
            // Over a long context the maximum rarely moves, and where it does not, the
            // rescale is exp(0) = 1, whose products change nothing: skipping them (and the
            // call to `exp`, around which the accumulators would be spilled) leaves every
            // value as it was.
            if m_new != m[r] {
                let rescale = (m[r] - m_new).exp();
                l[r] *= rescale;
                let rv = s.splat(rescale);
                for a in acc[r].iter_mut() {
                    *a = s.mul(*a, rv);
                }
                m[r] = m_new;
            }
            l[r] += s.reduce_sum(e);
            let e = if E::SCALED { s.mul(e, v_scale) } else { e };
            if E::PAIRED {
                // SAFETY: the cache is bf16 only where the CPU has AVX512_BF16.
                pb[r] = unsafe { s.bf16_pairs(e) };
                continue;
            }
            // SAFETY: `p[r]` holds 32 writable values.
            unsafe { s.store(p[r].as_mut_ptr(), e) };
        }
        // The bf16 pair layout: a pair of positions per dot product (dh is a multiple of 32,
        // so every chunk is whole; a pair past `nb` has weight 0).
        for c in 0..if E::PAIRED { NC } else { 0 } {
            let c0 = c * LANES;
            if c0 >= dh {
                break;
            }
            let mut a = [s.zero(); R];
            for r in 0..R {
                a[r] = acc[r][c];
            }
            for i in 0..nb.div_ceil(2) {
                // SAFETY: i < 16 and c0 + 32 <= dh, so the 64 values at tb + i * 2 * dh +
                // 2 * c0 lie inside this tile of v (32 * dh values); bf16 only with
                // AVX512_BF16 (`attention`'s check).
                let at = unsafe { v.as_ptr().add(tb + i * 2 * dh + 2 * c0).cast() };
                for r in 0..R {
                    // SAFETY: `at` holds 64 readable values (above); AVX512_BF16 as above.
                    a[r] = unsafe { s.dot_bf16(a[r], pb[r][i], at) };
                }
            }
            for r in 0..R {
                acc[r][c] = a[r];
            }
        }
        // Chunk by chunk, so that only one chunk's accumulators are live (R x 4 registers
        // on AVX2); each accumulator still sums over the keys in order.
        for c in 0..if E::PAIRED { 0 } else { NC } {
            let c0 = c * LANES;
            if c0 >= dh {
                break;
            }
            let valid = (dh - c0).min(LANES);
            // The full-width case gets a loop of its own: a partial load may call `memcpy`,
            // and a call in the loop made LLVM keep the accumulators on the stack, a store
            // per FMA (seen in the AVX2 profile).
            if valid == LANES {
                // Accumulated in a local indexed by constants only, so that it can live in
                // registers (indexed by the runtime chunk it stayed in memory).
                let mut a = [s.zero(); R];
                for r in 0..R {
                    a[r] = acc[r][c];
                }
                for t in 0..nb {
                    // SAFETY: t < 32, c0 + 32 <= dh and b / 32 < cap / 32, so
                    // tb + t * dh + c0 + 32 <= tb + 32 * dh <= (cap / 32 - 1) * ts + 32 * dh
                    // = v.len().
                    let vv = unsafe { E::load(s, v.as_ptr().add(tb + t * dh + c0)) };
                    for r in 0..R {
                        a[r] = s.fma(s.splat(p[r][t]), vv, a[r]);
                    }
                }
                for r in 0..R {
                    acc[r][c] = a[r];
                }
            } else {
                for t in 0..nb {
                    // SAFETY: as above, with `valid` values.
                    let vv = unsafe { E::load_partial(s, v.as_ptr().add(tb + t * dh + c0), valid) };
                    for r in 0..R {
                        acc[r][c] = s.fma(s.splat(p[r][t]), vv, acc[r][c]);
                    }
                }
            }
        }
        b += LANES;
    }
    for r in 0..R {
        st[r] = RowState {
            acc: acc[r],
            m: m[r],
            l: l[r],
        };
    }
}

#[cfg(test)]
/// Plain reference for tests: the same computation with a materialised softmax.
pub fn attention_reference(
    heads: usize,
    dh: usize,
    qkv: &[f32],
    rows: usize,
    prefix: usize,
    out: &mut [f32],
) {
    let d = heads * dh;
    for i in 0..rows {
        let visible = if i < prefix { prefix } else { i + 1 };
        for h in 0..heads {
            let q = &qkv[i * 3 * d + h * dh..][..dh];
            let scores: Vec<f64> = (0..visible)
                .map(|t| {
                    let k = &qkv[t * 3 * d + d + h * dh..][..dh];
                    q.iter()
                        .zip(k)
                        .map(|(a, b)| f64::from(*a) * f64::from(*b))
                        .sum::<f64>()
                        / (dh as f64).sqrt()
                })
                .collect();
            let mx = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = scores.iter().map(|s| (s - mx).exp()).collect();
            let z: f64 = e.iter().sum();
            for j in 0..dh {
                let acc: f64 = (0..visible)
                    .map(|t| e[t] * f64::from(qkv[t * 3 * d + 2 * d + h * dh + j]))
                    .sum();
                out[i * d + h * dh + j] = (acc / z) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_isa_matches_the_reference_incremental_and_batched() {
        let pool = ThreadPool::new(2);
        let mut seed = 11u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
        };
        for &(heads, dh, rows, prefix) in &[
            (2, 16, 45, 5),
            (8, 32, 70, 64),
            (1, 40, 33, 0),
            (2, 64, 3, 1),
        ] {
            let d = heads * dh;
            let qkv: Vec<f32> = (0..rows * 3 * d).map(|_| rnd()).collect();
            for (precision, isa) in PRECISIONS
                .into_iter()
                .flat_map(|p| Isa::available().into_iter().map(move |i| (p, i)))
                .filter(|&(p, i)| p.runs_on(i, dh))
            {
                let tol = tolerance(precision);
                // The f16 and i8 caches attend over keys and values rounded as they store
                // them, exactly that.
                let mut stored = qkv.clone();
                for row in stored.chunks_mut(3 * d) {
                    for x in row[d..].chunks_mut(dh) {
                        round_as_stored(precision, x);
                    }
                }
                let mut want = vec![0.0; rows * d];
                attention_reference(heads, dh, &stored, rows, prefix, &mut want);
                // All rows at once.
                let mut kv = KvStore::new(precision, 1, heads, dh, rows, 2);
                let mut got = vec![0.0; rows * d];
                let seq = AttnSeq {
                    slot: 1,
                    row0: 0,
                    rows,
                    pos0: 0,
                    prefix,
                };
                attention(isa, &pool, &mut kv, 0, &qkv, &[seq], &mut got);
                for (g, w) in got.iter().zip(&want) {
                    assert!(
                        (g - w).abs() < tol,
                        "{} {precision:?}: {g} vs {w}",
                        isa.name()
                    );
                }
                // Prefix first, then one row at a time (the decode path).
                let mut kv = KvStore::new(precision, 1, heads, dh, rows, 1);
                let first = prefix.max(1).min(rows);
                let mut got = vec![0.0; rows * d];
                let seq = AttnSeq {
                    slot: 0,
                    row0: 0,
                    rows: first,
                    pos0: 0,
                    prefix,
                };
                attention(isa, &pool, &mut kv, 0, &qkv, &[seq], &mut got);
                for r in first..rows {
                    let seq = AttnSeq {
                        slot: 0,
                        row0: 0,
                        rows: 1,
                        pos0: r,
                        prefix,
                    };
                    let mut one = vec![0.0; d];
                    attention(
                        isa,
                        &pool,
                        &mut kv,
                        0,
                        &qkv[r * 3 * d..(r + 1) * 3 * d],
                        &[seq],
                        &mut one,
                    );
                    got[r * d..(r + 1) * d].copy_from_slice(&one);
                }
                for (g, w) in got.iter().zip(&want) {
                    assert!(
                        (g - w).abs() < tol,
                        "{} {precision:?} incremental: {g} vs {w}",
                        isa.name()
                    );
                }
            }
        }
    }

    const PRECISIONS: [KvPrecision; 4] = KvPrecision::ALL;

    /// The bound on each output against the f64 reference over the stored keys and values:
    /// f32 rounding, and for the bf16 cache also the queries and the softmax weights rounded
    /// to bf16 (2^-9 relative each).
    fn tolerance(precision: KvPrecision) -> f32 {
        match precision {
            KvPrecision::Bf16 => BF16_TOL,
            _ => 1e-5,
        }
    }

    /// Measured: at most 3.4e-3 on these inputs (values in [-2, 2)); three times that.
    const BF16_TOL: f32 = 1e-2;

    /// One head's key or value vector as the cache of `precision` holds it.
    fn round_as_stored(precision: KvPrecision, x: &mut [f32]) {
        match precision {
            KvPrecision::F32 => {}
            KvPrecision::F16 => x
                .iter_mut()
                .for_each(|v| *v = half::f16::from_f32(*v).to_f32()),
            KvPrecision::Bf16 => x
                .iter_mut()
                .for_each(|v| *v = half::bf16::from_f32(*v).to_f32()),
            KvPrecision::I8 => {
                let mut q = vec![0i8; x.len()];
                let scale = quantize_i8(x, &mut q);
                for (v, q) in x.iter_mut().zip(q) {
                    *v = f32::from(q) * scale;
                }
            }
        }
    }

    #[test]
    fn i8_quantization_keeps_the_largest_value_and_half_a_step() {
        let xs = [0.5f32, -2.0, 1.3, 0.0, 1e-3];
        let mut q = [0i8; 5];
        let scale = quantize_i8(&xs, &mut q);
        assert_eq!(scale, 2.0 / 127.0);
        assert_eq!(q[1], -127);
        for (&x, &qi) in xs.iter().zip(&q) {
            assert!(
                (f32::from(qi) * scale - x).abs() <= 0.5 * scale * 1.0001,
                "{x}"
            );
        }
        let mut z = [1i8; 3];
        assert_eq!(quantize_i8(&[0.0; 3], &mut z), 0.0);
        assert_eq!(z, [0; 3]);
    }

    /// One row's attention over `keys` and `values` (each `[n][dh]`), in f64.
    fn reference_row(q: &[f32], keys: &[Vec<f32>], values: &[Vec<f32>]) -> Vec<f32> {
        let dh = q.len();
        let scores: Vec<f64> = keys
            .iter()
            .map(|k| {
                q.iter()
                    .zip(k)
                    .map(|(a, b)| f64::from(*a) * f64::from(*b))
                    .sum::<f64>()
                    / (dh as f64).sqrt()
            })
            .collect();
        let mx = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = scores.iter().map(|s| (s - mx).exp()).collect();
        let z: f64 = e.iter().sum();
        (0..dh)
            .map(|j| {
                let acc: f64 = e.iter().zip(values).map(|(w, v)| w * f64::from(v[j])).sum();
                (acc / z) as f32
            })
            .collect()
    }

    #[test]
    fn candidates_sharing_a_long_prefix_attend_bit_for_bit_as_alone() {
        // The shipped shape (4 heads of 64) and a head width with a partial chunk; a kept
        // mesh of about a thousand tokens after the sketch, then decode steps of 1 to 3 rows.
        let pool = ThreadPool::new(2);
        let mut seed = 5u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
        };
        for &(heads, dh, prefix_rows) in &[(4, 64, 1_077), (2, 40, 300)] {
            let d = heads * dh;
            let (sketch, cands, steps) = (65, 4, 24);
            let prefill: Vec<f32> = (0..prefix_rows * 3 * d).map(|_| rnd()).collect();
            let step_rows = |step: usize, c: usize| (step + c) % 3 + 1;
            let decode: Vec<Vec<Vec<f32>>> = (0..steps)
                .map(|step| {
                    (0..cands)
                        .map(|c| (0..step_rows(step, c) * 3 * d).map(|_| rnd()).collect())
                        .collect()
                })
                .collect();
            for (precision, isa) in PRECISIONS
                .into_iter()
                .flat_map(|p| Isa::available().into_iter().map(move |i| (p, i)))
                .filter(|&(p, i)| p.runs_on(i, dh))
            {
                let tol = tolerance(precision);
                let cap = prefix_rows + steps * 3;
                let prefill_seq = |slot| AttnSeq {
                    slot,
                    row0: 0,
                    rows: prefix_rows,
                    pos0: 0,
                    prefix: sketch,
                };
                let mut scratch = vec![0.0; prefix_rows * d];
                // Shared: one prefill, copied into the other slots (what `DecodeBatch` does).
                let mut shared = KvStore::new(precision, 1, heads, dh, cap, cands);
                attention(
                    isa,
                    &pool,
                    &mut shared,
                    0,
                    &prefill,
                    &[prefill_seq(0)],
                    &mut scratch,
                );
                for c in 1..cands {
                    shared.copy_prefix(None, 0, c, prefix_rows);
                }
                // Alone: every slot prefilled on its own, so no two share an origin.
                let mut alone = KvStore::new(precision, 1, heads, dh, cap, cands);
                for c in 0..cands {
                    attention(
                        isa,
                        &pool,
                        &mut alone,
                        0,
                        &prefill,
                        &[prefill_seq(c)],
                        &mut scratch,
                    );
                }
                let kv_of = |row: &[f32], head: usize, part: usize| -> Vec<f32> {
                    let mut x = row[part * d + head * dh..part * d + (head + 1) * dh].to_vec();
                    round_as_stored(precision, &mut x);
                    x
                };
                // Each candidate's keys and values so far, per head, for the reference.
                type Rows = Vec<Vec<f32>>;
                let mut ctx: Vec<Vec<(Rows, Rows)>> = (0..cands)
                    .map(|_| {
                        (0..heads)
                            .map(|head| {
                                let rows = prefill.chunks(3 * d);
                                (
                                    rows.clone().map(|r| kv_of(r, head, 1)).collect(),
                                    rows.map(|r| kv_of(r, head, 2)).collect(),
                                )
                            })
                            .collect()
                    })
                    .collect();
                let mut pos = vec![prefix_rows; cands];
                for (step, per) in decode.iter().enumerate() {
                    let mut qkv = Vec::new();
                    let mut seqs = Vec::new();
                    for (c, rows) in per.iter().enumerate() {
                        let n = step_rows(step, c);
                        seqs.push(AttnSeq {
                            slot: c,
                            row0: qkv.len() / (3 * d),
                            rows: n,
                            pos0: pos[c],
                            prefix: sketch,
                        });
                        qkv.extend_from_slice(rows);
                    }
                    let total = qkv.len() / (3 * d);
                    let (mut a, mut b) = (vec![0.0; total * d], vec![0.0; total * d]);
                    attention(isa, &pool, &mut shared, 0, &qkv, &seqs, &mut a);
                    attention(isa, &pool, &mut alone, 0, &qkv, &seqs, &mut b);
                    assert_eq!(
                        shared.plan.units.len(),
                        1,
                        "the candidates attend as one unit"
                    );
                    assert!(alone.plan.units.is_empty(), "no two slots share an origin");
                    let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(&a),
                        bits(&b),
                        "{} {precision:?} step {step}",
                        isa.name()
                    );
                    for (c, s) in seqs.iter().enumerate() {
                        for r in 0..s.rows {
                            let row = &qkv[(s.row0 + r) * 3 * d..(s.row0 + r + 1) * 3 * d];
                            for head in 0..heads {
                                let (ks, vs) = &mut ctx[c][head];
                                ks.push(kv_of(row, head, 1));
                                vs.push(kv_of(row, head, 2));
                                if step % 8 != 7 {
                                    continue;
                                }
                                let want = reference_row(&row[head * dh..(head + 1) * dh], ks, vs);
                                let got = &a[(s.row0 + r) * d + head * dh..][..dh];
                                for (g, w) in got.iter().zip(&want) {
                                    assert!(
                                        (g - w).abs() < tol,
                                        "{} {precision:?}: {g} vs {w}",
                                        isa.name()
                                    );
                                }
                            }
                        }
                        pos[c] += s.rows;
                    }
                }
            }
        }
    }
}

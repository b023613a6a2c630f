//! Attention over the KV cache, fused: scores, online softmax and the weighted sum of values
//! in one pass over the keys, for one (sequence, head, query row) per task.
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
}

/// One buffer of a slot in its storage type.
#[derive(Debug, Clone)]
enum Buf {
    F32(HugeBuf<f32>),
    F16(HugeBuf<u16>),
}

impl Buf {
    fn zeroed(precision: KvPrecision, len: usize) -> Self {
        match precision {
            KvPrecision::F32 => Buf::F32(HugeBuf::zeroed(len)),
            KvPrecision::F16 => Buf::F16(HugeBuf::zeroed(len)),
        }
    }

    /// Stores `xs[j]` at `at + j * stride` (a key column of a transposed tile).
    fn set_strided(&mut self, at: usize, stride: usize, xs: &[f32]) {
        match self {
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
        }
    }

    /// Copies the first `n` values of `src` (same storage type).
    fn copy_prefix_from(&mut self, src: &Buf, n: usize) {
        match (self, src) {
            (Buf::F32(d), Buf::F32(s)) => d[..n].copy_from_slice(&s[..n]),
            (Buf::F16(d), Buf::F16(s)) => d[..n].copy_from_slice(&s[..n]),
            _ => panic!("kv copy: precision mismatch"),
        }
    }

    /// Stores `xs` at `at..` (a value row).
    fn set_row(&mut self, at: usize, xs: &[f32]) {
        match self {
            Buf::F32(b) => b[at..at + xs.len()].copy_from_slice(xs),
            Buf::F16(b) => {
                let dst = &mut b[at..at + xs.len()];
                dst.reinterpret_cast_mut::<half::f16>()
                    .convert_from_f32_slice(xs);
            }
        }
    }
}

/// One slot's cache: every layer's keys and values for one sequence.
#[derive(Debug, Clone)]
struct Slot {
    k: Buf,
    v: Buf,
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
        };
        s.ensure_slots(slots);
        s
    }

    /// Grows to at least `slots` slots (allocates; not for the decode loop).
    pub fn ensure_slots(&mut self, slots: usize) {
        let per = self.layers * self.heads * self.dh * self.cap;
        while self.slots.len() < slots {
            self.slots.push(Slot {
                k: Buf::zeroed(self.precision, per),
                v: Buf::zeroed(self.precision, per),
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
}

/// Writes the keys and values of `qkv` (`[rows, 3d]`: q, k, v) into the cache, then
/// computes `out` (`[rows, d]`) for every sequence of `seqs` at `layer`.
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
    let cap = kv.cap;
    for s in seqs {
        assert!(
            s.slot < kv.slots.len() && s.pos0 + s.rows <= cap,
            "attention: bad sequence"
        );
        assert!((s.row0 + s.rows) * 3 * d <= qkv.len() && (s.row0 + s.rows) * d <= out.len());
        let ts = kv.tile_stride();
        let slot = &mut kv.slots[s.slot];
        for r in 0..s.rows {
            let row = &qkv[(s.row0 + r) * 3 * d..(s.row0 + r + 1) * 3 * d];
            let pos = s.pos0 + r;
            for head in 0..h {
                let base = (layer * h + head) * dh * LANES + (pos / LANES) * ts;
                let k = &row[d + head * dh..d + (head + 1) * dh];
                let v = &row[2 * d + head * dh..2 * d + (head + 1) * dh];
                let tile = base + pos % LANES;
                slot.k.set_strided(tile, LANES, k);
                let vr = base + (pos % LANES) * dh;
                slot.v.set_row(vr, v);
            }
        }
    }
    // Tasks: (sequence, head, group of up to GROUP consecutive rows). A group shares one pass
    // over the head's keys and values (a vertex step's three rows read the cache once).
    let tasks_total: usize = seqs.iter().map(|s| s.rows.div_ceil(GROUP) * h).sum();
    if tasks_total == 0 {
        return;
    }
    let keys: usize = seqs.iter().map(|s| s.rows * (s.pos0 + s.rows)).sum();
    let threads = if keys * h * dh < 1 << 15 {
        1
    } else {
        pool.threads()
    };
    let kv_ref: &KvStore = kv;
    let out_ptr = OutPtr(out.as_mut_ptr());
    pool.run(threads, &|t| {
        let t0 = tasks_total * t / threads;
        let t1 = tasks_total * (t + 1) / threads;
        let job = Job {
            kv: kv_ref,
            layer,
            qkv,
            seqs,
            out: out_ptr,
            t0,
            t1,
        };
        attention_task(isa, &job);
    });
}

/// Query rows attended together in one pass over the keys.
const GROUP: usize = 4;

#[derive(Clone, Copy)]
struct OutPtr(*mut f32);
// SAFETY: every task writes the disjoint (row, head) slices of the output it owns, and the
// output borrow outlives the pool job.
unsafe impl Send for OutPtr {}
// SAFETY: as above.
unsafe impl Sync for OutPtr {}

struct Job<'a> {
    kv: &'a KvStore,
    layer: usize,
    qkv: &'a [f32],
    seqs: &'a [AttnSeq],
    out: OutPtr,
    t0: usize,
    t1: usize,
}

isa_entry!(
    /// One thread's share of (sequence, head, row group) tasks, compiled for `isa`.
    attention_task => attention_task_generic(j: &Job<'_>) -> ()
);

/// One row group of one head: pre-scaled queries, visible key counts, output pointers.
struct Group {
    q: [[f32; MAX_HEAD_DIM]; GROUP],
    visible: [usize; GROUP],
    out: [*mut f32; GROUP],
}

#[inline(always)]
fn attention_task_generic<S: Simd>(s: S, j: &Job<'_>) {
    let (h, dh, cap) = (j.kv.heads, j.kv.dh, j.kv.cap);
    let d = h * dh;
    let scale = 1.0 / (dh as f32).sqrt();
    let mut g = Group {
        q: [[0.0; MAX_HEAD_DIM]; GROUP],
        visible: [0; GROUP],
        out: [std::ptr::null_mut(); GROUP],
    };
    let mut index = 0usize;
    for seq in j.seqs {
        let groups = seq.rows.div_ceil(GROUP);
        let n = groups * h;
        if index + n <= j.t0 {
            index += n;
            continue;
        }
        if index >= j.t1 {
            break;
        }
        let slot = &j.kv.slots[seq.slot];
        let lo = j.t0.saturating_sub(index);
        let hi = (j.t1 - index).min(n);
        for task in lo..hi {
            let (head, grp) = (task / groups, task % groups);
            let r0 = grp * GROUP;
            let nr = (seq.rows - r0).min(GROUP);
            for k in 0..nr {
                let row = seq.row0 + r0 + k;
                let pos = seq.pos0 + r0 + k;
                g.visible[k] = (if pos < seq.prefix {
                    seq.prefix
                } else {
                    pos + 1
                })
                .min(cap);
                let qs = &j.qkv[row * 3 * d + head * dh..row * 3 * d + (head + 1) * dh];
                for (dst, &src) in g.q[k].iter_mut().zip(qs) {
                    *dst = src * scale;
                }
                // SAFETY: (row, head) belongs to this task alone; the slice
                // [row * d + head * dh, +dh) lies inside `out` (checked by `attention`).
                g.out[k] = unsafe { j.out.0.add(row * d + head * dh) };
            }
            let base = j.kv.head_offset(j.layer, head);
            let ts = j.kv.tile_stride();
            let end = base + (cap / LANES - 1) * ts + dh * LANES;
            match (&slot.k, &slot.v) {
                (Buf::F32(k), Buf::F32(v)) => {
                    attend_group(s, &g, nr, dh, &k[base..end], &v[base..end], cap, ts);
                }
                (Buf::F16(k), Buf::F16(v)) => {
                    attend_group(s, &g, nr, dh, &k[base..end], &v[base..end], cap, ts);
                }
                _ => unreachable!("a slot's keys and values share one precision"),
            }
        }
        index += n;
    }
}

/// [`attend`] monomorphised for the group's row count and the head width.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn attend_group<S: Simd, E: KvElem>(
    s: S,
    g: &Group,
    nr: usize,
    dh: usize,
    kt: &[E],
    v: &[E],
    cap: usize,
    ts: usize,
) {
    // Rows attend together, sharing each key and value load, as far as their score and
    // accumulator vectors fit the registers: four rows with AVX-512's 32, two with AVX2's
    // 16 (a 32-lane vector is four AVX2 registers; three rows spilled every accumulator).
    let per_pass = if S::MR_MAX >= 4 { 4 } else { 2 };
    macro_rules! go {
        ($nc:literal) => {{
            let mut r0 = 0;
            while r0 < nr {
                let rows = (nr - r0).min(per_pass);
                match rows {
                    1 => attend::<S, E, $nc, 1>(s, g, r0, dh, kt, v, cap, ts),
                    2 => attend::<S, E, $nc, 2>(s, g, r0, dh, kt, v, cap, ts),
                    3 => attend::<S, E, $nc, 3>(s, g, r0, dh, kt, v, cap, ts),
                    _ => attend::<S, E, $nc, 4>(s, g, r0, dh, kt, v, cap, ts),
                }
                r0 += rows;
            }
        }};
    }
    match dh.div_ceil(LANES) {
        1 => go!(1),
        2 => go!(2),
        3 | 4 => go!(4),
        _ => go!(8),
    }
}

/// A cache element type: f32, or f16 bit patterns.
trait KvElem: Copy {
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

/// Hints the cache line of `buf[i]` into L1 (nothing when `i` is out of bounds).
#[inline(always)]
fn prefetch<T>(buf: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(x) = buf.get(i) {
        // SAFETY: a prefetch is only a hint and never faults; the address is in bounds anyway.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                std::ptr::from_ref(x).cast(),
            );
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (buf, i);
}

/// Softmax attention of the `R` pre-scaled queries `r0..r0 + R` of the group over their
/// visible cached keys, one pass over the keys for all of them (online softmax per row);
/// `NC` 32-lane chunks cover `dh`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn attend<S: Simd, E: KvElem, const NC: usize, const R: usize>(
    s: S,
    g: &Group,
    r0: usize,
    dh: usize,
    kt: &[E],
    v: &[E],
    cap: usize,
    ts: usize,
) {
    let n_max = g.visible[r0..r0 + R]
        .iter()
        .copied()
        .max()
        .unwrap_or(0)
        .min(cap);
    let mut acc = [[s.zero(); NC]; R];
    let mut m = [f32::NEG_INFINITY; R];
    let mut l = [0.0f32; R];
    let mut p = [[0.0f32; LANES]; R];
    // The queries cut to `dh`, so that the key loop's index needs no bounds check.
    let mut q: [&[f32]; R] = [&[]; R];
    for r in 0..R {
        q[r] = &g.q[r0 + r][..dh];
    }
    let mut b = 0;
    while b < n_max {
        let nb = (n_max - b).min(LANES);
        // The next block's key tile and value rows (both `32 * dh` contiguous values) are
        // fetched while this block computes: the cache of a batch lives in L3, and the
        // hardware prefetchers stop at every 4 KiB page (one key tile at dh = 32).
        let tb = (b / LANES) * ts;
        let next = (b + LANES < n_max).then_some(tb + ts);
        let mut sc = [s.zero(); R];
        // One prefetch per cache line: 32 values are two lines in f32, one in f16.
        let wide = std::mem::size_of::<E>() > 2;
        for jq in 0..dh {
            if let Some(o) = next {
                let o = o + jq * LANES;
                prefetch(kt, o);
                prefetch(v, o);
                if wide {
                    prefetch(kt, o + 16);
                    prefetch(v, o + 16);
                }
            }
            // SAFETY: jq < dh and b / 32 < cap / 32 (cap and b are multiples of 32 and
            // b < n_max <= cap), so the 32 keys of tile b / 32 at row jq, offset
            // (b / 32) * ts + jq * 32, lie inside kt ((cap / 32 - 1) * ts + dh * 32 values).
            let kv = unsafe { E::load(s, kt.as_ptr().add(tb + jq * LANES)) };
            for r in 0..R {
                sc[r] = s.fma(s.splat(q[r][jq]), kv, sc[r]);
            }
        }
        for r in 0..R {
            // Lanes past this row's visible keys (or past n_max) do not count.
            let valid = g.visible[r0 + r].saturating_sub(b).min(LANES);
            let scr = if valid < LANES {
                s.mask_tail(sc[r], valid, f32::NEG_INFINITY)
            } else {
                sc[r]
            };
            let m_new = m[r].max(s.reduce_max(scr));
            if m_new == f32::NEG_INFINITY {
                // Nothing visible to this row in this block (and none before): p stays 0.
                p[r] = [0.0; LANES];
                continue;
            }
            let rescale = (m[r] - m_new).exp();
            let e = s.exp(s.sub(scr, s.splat(m_new)));
            l[r] = l[r] * rescale + s.reduce_sum(e);
            let rv = s.splat(rescale);
            for a in acc[r].iter_mut() {
                *a = s.mul(*a, rv);
            }
            // SAFETY: `p[r]` holds 32 writable values.
            unsafe { s.store(p[r].as_mut_ptr(), e) };
            m[r] = m_new;
        }
        // Chunk by chunk, so that only one chunk's accumulators are live (R x 4 registers
        // on AVX2); each accumulator still sums over the keys in order.
        for c in 0..NC {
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
        let inv = s.splat(if l[r] > 0.0 { 1.0 / l[r] } else { 0.0 });
        for (c, a) in acc[r].iter().enumerate() {
            let c0 = c * LANES;
            if c0 >= dh {
                break;
            }
            let valid = (dh - c0).min(LANES);
            // SAFETY: `g.out[r]` is valid for dh values (set by the task for this row).
            unsafe { s.store_partial(g.out[r0 + r].add(c0), s.mul(*a, inv), valid) };
        }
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
            for (precision, isa) in [KvPrecision::F32, KvPrecision::F16]
                .into_iter()
                .flat_map(|p| Isa::available().into_iter().map(move |i| (p, i)))
            {
                // The f16 cache attends over keys and values rounded to f16, exactly that.
                let stored: Vec<f32> = qkv
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| match precision {
                        KvPrecision::F16 if i % (3 * d) >= d => half::f16::from_f32(x).to_f32(),
                        _ => x,
                    })
                    .collect();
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
                        (g - w).abs() < 1e-5,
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
                        (g - w).abs() < 1e-5,
                        "{} {precision:?} incremental: {g} vs {w}",
                        isa.name()
                    );
                }
            }
        }
    }
}

//! `y = act(x W^T + b)`: one kernel for prefill GEMM, decode GEMV and small-M batches.
//!
//! Weights are repacked at load into panels of 32 output columns: panel `p` holds, for every
//! input index `k`, the 32 weights `W[32p .. 32p + 32][k]` next to each other (one 128-byte
//! row in f32, one 64-byte cache line in bf16; bf16 is kept as bf16 and widened in registers,
//! interleaved so that two shifts give the two halves in order). The micro-kernel keeps an
//! `MR x NP` block of 32-lane accumulators in registers and streams `NP` panels once for all
//! `MR` rows, so a decode batch (8 sequences, or 3 rows of a vertex step each) reads the
//! weights once. Small `MR` take several panels at a time to keep enough independent FMA
//! chains in flight.
//!
//! Every output is accumulated over `k` in the same order whatever `MR`, `NP` or the thread
//! split, so a row's result does not depend on which other rows share the batch: this is what
//! makes seeded sampling independent of batch composition.
//!
//! Where AMX-BF16 is available (`Isa::Amx`), bf16 weights are packed for `amx.rs` instead and
//! every row count of those matrices runs there (same batch independence, ~2^-18 relative
//! input rounding); with `Isa::Avx512Bf16` they are packed for `dpbf16.rs` (inputs rounded
//! to bf16, ~2^-9 relative); f32 weights keep this kernel.
//!
//! With AVX2 (16 registers, where a 32-lane vector is four of them), f32 and bf16 panels
//! run in `avx2.rs` instead, on half panels, with bit-identical results.
//!
//! Threads split the panels (each reads a disjoint slice of the weights); the row loop is
//! inside, so a panel stays in L1/L2 while every row block passes over it.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
use super::amx::{self, Amx};
#[cfg(target_arch = "x86_64")]
use super::avx2;
use super::dispatch::{isa_entry, Isa};
#[cfg(target_arch = "x86_64")]
use super::dpbf16::{self, Avx512Bf16};
use super::pool::ThreadPool;
#[cfg(test)]
use super::simd::gelu_scalar;
use super::simd::{Simd, LANES};
use super::slab::Packed;
pub use crate::backend::Act;

/// Output columns per panel.
pub const NR: usize = LANES;

#[derive(Debug, Clone, PartialEq)]
enum Panels {
    F32(Packed<f32>),
    Bf16(Packed<u16>),
    /// bf16 in the AMX tile layout (`amx.rs`); built only where AMX was detected.
    #[cfg(target_arch = "x86_64")]
    AmxBf16(Packed<u16>),
    /// bf16 in the `vdpbf16ps` pair layout (`dpbf16.rs`); built only where AVX512_BF16 was
    /// detected.
    #[cfg(target_arch = "x86_64")]
    DpBf16(Packed<u16>),
}

/// A weight matrix `[n, k]` (PyTorch `[out, in]`) repacked into column panels.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedMatrix {
    n: usize,
    k: usize,
    panels: usize,
    data: Panels,
}

fn bf16_slot(c: usize) -> usize {
    if c < 16 {
        2 * c
    } else {
        2 * (c - 16) + 1
    }
}

impl PackedMatrix {
    /// Packs row-major f32 weights `w[n * k]`.
    pub fn from_f32(w: &[f32], n: usize, k: usize) -> Self {
        let panels = n.div_ceil(NR);
        let mut data = vec![0.0f32; panels * k * NR];
        for (row, wr) in w.chunks_exact(k.max(1)).take(n).enumerate() {
            let (p, c) = (row / NR, row % NR);
            for (kk, &v) in wr.iter().enumerate() {
                data[(p * k + kk) * NR + c] = v;
            }
        }
        Self {
            n,
            k,
            panels,
            data: Panels::F32(Packed::new(&data)),
        }
    }

    /// Packs row-major bf16 bit patterns `w[n * k]`, keeping them bf16.
    pub fn from_bf16(w: &[u16], n: usize, k: usize) -> Self {
        let panels = n.div_ceil(NR);
        let mut data = vec![0u16; panels * k * NR];
        for (row, wr) in w.chunks_exact(k.max(1)).take(n).enumerate() {
            let (p, c) = (row / NR, row % NR);
            for (kk, &v) in wr.iter().enumerate() {
                data[(p * k + kk) * NR + bf16_slot(c)] = v;
            }
        }
        Self {
            n,
            k,
            panels,
            data: Panels::Bf16(Packed::new(&data)),
        }
    }

    /// Packs row-major bf16 bit patterns `w[n * k]` for the AMX kernel (the token proves the
    /// CPU runs it). Every row count then goes through that kernel.
    #[cfg(target_arch = "x86_64")]
    pub fn from_bf16_amx(_amx: Amx, w: &[u16], n: usize, k: usize) -> Self {
        Self {
            n,
            k,
            panels: n.div_ceil(NR),
            data: Panels::AmxBf16(Packed::new(&amx::pack(w, n, k))),
        }
    }

    /// Packs row-major bf16 bit patterns `w[n * k]` for the AVX512_BF16 kernel (the token
    /// proves the CPU runs it), which rounds the activations to bf16. Every row count then
    /// goes through that kernel.
    #[cfg(target_arch = "x86_64")]
    pub fn from_bf16_dp(_t: Avx512Bf16, w: &[u16], n: usize, k: usize) -> Self {
        Self {
            n,
            k,
            panels: n.div_ceil(NR),
            data: Panels::DpBf16(Packed::new(&dpbf16::pack(w, n, k))),
        }
    }

    /// Whether the GEMM on this matrix rounds its inputs to bf16 (`dpbf16.rs`).
    pub fn rounds_inputs(&self) -> bool {
        #[cfg(target_arch = "x86_64")]
        if let Panels::DpBf16(_) = self.data {
            return true;
        }
        false
    }

    /// Output size `n`.
    pub fn rows(&self) -> usize {
        self.n
    }

    /// Input size `k`.
    pub fn cols(&self) -> usize {
        self.k
    }

    /// Bytes of packed weights (what one pass over the matrix reads).
    pub fn bytes(&self) -> usize {
        match &self.data {
            Panels::F32(v) => v.len() * 4,
            Panels::Bf16(v) => v.len() * 2,
            #[cfg(target_arch = "x86_64")]
            Panels::AmxBf16(v) | Panels::DpBf16(v) => v.len() * 2,
        }
    }

    /// Weight `(row, col)` widened to f32 (tests and the scalar reference).
    pub fn get(&self, row: usize, col: usize) -> f32 {
        let (p, c) = (row / NR, row % NR);
        match &self.data {
            Panels::F32(v) => v[(p * self.k + col) * NR + c],
            Panels::Bf16(v) => {
                half::bf16::from_bits(v[(p * self.k + col) * NR + bf16_slot(c)]).to_f32()
            }
            #[cfg(target_arch = "x86_64")]
            Panels::AmxBf16(v) => half::bf16::from_bits(amx::get(v, self.k, row, col)).to_f32(),
            #[cfg(target_arch = "x86_64")]
            Panels::DpBf16(v) => half::bf16::from_bits(dpbf16::get(v, self.k, row, col)).to_f32(),
        }
    }
}

/// Arguments of one GEMM; `x` is `[m, k]` and `out` `[m, n]`, both row-major and dense.
#[derive(Debug)]
pub struct GemmArgs<'a> {
    /// Input rows.
    pub x: &'a [f32],
    /// Row count.
    pub m: usize,
    /// Weights.
    pub w: &'a PackedMatrix,
    /// Optional bias `[n]`.
    pub bias: Option<&'a [f32]>,
    /// Activation.
    pub act: Act,
}

/// A raw output pointer shared by the tasks of one GEMM, each writing its own columns.
#[derive(Clone, Copy)]
struct OutPtr(*mut f32);
// SAFETY: tasks write disjoint column ranges of the output, and the borrow of the output
// outlives the pool job.
unsafe impl Send for OutPtr {}
// SAFETY: as above.
unsafe impl Sync for OutPtr {}

impl OutPtr {
    /// The pointer (a method, so closures capture the `Sync` wrapper, not the field).
    #[cfg(target_arch = "x86_64")]
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// Computes `out = act(x W^T + b)` on the pool. Panics only on inconsistent sizes, which
/// the backend rules out before calling.
pub fn gemm(isa: Isa, pool: &ThreadPool, a: &GemmArgs<'_>, out: &mut [f32]) {
    let (m, n, k) = (a.m, a.w.n, a.w.k);
    assert!(
        a.x.len() >= m * k && out.len() >= m * n,
        "gemm: buffer too small"
    );
    assert!(a.bias.is_none_or(|b| b.len() >= n), "gemm: bias too small");
    if m == 0 || n == 0 {
        return;
    }
    let out_ptr = OutPtr(out.as_mut_ptr());
    // Below ~64k multiply-adds the second thread's hand-off costs more than it saves.
    let work = m * n * k;
    let tasks = if work < 1 << 16 {
        1
    } else {
        pool.threads().min(a.w.panels)
    };
    let panels = a.w.panels;
    #[cfg(target_arch = "x86_64")]
    if let Panels::AmxBf16(w) = &a.w.data {
        let t = Amx::detect().expect("AMX-packed weights exist only where AMX was detected");
        run_panel_tasks(pool, tasks, a, &w[..], out_ptr, &|task| amx::run(t, task));
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if let Panels::DpBf16(w) = &a.w.data {
        let t = Avx512Bf16::detect()
            .expect("AVX512_BF16-packed weights exist only where AVX512_BF16 was detected");
        run_panel_tasks(pool, tasks, a, &w[..], out_ptr, &|task| {
            dpbf16::run(t, task)
        });
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if let Isa::Avx2(t) = isa {
        let w = match &a.w.data {
            Panels::F32(w) => avx2::Weights::F32(w),
            Panels::Bf16(w) => avx2::Weights::Bf16(w),
            Panels::AmxBf16(_) | Panels::DpBf16(_) => unreachable!("handled above"),
        };
        run_panel_tasks(pool, tasks, a, w, out_ptr, &|task| avx2::run(t, task));
        return;
    }
    pool.run(tasks, &|t| {
        let p0 = panels * t / tasks;
        let p1 = panels * (t + 1) / tasks;
        let task = Task {
            a,
            out: out_ptr,
            p0,
            p1,
        };
        gemm_task(isa, &task);
    });
}

/// One thread's share of a GEMM for the ISA-specific kernels (`amx.rs`, `avx2.rs`), over
/// their weight view `W`: panels `p0..p1` of `out = act(x W^T + b)` for all `m` rows.
#[derive(Debug)]
pub(super) struct PanelTask<'a, W> {
    /// Input rows `[m, k]`.
    pub(super) x: &'a [f32],
    /// Row count.
    pub(super) m: usize,
    /// Output width.
    pub(super) n: usize,
    /// Input width.
    pub(super) k: usize,
    /// Packed weights, in the kernel's layout.
    pub(super) w: W,
    /// Optional bias `[n]`.
    pub(super) bias: Option<&'a [f32]>,
    /// Activation.
    pub(super) act: Act,
    /// Output `[m, n]`; this task writes only the columns of its panels.
    pub(super) out: *mut f32,
    /// First panel.
    pub(super) p0: usize,
    /// One past the last panel.
    pub(super) p1: usize,
}

/// Splits the panels of `a` into `tasks` equal ranges and runs `kernel` on each on the pool.
#[cfg(target_arch = "x86_64")]
fn run_panel_tasks<W: Copy + Sync>(
    pool: &ThreadPool,
    tasks: usize,
    a: &GemmArgs<'_>,
    w: W,
    out: OutPtr,
    kernel: &(dyn Fn(&PanelTask<'_, W>) + Sync),
) {
    let panels = a.w.panels;
    pool.run(tasks, &|i| {
        kernel(&PanelTask {
            x: a.x,
            m: a.m,
            n: a.w.n,
            k: a.w.k,
            w,
            bias: a.bias,
            act: a.act,
            out: out.get(),
            p0: panels * i / tasks,
            p1: panels * (i + 1) / tasks,
        });
    });
}

struct Task<'a, 'b> {
    a: &'b GemmArgs<'a>,
    out: OutPtr,
    p0: usize,
    p1: usize,
}

isa_entry!(
    /// One task's panels, compiled for `isa`.
    gemm_task => gemm_task_generic(t: &Task<'_, '_>) -> ()
);

/// Weight element types of the panels.
trait Elem: Copy {
    /// Loads one 32-wide panel row.
    ///
    /// # Safety
    /// `p` is valid for reading 32 elements.
    unsafe fn load<S: Simd>(s: S, p: *const Self) -> S::V;
}

impl Elem for f32 {
    #[inline(always)]
    unsafe fn load<S: Simd>(s: S, p: *const Self) -> S::V {
        // SAFETY: forwarded contract.
        unsafe { s.load(p) }
    }
}

impl Elem for u16 {
    #[inline(always)]
    unsafe fn load<S: Simd>(s: S, p: *const Self) -> S::V {
        // SAFETY: forwarded contract.
        unsafe { s.load_bf16(p) }
    }
}

#[inline(always)]
fn gemm_task_generic<S: Simd>(s: S, t: &Task<'_, '_>) {
    match &t.a.w.data {
        Panels::F32(w) => panels_loop::<S, f32>(s, t, w),
        Panels::Bf16(w) => panels_loop::<S, u16>(s, t, w),
        #[cfg(target_arch = "x86_64")]
        Panels::AmxBf16(_) | Panels::DpBf16(_) => {
            unreachable!("AMX and AVX512_BF16 panels run in their own kernels")
        }
    }
}

#[inline(always)]
fn panels_loop<S: Simd, E: Elem>(s: S, t: &Task<'_, '_>, w: &[E]) {
    let m = t.a.m;
    let wide = S::MR_MAX >= 8;
    let mut p = t.p0;
    while p < t.p1 {
        let left = t.p1 - p;
        // With one to three rows, take two or four panels at a time so that at least eight
        // accumulator chains hide the FMA latency (32 registers allow it on AVX-512).
        let np = if wide && m == 1 && left >= 4 {
            4
        } else if wide && m <= 3 && left >= 2 {
            2
        } else {
            1
        };
        let mut row = 0;
        while row < m {
            // Twelve rows at once where 32 registers allow it (24 accumulators): a decode
            // batch part of four vertex steps is one block, with fewer widenings per FMA.
            if wide && np == 1 && m - row >= 12 {
                block::<S, E, 12, 1>(s, t, w, row, p);
                row += 12;
                continue;
            }
            let mr = (m - row).min(S::MR_MAX);
            match (np, mr) {
                (4, _) => block::<S, E, 1, 4>(s, t, w, row, p),
                (2, 1) => block::<S, E, 1, 2>(s, t, w, row, p),
                (2, 2) => block::<S, E, 2, 2>(s, t, w, row, p),
                (2, _) => block::<S, E, 3, 2>(s, t, w, row, p),
                (_, 1) => block::<S, E, 1, 1>(s, t, w, row, p),
                (_, 2) => block::<S, E, 2, 1>(s, t, w, row, p),
                (_, 3) => block::<S, E, 3, 1>(s, t, w, row, p),
                (_, 4) => block::<S, E, 4, 1>(s, t, w, row, p),
                (_, 5) => block::<S, E, 5, 1>(s, t, w, row, p),
                (_, 6) => block::<S, E, 6, 1>(s, t, w, row, p),
                (_, 7) => block::<S, E, 7, 1>(s, t, w, row, p),
                _ => block::<S, E, 8, 1>(s, t, w, row, p),
            }
            row += if np == 4 {
                1
            } else if np == 2 {
                mr.min(3)
            } else {
                mr
            };
        }
        p += np;
    }
}

/// One `MR x (NP panels)` output block: the micro-kernel and its epilogue.
#[inline(always)]
fn block<S: Simd, E: Elem, const MR: usize, const NP: usize>(
    s: S,
    t: &Task<'_, '_>,
    w: &[E],
    row: usize,
    panel: usize,
) {
    let a = t.a;
    let (n, k) = (a.w.n, a.w.k);
    debug_assert!(row + MR <= a.m && panel + NP <= a.w.panels);
    let mut acc = [[s.zero(); NP]; MR];
    let x = a.x.as_ptr();
    let wp = w.as_ptr();
    for kk in 0..k {
        let mut wv = [s.zero(); NP];
        for (j, v) in wv.iter_mut().enumerate() {
            // SAFETY: panel + j < panels and kk < k, so the 32 elements at
            // ((panel + j) * k + kk) * NR lie inside the packed data (panels * k * NR).
            *v = unsafe { E::load(s, wp.add(((panel + j) * k + kk) * NR)) };
        }
        for (r, acc_r) in acc.iter_mut().enumerate() {
            // SAFETY: row + r < m and kk < k, inside x (m * k values, checked by `gemm`).
            let xv = s.splat(unsafe { *x.add((row + r) * k + kk) });
            for j in 0..NP {
                acc_r[j] = s.fma(xv, wv[j], acc_r[j]);
            }
        }
    }
    for (r, acc_r) in acc.iter().enumerate() {
        for (j, &v) in acc_r.iter().enumerate() {
            let c0 = (panel + j) * NR;
            let valid = n.saturating_sub(c0).min(NR);
            if valid == 0 {
                continue;
            }
            // SAFETY: row + r < m and c0 + valid <= n, inside out (m * n values) and the
            // bias (checked by `gemm`); this task owns columns of panels p0..p1, so no other
            // thread writes here.
            unsafe {
                let o = t.out.0.add((row + r) * n + c0);
                finish_chunk(s, v, a.bias, a.act, c0, valid, o);
            }
        }
    }
}

/// The epilogue of one 32-column output chunk starting at column `c0`, shared by every GEMM
/// kernel: bias, activation, then the store of its `valid` columns to `out`.
///
/// # Safety
/// `out` is writable for `valid` values that no other thread writes, and `bias`, if any,
/// holds at least `c0 + valid` values.
#[inline(always)]
pub(super) unsafe fn finish_chunk<S: Simd>(
    s: S,
    mut v: S::V,
    bias: Option<&[f32]>,
    act: Act,
    c0: usize,
    valid: usize,
    out: *mut f32,
) {
    if let Some(b) = bias {
        // SAFETY: the caller guarantees c0 + valid bias values.
        let bv = unsafe { s.load_partial(b.as_ptr().add(c0), valid) };
        v = s.add(v, bv);
    }
    if act == Act::Gelu {
        v = s.gelu(v);
    }
    // SAFETY: the caller guarantees `valid` writable values at `out`.
    unsafe {
        if valid == NR {
            s.store(out, v);
        } else {
            s.store_partial(out, v, valid);
        }
    }
}

#[cfg(test)]
/// Plain reference: `out = act(x W^T + b)` with f64 accumulation, for tests; the inputs
/// rounded to bf16 where the matrix's kernel does that.
pub fn gemm_reference(a: &GemmArgs<'_>, out: &mut [f32]) {
    let (n, k) = (a.w.n, a.w.k);
    let input = |v: f32| {
        if a.w.rounds_inputs() {
            half::bf16::from_f32(v).to_f32()
        } else {
            v
        }
    };
    for r in 0..a.m {
        for c in 0..n {
            let mut acc = 0.0f64;
            for kk in 0..k {
                acc += f64::from(input(a.x[r * k + kk])) * f64::from(a.w.get(c, kk));
            }
            let mut v = acc as f32 + a.bias.map_or(0.0, |b| b[c]);
            if a.act == Act::Gelu {
                v = gelu_scalar(v);
            }
            out[r * n + c] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
    }

    /// `wf` packed as f32, as bf16 (truncated) and, where the CPU has AMX, in the tile layout.
    fn every_packing(wf: &[f32], n: usize, k: usize) -> Vec<PackedMatrix> {
        let wb: Vec<u16> = wf.iter().map(|v| (v.to_bits() >> 16) as u16).collect();
        let mut mats = vec![
            PackedMatrix::from_f32(wf, n, k),
            PackedMatrix::from_bf16(&wb, n, k),
        ];
        #[cfg(target_arch = "x86_64")]
        if let Some(t) = Amx::detect() {
            mats.push(PackedMatrix::from_bf16_amx(t, &wb, n, k));
        }
        #[cfg(target_arch = "x86_64")]
        if let Some(t) = Avx512Bf16::detect() {
            mats.push(PackedMatrix::from_bf16_dp(t, &wb, n, k));
        }
        mats
    }

    #[test]
    fn every_isa_matches_the_reference_on_odd_shapes() {
        let pool = ThreadPool::new(2);
        let mut seed = 7;
        for &(m, n, k) in &[
            (1, 1, 1),
            (1, 132, 64),
            (3, 70, 33),
            (5, 256, 96),
            (24, 96, 256),
            (17, 40, 7),
            (70, 33, 1030),
        ] {
            let x: Vec<f32> = (0..m * k).map(|_| lcg(&mut seed)).collect();
            let wf: Vec<f32> = (0..n * k).map(|_| lcg(&mut seed)).collect();
            let bias: Vec<f32> = (0..n).map(|_| lcg(&mut seed)).collect();
            let mats = every_packing(&wf, n, k);
            for w in mats {
                for act in [Act::Identity, Act::Gelu] {
                    let args = GemmArgs {
                        x: &x,
                        m,
                        w: &w,
                        bias: Some(&bias),
                        act,
                    };
                    let mut want = vec![0.0; m * n];
                    gemm_reference(&args, &mut want);
                    for isa in Isa::available() {
                        let mut got = vec![f32::NAN; m * n];
                        gemm(isa, &pool, &args, &mut got);
                        for (g, w) in got.iter().zip(&want) {
                            assert!(
                                (g - w).abs() < 1e-4,
                                "{} m{m} n{n} k{k}: {g} vs {w}",
                                isa.name()
                            );
                        }
                    }
                }
            }
        }
    }

    /// GELU's tanh saturates: the vector form clamps its argument (so that no intermediate
    /// is subnormal, which only costs time) and must still match the formula far into both
    /// tails.
    #[test]
    fn gelu_epilogue_matches_the_formula_at_large_inputs() {
        let pool = ThreadPool::new(1);
        let (m, n) = (4usize, 32usize);
        // Identity weights (exact in bf16): the output is gelu(x) of the input itself.
        let wf: Vec<f32> = (0..n * n)
            .map(|i| if i / n == i % n { 1.0 } else { 0.0 })
            .collect();
        // The integers -64 ..= 63: exact in bf16, so the hi/lo split is exact too.
        let x: Vec<f32> = (0..m * n).map(|i| i as f32 - 64.0).collect();
        for w in &every_packing(&wf, n, n) {
            let args = GemmArgs {
                x: &x,
                m,
                w,
                bias: None,
                act: Act::Gelu,
            };
            for isa in Isa::available() {
                let mut got = vec![f32::NAN; m * n];
                gemm(isa, &pool, &args, &mut got);
                for (&g, &xi) in got.iter().zip(&x) {
                    let want = gelu_scalar(xi);
                    assert!(
                        (g - want).abs() <= 1e-6 * want.abs().max(1.0),
                        "{}: gelu({xi}) = {g}, want {want}",
                        isa.name()
                    );
                    assert!(
                        g == 0.0 || g.is_normal(),
                        "{}: gelu({xi}) = {g}",
                        isa.name()
                    );
                }
            }
        }
    }

    #[test]
    fn a_row_does_not_depend_on_its_batch() {
        let pool = ThreadPool::new(2);
        let (n, k) = (200, 256);
        let mut seed = 3;
        let x: Vec<f32> = (0..24 * k).map(|_| lcg(&mut seed)).collect();
        let wf: Vec<f32> = (0..n * k).map(|_| lcg(&mut seed)).collect();
        for w in every_packing(&wf, n, k) {
            for isa in Isa::available() {
                rows_match_the_full_batch(&pool, isa, &w, &x);
            }
        }
    }

    fn rows_match_the_full_batch(pool: &ThreadPool, isa: Isa, w: &PackedMatrix, x: &[f32]) {
        let n = w.rows();
        let run = |m: usize| {
            let mut out = vec![0.0; m * n];
            gemm(
                isa,
                pool,
                &GemmArgs {
                    x,
                    m,
                    w,
                    bias: None,
                    act: Act::Identity,
                },
                &mut out,
            );
            out
        };
        let full = run(24);
        for m in [1, 2, 3, 5, 8, 13] {
            let part = run(m);
            assert_eq!(&full[..m * n], &part[..], "{} m = {m}", isa.name());
        }
    }

    /// The AVX2 kernel (`avx2.rs`) gives bit for bit what the generic kernel compiled for
    /// AVX2 gives, for every row count, tail and activation.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_kernel_is_bit_identical_to_the_generic_kernel() {
        let Some(t) = super::super::simd::Avx2::detect() else {
            return;
        };
        let pool = ThreadPool::new(2);
        let mut seed = 11;
        for &(n, k) in &[(132, 64), (70, 33), (256, 96), (33, 1030), (1, 5)] {
            let wf: Vec<f32> = (0..n * k).map(|_| 4.0 * lcg(&mut seed)).collect();
            let bias: Vec<f32> = (0..n).map(|_| lcg(&mut seed)).collect();
            // The AMX and AVX512_BF16 layouts never reach either kernel.
            let mats = every_packing(&wf, n, k);
            for w in mats
                .iter()
                .filter(|w| !matches!(w.data, Panels::AmxBf16(_) | Panels::DpBf16(_)))
            {
                let kind = if matches!(w.data, Panels::F32(_)) {
                    "f32"
                } else {
                    "bf16"
                };
                for m in 1..=14 {
                    let x: Vec<f32> = (0..m * k).map(|_| lcg(&mut seed)).collect();
                    for (act, b) in [(Act::Identity, None), (Act::Gelu, Some(&bias[..]))] {
                        let args = GemmArgs {
                            x: &x,
                            m,
                            w,
                            bias: b,
                            act,
                        };
                        let mut got = vec![f32::NAN; m * n];
                        gemm(Isa::Avx2(t), &pool, &args, &mut got);
                        let mut want = vec![f32::NAN; m * n];
                        let task = Task {
                            a: &args,
                            out: OutPtr(want.as_mut_ptr()),
                            p0: 0,
                            p1: w.panels,
                        };
                        gemm_task(Isa::Avx2(t), &task);
                        let same = got
                            .iter()
                            .zip(&want)
                            .all(|(a, b)| a.to_bits() == b.to_bits());
                        assert!(same, "n {n} k {k} m {m} {act:?} {kind}");
                    }
                }
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn amx_rows_do_not_depend_on_their_batch_and_match_the_reference() {
        let Some(t) = Amx::detect() else {
            return;
        };
        let pool = ThreadPool::new(2);
        let (n, k) = (200, 1024);
        let mut seed = 5;
        let x: Vec<f32> = (0..150 * k).map(|_| lcg(&mut seed) * 3.0).collect();
        let wb: Vec<u16> = (0..n * k)
            .map(|_| (lcg(&mut seed).to_bits() >> 16) as u16)
            .collect();
        let w = PackedMatrix::from_bf16_amx(t, &wb, n, k);
        let isa = Isa::detect();
        let run = |m: usize, row0: usize| {
            let mut out = vec![0.0; m * n];
            gemm(
                isa,
                &pool,
                &GemmArgs {
                    x: &x[row0 * k..],
                    m,
                    w: &w,
                    bias: None,
                    act: Act::Gelu,
                },
                &mut out,
            );
            out
        };
        let full = run(150, 0);
        let mut want = vec![0.0; 150 * n];
        gemm_reference(
            &GemmArgs {
                x: &x,
                m: 150,
                w: &w,
                bias: None,
                act: Act::Gelu,
            },
            &mut want,
        );
        // Two bf16 parts keep 16 significant bits of each input (relative error <= 2^-18):
        // the error is a few 1e-6 of the output scale, against ~1e-7 for f32 products.
        let err = full
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        let scale = want.iter().map(|v| v.abs()).fold(0.0, f32::max);
        assert!(
            err < 1e-5 * scale,
            "max abs error {err} at output scale {scale}"
        );
        for (m, row0) in [
            (1, 0),
            (1, 7),
            (3, 0),
            (3, 21),
            (5, 2),
            (12, 9),
            (24, 0),
            (70, 80),
        ] {
            let part = run(m, row0);
            assert_eq!(
                &full[row0 * n..(row0 + m) * n],
                &part[..],
                "m = {m}, row0 = {row0}"
            );
        }
    }
}

//! AVX512-BF16 GEMM for bf16 weights: activations rounded to bf16, `vdpbf16ps` products.
//!
//! `vdpbf16ps` multiplies 32 bf16 pairs per instruction into 16 f32 accumulators, twice the
//! multiply-adds of an f32 FMA, on weights that are bf16 already. The activations are rounded
//! to bf16 (round to nearest even, 8 significant bits, <= 2^-9 relative) once per GEMM; the
//! products of two bf16 values are exact in f32 and accumulate in f32. This is a looser
//! contract than the FMA and AMX kernels' (f32 activations, ~2^-18 on AMX): on the shipped
//! model's parity fixtures it moves the head logits by about 1e-2 (the figures and the val CD
//! it gives are in `docs/performance.md`), so it runs only where it was asked for or where it
//! is the best ISA of the CPU, and `MESHPAD_CPU_ISA=avx512` keeps the f32 contract on such a CPU.
//!
//! Weights are packed at load in the layout `vdpbf16ps` reads: for 32-column panel `p` and
//! input pair `q` (inputs `2q`, `2q + 1`), two 64-byte lines, one per 16-column half, each
//! holding for every column its two weights side by side. `k` is zero-padded to even. Each
//! row's activations are converted into bf16 pairs (one `u32` per pair) before the panels
//! are streamed, so the micro-kernel broadcasts one `u32` per row and pair.
//!
//! Every output is accumulated over the pairs in the same order whatever the row block or
//! the thread split, so a row's result does not depend on the batch (the property seeded
//! sampling relies on, as in `gemm.rs`).
#![allow(unsafe_code)]

use std::arch::x86_64::*;
use std::cell::RefCell;

use super::gemm::{finish_chunk, PanelTask};
use super::simd::{Avx512, LANES};

/// AVX-512 F/BW/DQ/VL + FMA + AVX512_BF16; a value proves the CPU has them.
#[derive(Debug, Clone, Copy)]
pub struct Avx512Bf16 {
    avx512: Avx512,
}

impl Avx512Bf16 {
    /// The token, if this CPU has AVX512_BF16 beside the AVX-512 set of [`Avx512`].
    pub fn detect() -> Option<Self> {
        let avx512 = Avx512::detect()?;
        is_x86_feature_detected!("avx512bf16").then_some(Self { avx512 })
    }

    /// The AVX-512 token it implies.
    pub fn avx512(self) -> Avx512 {
        self.avx512
    }
}

/// Input pairs of a row of `k` values.
fn pairs(k: usize) -> usize {
    k.div_ceil(2)
}

/// Row stride of the converted activations, in pairs: whole 16-pair vectors, so the
/// conversion stores full vectors (zeros past `k`).
fn pair_stride(k: usize) -> usize {
    pairs(k).div_ceil(16) * 16
}

/// Packs row-major bf16 `w[n * k]` into the `vdpbf16ps` layout (see the module docs).
pub(super) fn pack(w: &[u16], n: usize, k: usize) -> Vec<u16> {
    let panels = n.div_ceil(LANES);
    let kq = pairs(k);
    let mut data = vec![0u16; panels * kq * 2 * 32];
    for (row, wr) in w.chunks_exact(k.max(1)).take(n).enumerate() {
        for (kk, &v) in wr.iter().enumerate() {
            data[index(kq, row, kk)] = v;
        }
    }
    data
}

/// Where weight `(row, col)` lies in a packed matrix with `kq` input pairs.
fn index(kq: usize, row: usize, col: usize) -> usize {
    let (p, c) = (row / LANES, row % LANES);
    let (h, c) = (c / 16, c % 16);
    let (q, e) = (col / 2, col % 2);
    ((p * kq + q) * 2 + h) * 32 + c * 2 + e
}

/// Weight `(row, col)` of a packed matrix.
pub(super) fn get(data: &[u16], k: usize, row: usize, col: usize) -> u16 {
    data[index(pairs(k), row, col)]
}

/// One task of the bf16 dot-product GEMM; its weights are [`pack`]ed.
pub(super) type DpTask<'a> = PanelTask<'a, &'a [u16]>;

thread_local! {
    /// Per-thread bf16 pairs of the current GEMM's rows.
    static PAIRS: RefCell<Vec<u32>> = const { RefCell::new(Vec::new()) };
}

/// Runs one task. Panics only on inconsistent sizes (checked by `gemm::gemm`).
pub(super) fn run(t: Avx512Bf16, task: &DpTask<'_>) {
    assert!(task.x.len() >= task.m * task.k);
    assert!(task.w.len() >= task.p1 * pairs(task.k) * 64);
    assert!(task.bias.is_none_or(|b| b.len() >= task.n));
    PAIRS.with(|buf| {
        let mut buf = buf.borrow_mut();
        let need = task.m * pair_stride(task.k);
        if buf.len() < need {
            buf.resize(need, 0);
        }
        // SAFETY: the token proves AVX-512 and AVX512_BF16; the sizes were checked above and
        // the buffer holds `need` pairs.
        unsafe { run_inner(t, task, &mut buf[..need]) }
    });
}

/// # Safety
/// The CPU has AVX-512 and AVX512_BF16; `x`, `w` and `bias` are as large as `task` says and
/// `pairs` holds `m * pair_stride(k)` values.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512bf16,fma")]
unsafe fn run_inner(t: Avx512Bf16, task: &DpTask<'_>, pairs_buf: &mut [u32]) {
    let (m, k) = (task.m, task.k);
    let stride = pair_stride(k);
    for r in 0..m {
        let src = &task.x[r * k..(r + 1) * k];
        let dst = &mut pairs_buf[r * stride..(r + 1) * stride];
        let mut kk = 0;
        while kk < 2 * stride {
            let mask = |at: usize| -> u16 {
                let valid = k.saturating_sub(at).min(16);
                if valid >= 16 {
                    0xFFFF
                } else {
                    (1u16 << valid) - 1
                }
            };
            // SAFETY: only lanes inside `src` are read (masked loads); the rest are zero.
            let (lo, hi) = unsafe {
                (
                    _mm512_maskz_loadu_ps(mask(kk), src.as_ptr().wrapping_add(kk)),
                    _mm512_maskz_loadu_ps(mask(kk + 16), src.as_ptr().wrapping_add(kk + 16)),
                )
            };
            // 32 values in order: value 2q in the low half of pair q.
            let bf = _mm512_cvtne2ps_pbh(hi, lo);
            // SAFETY: `dst` holds 16 pairs from kk / 2 (the stride is whole vectors).
            unsafe {
                _mm512_storeu_si512(
                    dst.as_mut_ptr().add(kk / 2).cast(),
                    std::mem::transmute::<__m512bh, __m512i>(bf),
                )
            };
            kk += 32;
        }
    }
    let x = &pairs_buf[..];
    let mut p = task.p0;
    while p < task.p1 {
        let left = task.p1 - p;
        // One to three rows take several panels at a time so that at least eight
        // accumulator chains hide the dot product's latency.
        let np = if m == 1 && left >= 4 {
            4
        } else if m <= 3 && left >= 2 {
            2
        } else {
            1
        };
        let mut row = 0;
        while row < m {
            if np == 1 && m - row >= 12 {
                // SAFETY: rows row..row + 12 <= m and panel p < p1 lie inside the task, and
                // the buffers are as large as this function's caller guarantees.
                unsafe { block::<12, 1>(t, task, x, row, p) };
                row += 12;
                continue;
            }
            let mr = (m - row).min(8);
            // SAFETY: every block's rows (at most mr, or 3 with two panels, 1 with four) and
            // panels (np <= p1 - p) lie inside the task; the buffers are as large as this
            // function's caller guarantees.
            unsafe {
                match (np, mr) {
                    (4, _) => block::<1, 4>(t, task, x, row, p),
                    (2, 1) => block::<1, 2>(t, task, x, row, p),
                    (2, 2) => block::<2, 2>(t, task, x, row, p),
                    (2, _) => block::<3, 2>(t, task, x, row, p),
                    (_, 1) => block::<1, 1>(t, task, x, row, p),
                    (_, 2) => block::<2, 1>(t, task, x, row, p),
                    (_, 3) => block::<3, 1>(t, task, x, row, p),
                    (_, 4) => block::<4, 1>(t, task, x, row, p),
                    (_, 5) => block::<5, 1>(t, task, x, row, p),
                    (_, 6) => block::<6, 1>(t, task, x, row, p),
                    (_, 7) => block::<7, 1>(t, task, x, row, p),
                    _ => block::<8, 1>(t, task, x, row, p),
                }
            }
            row += match np {
                4 => 1,
                2 => mr.min(3),
                _ => mr,
            };
        }
        p += np;
    }
}

/// One `MR x (NP panels)` output block: the micro-kernel and its epilogue.
///
/// # Safety
/// As [`run_inner`]; `row + MR <= m` and `panel + NP <= p1`.
#[inline]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512bf16,fma")]
unsafe fn block<const MR: usize, const NP: usize>(
    t: Avx512Bf16,
    task: &DpTask<'_>,
    x: &[u32],
    row: usize,
    panel: usize,
) {
    let s = t.avx512;
    let (n, k) = (task.n, task.k);
    let (kq, stride) = (pairs(k), pair_stride(k));
    let mut acc = [[[_mm512_setzero_ps(); 2]; NP]; MR];
    let wp = task.w.as_ptr();
    let xp = x.as_ptr();
    for q in 0..kq {
        let mut wv = [[_mm512_setzero_ps(); 2]; NP];
        for (j, halves) in wv.iter_mut().enumerate() {
            for (h, v) in halves.iter_mut().enumerate() {
                // SAFETY: panel + j < p1 and q < kq: the 64-byte line at
                // ((panel + j) * kq + q) * 2 + h lies inside the packed data.
                *v = unsafe {
                    _mm512_castsi512_ps(_mm512_loadu_si512(
                        wp.add((((panel + j) * kq + q) * 2 + h) * 32).cast(),
                    ))
                };
            }
        }
        for (r, acc_r) in acc.iter_mut().enumerate() {
            // SAFETY: row + r < m and q < kq <= stride, inside the converted rows.
            let pair = unsafe { *xp.add((row + r) * stride + q) };
            let xv: __m512bh =
                // SAFETY: a plain reinterpretation of 32 bf16 bit patterns.
                unsafe { std::mem::transmute(_mm512_set1_epi32(pair as i32)) };
            for j in 0..NP {
                for h in 0..2 {
                    // SAFETY: as above, 32 bf16 bit patterns.
                    let wb: __m512bh = unsafe { std::mem::transmute(wv[j][h]) };
                    acc_r[j][h] = _mm512_dpbf16_ps(acc_r[j][h], xv, wb);
                }
            }
        }
    }
    for (r, acc_r) in acc.iter().enumerate() {
        for (j, &v) in acc_r.iter().enumerate() {
            let c0 = (panel + j) * LANES;
            let valid = n.saturating_sub(c0).min(LANES);
            if valid == 0 {
                continue;
            }
            // SAFETY: row + r < m and c0 + valid <= n, inside out (m * n values) and the bias
            // (checked in `run`); this task owns the columns of panels p0..p1.
            unsafe {
                let o = task.out.add((row + r) * n + c0);
                finish_chunk(s, v, task.bias, task.act, c0, valid, o);
            }
        }
    }
}

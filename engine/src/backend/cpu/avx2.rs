//! The GEMM micro-kernel for AVX2 + FMA, sized for its sixteen 256-bit registers.
//!
//! The generic kernel in `gemm.rs` works on 32-lane vectors, four AVX2 registers each: a
//! row block of two already takes eight accumulators plus four weight registers, so on AVX2
//! it streams the weights once per two rows and widens each bf16 value once per two rows.
//! This kernel works on 16-column groups (half a panel, two registers) instead: up to six
//! rows share one load and widening of a group's weights (12 accumulators, 2 weight
//! registers, 1 broadcast), and a single row takes four groups at once to keep eight
//! independent FMA chains in flight.
//!
//! A group is one half of a panel's 32-value slot row, so it reads the packed layout
//! `gemm.rs` builds without repacking: in f32, half `h` of panel `p` is columns
//! `32p + 16h .. +16`; in bf16 (slot `2i` holds column `i`, slot `2i + 1` column `16 + i`)
//! the 16 slots of half `h` are columns `32p + 8h .. +8` (one shift) and `32p + 16 + 8h ..
//! +8` (one mask).
//!
//! Every output is one FMA chain over `k` in order, exactly as in the generic kernel, so
//! the results are bit-identical to it and a row's result does not depend on the rows
//! that share its block (the batch-independence guarantee of `gemm.rs`).
#![allow(unsafe_code)]
// Index loops over the register arrays (rows x groups) read like the math and unroll.
#![allow(clippy::needless_range_loop)]

use std::arch::x86_64::*;

use super::gemm::{Act, PanelTask};
use super::simd::{Avx2, Simd, LANES};

/// Columns of one group.
const GROUP: usize = 16;
/// Largest row block (12 accumulators).
const MR_MAX: usize = 6;

/// Packed weights of one matrix, as `gemm.rs` lays them out.
#[derive(Debug, Clone, Copy)]
pub(super) enum Weights<'a> {
    /// f32 panels.
    F32(&'a [f32]),
    /// Interleaved bf16 panels.
    Bf16(&'a [u16]),
}

/// One task of the AVX2 GEMM.
pub(super) type Avx2Task<'a> = PanelTask<'a, Weights<'a>>;

/// Runs one task. Crate-internal: `out` is a raw pointer the caller (`gemm`) vouches for.
///
/// # Panics
/// If `x`, the weights or the bias are shorter than the sizes say (the caller checks).
pub(super) fn run(t: Avx2, task: &Avx2Task<'_>) {
    let panels = task.n.div_ceil(LANES);
    let need_w = panels * task.k * LANES;
    let w_len = match task.w {
        Weights::F32(w) => w.len(),
        Weights::Bf16(w) => w.len(),
    };
    assert!(
        task.x.len() >= task.m * task.k
            && w_len >= need_w
            && task.p1 <= panels
            && task.bias.is_none_or(|b| b.len() >= task.n),
        "avx2 gemm: buffer too small"
    );
    // SAFETY: the `Avx2` token proves the CPU has AVX2, FMA and F16C; sizes checked above.
    unsafe { run_inner(t, task) }
}

#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn run_inner(t: Avx2, task: &Avx2Task<'_>) {
    // SAFETY: forwarded contract (sizes checked by `run`, features by the token).
    unsafe {
        match task.w {
            Weights::F32(w) => groups::<f32>(task, w),
            Weights::Bf16(w) => groups::<u16>(task, w),
        }
    }
    if task.act == Act::Gelu {
        // GELU over the finished columns, a panel (32 lanes) at a time: the same vector
        // GELU as the generic kernel's epilogue, so the results stay bit-identical.
        for r in 0..task.m {
            for p in task.p0..task.p1 {
                let c0 = p * LANES;
                let valid = (task.n - c0).min(LANES);
                // SAFETY: r < m and c0 + valid <= n, inside out (m * n values), in this
                // task's columns.
                unsafe {
                    let o = task.out.add(r * task.n + c0);
                    let v = t.gelu(t.load_partial(o, valid));
                    t.store_partial(o, v, valid);
                }
            }
        }
    }
}

/// Every group of the task's panels, in row blocks.
///
/// # Safety
/// As [`run_inner`]; `w` is the task's packed weights.
#[inline(always)]
unsafe fn groups<E: GroupElem>(task: &Avx2Task<'_>, w: &[E]) {
    let (g0, g1) = (2 * task.p0, 2 * task.p1);
    let mut g = g0;
    while g < g1 {
        let left = g1 - g;
        // One row has only two FMA chains per group: take four groups for eight; three
        // rows take two groups for twelve.
        let span = match task.m {
            1 => left.min(4),
            3 => left.min(2),
            _ => 1,
        };
        let mut row = 0;
        while row < task.m {
            let mr = (task.m - row).min(MR_MAX);
            // SAFETY: rows row..row + mr <= m and groups g..g + span <= 2 * panels.
            unsafe {
                match (span, mr) {
                    (4, _) => block::<E, 1, 4>(task, w, row, g),
                    (3, _) => block::<E, 1, 3>(task, w, row, g),
                    (2, 3) => block::<E, 3, 2>(task, w, row, g),
                    (2, _) => block::<E, 1, 2>(task, w, row, g),
                    (_, 1) => block::<E, 1, 1>(task, w, row, g),
                    (_, 2) => block::<E, 2, 1>(task, w, row, g),
                    (_, 3) => block::<E, 3, 1>(task, w, row, g),
                    (_, 4) => block::<E, 4, 1>(task, w, row, g),
                    (_, 5) => block::<E, 5, 1>(task, w, row, g),
                    _ => block::<E, 6, 1>(task, w, row, g),
                }
            }
            row += match (span, mr) {
                (2, 3) => 3,
                (1, _) => mr,
                _ => 1,
            };
        }
        g += span;
    }
}

/// A packed weight type: how a group's 16 values load and which columns they are.
trait GroupElem: Copy {
    /// Loads the 16 values at `p` as two 8-lane vectors.
    ///
    /// # Safety
    /// `p` is valid for reading 16 values, and the CPU has AVX2.
    unsafe fn load(p: *const Self) -> [__m256; 2];

    /// The first output columns of the two vectors of group `g`.
    fn columns(g: usize) -> [usize; 2];
}

impl GroupElem for f32 {
    #[inline(always)]
    unsafe fn load(p: *const Self) -> [__m256; 2] {
        // SAFETY: forwarded contract.
        unsafe { [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))] }
    }

    #[inline(always)]
    fn columns(g: usize) -> [usize; 2] {
        let (p, h) = (g / 2, g % 2);
        [LANES * p + GROUP * h, LANES * p + GROUP * h + 8]
    }
}

impl GroupElem for u16 {
    #[inline(always)]
    unsafe fn load(p: *const Self) -> [__m256; 2] {
        // SAFETY: forwarded contract.
        unsafe {
            let a = _mm256_loadu_si256(p.cast());
            let mask = _mm256_set1_epi32(0xFFFF_0000_u32 as i32);
            [
                _mm256_castsi256_ps(_mm256_slli_epi32::<16>(a)),
                _mm256_castsi256_ps(_mm256_and_si256(a, mask)),
            ]
        }
    }

    #[inline(always)]
    fn columns(g: usize) -> [usize; 2] {
        let (p, h) = (g / 2, g % 2);
        [LANES * p + 8 * h, LANES * p + 16 + 8 * h]
    }
}

/// `p`, through an empty `asm!` the optimiser cannot see into, so loads through it are not
/// merged with loads through `p`.
#[inline(always)]
// The asm only passes the pointer's value through a register; it never dereferences it.
#[allow(clippy::pointers_in_nomem_asm_block)]
fn opaque(mut p: *const f32) -> *const f32 {
    // SAFETY: the asm is empty: it reads and writes only the register holding `p`.
    unsafe { std::arch::asm!("/* {0} */", inout(reg) p, options(pure, nomem, nostack)) };
    p
}

/// `MR` rows from `row` times `G` groups from `g`: the k loop and the bias epilogue.
///
/// # Safety
/// `row + MR <= m`, `g + G <= 2 * panels`, sizes checked by `run`, and the CPU has AVX2+FMA.
#[inline(always)]
unsafe fn block<E: GroupElem, const MR: usize, const G: usize>(
    t: &Avx2Task<'_>,
    w: &[E],
    row: usize,
    g: usize,
) {
    let (n, k) = (t.n, t.k);
    // SAFETY: (the whole body) every pointer below is inside `x` (m * k), the weights or
    // `out` (m * n), by the contract above; this task owns the columns of its groups.
    unsafe {
        let mut acc = [[[_mm256_setzero_ps(); 2]; G]; MR];
        let x = t.x.as_ptr().add(row * k);
        for kk in 0..k {
            for j in 0..G {
                let (p, h) = ((g + j) / 2, (g + j) % 2);
                let wv = E::load(w.as_ptr().add((p * k + kk) * LANES + GROUP * h));
                // Several rows over several groups would keep every row's broadcast live
                // (LLVM merges the repeated loads): with 12 accumulators that is more than
                // 16 registers. Hiding the pointer from the optimiser makes each group
                // broadcast again, from L1.
                let xr = if MR > 1 && j > 0 { opaque(x) } else { x };
                for r in 0..MR {
                    let b = _mm256_broadcast_ss(&*xr.add(r * k + kk));
                    acc[r][j][0] = _mm256_fmadd_ps(b, wv[0], acc[r][j][0]);
                    acc[r][j][1] = _mm256_fmadd_ps(b, wv[1], acc[r][j][1]);
                }
            }
        }
        for j in 0..G {
            for (half, c0) in E::columns(g + j).into_iter().enumerate() {
                let valid = n.saturating_sub(c0).min(8);
                if valid == 0 {
                    continue;
                }
                let bias = t.bias.map(|b| {
                    let mut tmp = [0.0f32; 8];
                    tmp[..valid].copy_from_slice(&b[c0..c0 + valid]);
                    _mm256_loadu_ps(tmp.as_ptr())
                });
                for r in 0..MR {
                    let v = match bias {
                        Some(b) => _mm256_add_ps(acc[r][j][half], b),
                        None => acc[r][j][half],
                    };
                    let o = t.out.add((row + r) * n + c0);
                    if valid == 8 {
                        _mm256_storeu_ps(o, v);
                    } else {
                        let mut tmp = [0.0f32; 8];
                        _mm256_storeu_ps(tmp.as_mut_ptr(), v);
                        std::ptr::copy_nonoverlapping(tmp.as_ptr(), o, valid);
                    }
                }
            }
        }
    }
}

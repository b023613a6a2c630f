//! AMX-BF16 GEMM for bf16 weights with f32 activations, accurate to about 2^-18.
//!
//! Each f32 activation `x` is split into two bf16 parts, `hi = bf16(x)` and
//! `lo = bf16(x - hi)` (round to nearest even): `hi + lo` keeps 16 significant bits, so it
//! differs from `x` by at most 2^-18 relative (the weights are bf16 already, so they are
//! exact). The parts go in as separate rows of the AMX `A` tile, and `tdpbf16ps` multiplies
//! both by the same weight tile: the products `w * part` are exact in f32 and accumulate in
//! f32. A row's output is `hi_acc + lo_acc` of its two accumulator rows. On the shipped
//! model this moves the head logits by ~1e-6 at most (the parity tolerance is 1e-4).
//!
//! The arithmetic of a row depends only on that row, the weights and `k`: every row count
//! uses this kernel and accumulates over `k` in the same order, whatever tile it shares, so
//! decode results (and sampled tokens) do not depend on the batch. Tile rows cost about one
//! cycle each, so the two parts of a 3-row vertex step are one 6-row tile, a 12-row batch
//! part is 24 rows in two tiles, and a decode GEMM stays bound by streaming the weights
//! rather than by arithmetic (the FMA kernel is arithmetic-bound from ~6 rows up).
//!
//! Weights are packed at load in the VNNI layout `tdpbf16ps` reads: for 32-column panel
//! `p` and 32-value slice `kb` of `k`, two 1 KiB tiles (column halves) of 16 rows (pairs of
//! `k`) by 16 columns by 2 values. `k` and `n` are zero-padded. The activations' parts are
//! packed tile by tile too, so every tile load reads 1 KiB in a row.
//!
//! The tile instructions are emitted with `asm!` (the AMX intrinsics are not stable); Linux
//! needs `arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)` once per process before the
//! first tile instruction, which [`Amx::detect`] does.
#![allow(unsafe_code)]

use std::arch::asm;
use std::arch::x86_64::*;
use std::cell::RefCell;
use std::sync::OnceLock;

use super::gemm::{Act, PanelTask};
use super::simd::{Avx512, Simd, LANES};

/// Data rows per tile block: their two parts fill at most two 16-row tiles.
const MAX_BLOCK: usize = 16;
/// Rows split into the part buffer at once (the weights are streamed once per such group).
const SUPER_ROWS: usize = 64;
/// Weight slices (2 KiB each) prefetched ahead of the one being multiplied.
const PREFETCH: usize = 4;

/// AMX-TILE + AMX-BF16 with the OS permission granted, plus AVX-512; a value proves both.
#[derive(Debug, Clone, Copy)]
pub struct Amx {
    avx512: Avx512,
}

impl Amx {
    /// The token, if the CPU has AMX-BF16 and AVX-512 and Linux grants the tile state.
    /// `MESHPAD_NO_AMX=1` turns it off (for comparisons).
    pub fn detect() -> Option<Self> {
        static OK: OnceLock<bool> = OnceLock::new();
        let ok = *OK.get_or_init(|| {
            std::env::var_os("MESHPAD_NO_AMX").is_none_or(|v| v.is_empty() || v == "0")
                && cpu_has_amx_bf16()
                && request_tile_permission()
        });
        let avx512 = Avx512::detect()?;
        ok.then_some(Self { avx512 })
    }

    /// The AVX-512 token it implies.
    pub fn avx512(self) -> Avx512 {
        self.avx512
    }
}

fn cpu_has_amx_bf16() -> bool {
    // cpuid is safe on x86_64; leaf 7 exists when the max leaf is >= 7.
    if __cpuid(0).eax < 7 {
        return false;
    }
    let edx = __cpuid_count(7, 0).edx;
    // EDX bit 22: AMX-BF16, bit 24: AMX-TILE.
    edx & (1 << 22) != 0 && edx & (1 << 24) != 0
}

#[cfg(target_os = "linux")]
fn request_tile_permission() -> bool {
    const SYS_ARCH_PRCTL: i64 = 158;
    const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
    const XFEATURE_XTILEDATA: i64 = 18;
    let ret: i64;
    // SAFETY: the arch_prctl system call with these arguments only changes this process's
    // permitted xstate features; it reads and writes no user memory. `syscall` clobbers rcx
    // and r11, declared below.
    unsafe {
        asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack),
        );
    }
    ret == 0
}

#[cfg(not(target_os = "linux"))]
fn request_tile_permission() -> bool {
    false
}

/// Tiles per `k` slice.
fn k_blocks(k: usize) -> usize {
    k.div_ceil(32)
}

/// Packs row-major bf16 `w[n * k]` into the tile layout (see the module docs).
pub(super) fn pack(w: &[u16], n: usize, k: usize) -> Vec<u16> {
    let panels = n.div_ceil(LANES);
    let kb_n = k_blocks(k);
    let mut data = vec![0u16; panels * kb_n * 2 * 512];
    for (row, wr) in w.chunks_exact(k.max(1)).take(n).enumerate() {
        let (p, c) = (row / LANES, row % LANES);
        let (h, c) = (c / 16, c % 16);
        for (kk, &v) in wr.iter().enumerate() {
            let (kb, i, e) = (kk / 32, (kk % 32) / 2, kk % 2);
            data[((p * kb_n + kb) * 2 + h) * 512 + i * 32 + c * 2 + e] = v;
        }
    }
    data
}

/// Weight `(row, col)` of a packed matrix.
pub(super) fn get(data: &[u16], k: usize, row: usize, col: usize) -> u16 {
    let kb_n = k_blocks(k);
    let (p, c) = (row / LANES, row % LANES);
    let (h, c) = (c / 16, c % 16);
    let (kb, i, e) = (col / 32, (col % 32) / 2, col % 2);
    data[((p * kb_n + kb) * 2 + h) * 512 + i * 32 + c * 2 + e]
}

/// One task of the AMX GEMM; its weights are [`pack`]ed.
pub(super) type AmxTask<'a> = PanelTask<'a, &'a [u16]>;

thread_local! {
    /// Per-thread bf16 part rows of the current row group.
    static PARTS: RefCell<Vec<u16>> = const { RefCell::new(Vec::new()) };
}

/// Runs one task. Panics only on inconsistent sizes (checked by `gemm::gemm`).
pub(super) fn run(t: Amx, task: &AmxTask<'_>) {
    assert!(task.x.len() >= task.m * task.k && task.w.len() >= k_blocks(task.k) * 1024 * task.p1);
    assert!(task.bias.is_none_or(|b| b.len() >= task.n));
    PARTS.with(|parts| {
        let mut parts = parts.borrow_mut();
        let need = 2 * SUPER_ROWS.min(task.m).div_ceil(MAX_BLOCK) * k_blocks(task.k) * 512;
        if parts.len() < need {
            parts.resize(need, 0);
        }
        // SAFETY: the token proves AMX-BF16 (with the tile permission) and AVX-512; the
        // buffer holds `need` values and the sizes were checked above.
        unsafe { run_inner(t, task, &mut parts) }
    });
}

/// The 64-byte tile configuration. Two part tiles: accumulators 0-1 (first part tile, two
/// column halves) and 2-3 (second part tile), part tiles 4-5, weight tiles 6-7 (the two
/// halves). One part tile (up to 8 data rows, every batch-1 decode GEMM): accumulators 0-1,
/// and two sets of operands, part tile 4 with weight tiles 6-7 and part tile 5 with weight
/// tiles 2-3, so that loading slice `kb + 1` overlaps the products of slice `kb`.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

impl TileConfig {
    fn for_rows(part_rows: usize) -> Self {
        let first = part_rows.min(16);
        let second = part_rows.saturating_sub(16);
        let rows = if second == 0 {
            [first, first, 16, 16, first, first, 16, 16]
        } else {
            [first, first, second, second, first, second, 16, 16]
        };
        let mut c = [0u8; 64];
        c[0] = 1; // palette 1
        for (t, &r) in rows.iter().enumerate() {
            if r > 0 {
                c[16 + 2 * t] = 64; // bytes per row
                c[48 + t] = r as u8;
            }
        }
        Self(c)
    }
}

/// Splits rows `x[r * k ..][.. k]` into bf16 parts, packed tile by tile: block
/// `(base, b, t0)` has part rows `pr = part * b + r` (`r < b`) in tiles `t0 + pr / 16`, and
/// tile `t`'s 32-value slice `kb` is 16 rows of 64 bytes at `(t * kb_n + kb) * 512`, so every
/// tile load reads 1 KiB in a row. Zero-padded past `k`.
///
/// # Safety
/// AVX-512F is available; `out` holds the tiles of every block.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,fma")]
unsafe fn split_rows(x: &[f32], k: usize, kb_n: usize, blocks: &[Block], out: &mut [u16]) {
    let kp = kb_n * 32;
    for bl in blocks {
        for r in 0..bl.b {
            let src = &x[(bl.base + r) * k..(bl.base + r + 1) * k];
            let row = |part: usize| {
                let pr = part * bl.b + r;
                (bl.t0 + pr / 16) * kb_n * 512 + (pr % 16) * 32
            };
            let (o_hi, o_lo) = (row(0), row(1));
            let mut kk = 0;
            while kk < kp {
                let valid = k.saturating_sub(kk).min(16);
                let lanes: u16 = if valid >= 16 {
                    0xFFFF
                } else {
                    (1u16 << valid) - 1
                };
                // SAFETY: only the `valid` lanes inside `src` are read (masked load).
                let v = unsafe { _mm512_maskz_loadu_ps(lanes, src.as_ptr().wrapping_add(kk)) };
                let hi = round_bf16(v);
                let r1 = _mm512_sub_ps(v, _mm512_castsi512_ps(hi));
                let lo = round_bf16(r1);
                let at = (kk / 32) * 512 + kk % 32;
                for (o, part) in [(o_hi, hi), (o_lo, lo)] {
                    let packed = _mm512_cvtepi32_epi16(_mm512_srli_epi32::<16>(part));
                    let dst = &mut out[o + at..o + at + 16];
                    // SAFETY: `dst` is 16 u16 = 32 writable bytes.
                    unsafe { _mm256_storeu_si256(dst.as_mut_ptr().cast(), packed) };
                }
                kk += 16;
            }
        }
    }
}

/// `v` rounded to the nearest bf16 (ties to even), as f32 bit patterns with zero low halves.
#[inline]
#[target_feature(enable = "avx512f")]
fn round_bf16(v: __m512) -> __m512i {
    let b = _mm512_castps_si512(v);
    let lsb = _mm512_and_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(1));
    let r = _mm512_add_epi32(_mm512_add_epi32(b, _mm512_set1_epi32(0x7FFF)), lsb);
    _mm512_and_si512(r, _mm512_set1_epi32(0xFFFF_0000_u32 as i32))
}

/// Rows `base..base + b` of a row group, whose part tiles start at tile `t0`.
#[derive(Clone, Copy, Default)]
struct Block {
    base: usize,
    b: usize,
    t0: usize,
}

/// # Safety
/// The CPU has AMX-BF16 with the tile permission granted and AVX-512; `parts` holds
/// the part tiles of one row group (see `run`); `x`, `w`, `bias` are as large as `task` says.
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,fma")]
unsafe fn run_inner(t: Amx, task: &AmxTask<'_>, parts: &mut [u16]) {
    let s = t.avx512;
    let (m, n, k) = (task.m, task.n, task.k);
    let kb_n = k_blocks(k);
    // Accumulator rows of one block, two 16-column halves side by side (row stride 128 B).
    let mut cbuf = Aligned([[0.0f32; LANES]; 32]);
    let mut blocks = [Block::default(); SUPER_ROWS / MAX_BLOCK];
    let mut configured = 0usize;
    let mut g0 = 0;
    while g0 < m {
        let g = (m - g0).min(SUPER_ROWS);
        // Balanced blocks of at most 16 rows: a 12- or 24-row batch has one configuration.
        let nb = g.div_ceil(MAX_BLOCK);
        let per = g.div_ceil(nb);
        let mut nblocks = 0;
        let (mut r, mut t0) = (0, 0);
        while r < g {
            let b = per.min(g - r);
            blocks[nblocks] = Block { base: r, b, t0 };
            nblocks += 1;
            r += b;
            t0 += (2 * b).div_ceil(16);
        }
        // SAFETY: AVX-512 is available (token); `parts` holds 2 * ceil(g / 16) >= t0 tiles.
        unsafe { split_rows(&task.x[g0 * k..], k, kb_n, &blocks[..nblocks], parts) };
        for p in task.p0..task.p1 {
            for &Block { base, b, t0 } in &blocks[..nblocks] {
                let part_rows = 2 * b;
                let tiles = part_rows.div_ceil(16);
                if configured != part_rows {
                    let cfg = TileConfig::for_rows(part_rows);
                    // SAFETY: a valid palette-1 configuration (rows <= 16, 64 bytes per row).
                    unsafe { asm!("ldtilecfg [{}]", in(reg) cfg.0.as_ptr(), options(nostack)) };
                    configured = part_rows;
                }
                let a0 = parts.as_ptr().wrapping_add(t0 * kb_n * 512);
                let a_tile = kb_n * 512;
                if tiles == 1 {
                    // SAFETY: the single-tile configuration (`for_rows(part_rows <= 16)`) shapes
                    // tmm4/tmm5 as part tiles and tmm2/3, tmm6/7 as weight tiles; every load
                    // reads slice kb < kb_n (the `nx < kb_n` guards) of this block's part tile
                    // inside `parts` or of panel p < p1 inside `w`; the store writes 16 rows
                    // of 128 bytes inside `cbuf`; prefetches never fault.
                    unsafe {
                        asm!("tilezero tmm0", "tilezero tmm1", options(nostack));
                        let wb = task.w.as_ptr().add(p * kb_n * 1024);
                        let s64 = 64usize;
                        // Two register sets, even slices (A tmm4, B tmm6/tmm7) and odd ones
                        // (A tmm5, B tmm2/tmm3): the loads of slice kb + 2 wait only for the
                        // products of slice kb, not for those of kb + 1. Accumulation order
                        // over kb is unchanged.
                        asm!("tileloadd tmm6, [{w} + {s}]", "tileloadd tmm7, [{w2} + {s}]", "tileloadd tmm4, [{a} + {s}]",
                            w = in(reg) wb, w2 = in(reg) wb.add(512), a = in(reg) a0, s = in(reg) s64, options(nostack));
                        if kb_n > 1 {
                            asm!("tileloadd tmm2, [{w} + {s}]", "tileloadd tmm3, [{w2} + {s}]", "tileloadd tmm5, [{a} + {s}]",
                                w = in(reg) wb.add(1024), w2 = in(reg) wb.add(1536), a = in(reg) a0.add(512), s = in(reg) s64, options(nostack));
                        }
                        for kb in 0..kb_n {
                            let ahead = wb.wrapping_add((kb + PREFETCH) * 1024).cast::<i8>();
                            for line in 0..32 {
                                _mm_prefetch::<_MM_HINT_T0>(ahead.wrapping_add(64 * line));
                            }
                            let nx = kb + 2;
                            let wt = wb.wrapping_add(nx * 1024);
                            let at = a0.wrapping_add(nx * 512);
                            if kb % 2 == 0 {
                                asm!(
                                    "tdpbf16ps tmm0, tmm4, tmm6",
                                    "tdpbf16ps tmm1, tmm4, tmm7",
                                    options(nostack)
                                );
                                if nx < kb_n {
                                    asm!("tileloadd tmm6, [{w} + {s}]", "tileloadd tmm7, [{w2} + {s}]", "tileloadd tmm4, [{a} + {s}]",
                                        w = in(reg) wt, w2 = in(reg) wt.add(512), a = in(reg) at, s = in(reg) s64, options(nostack));
                                }
                            } else {
                                asm!(
                                    "tdpbf16ps tmm0, tmm5, tmm2",
                                    "tdpbf16ps tmm1, tmm5, tmm3",
                                    options(nostack)
                                );
                                if nx < kb_n {
                                    asm!("tileloadd tmm2, [{w} + {s}]", "tileloadd tmm3, [{w2} + {s}]", "tileloadd tmm5, [{a} + {s}]",
                                        w = in(reg) wt, w2 = in(reg) wt.add(512), a = in(reg) at, s = in(reg) s64, options(nostack));
                                }
                            }
                        }
                        let c = cbuf.0.as_mut_ptr().cast::<f32>();
                        asm!("tilestored [{c} + {s}], tmm0", "tilestored [{c1} + {s}], tmm1",
                            c = in(reg) c, c1 = in(reg) c.add(16), s = in(reg) LANES * 4, options(nostack));
                    }
                } else {
                    // SAFETY: (all tile asm below) tiles were configured above for `part_rows`
                    // rows; every tileloadd reads rows x 64 contiguous bytes inside `parts` (tile
                    // t0 + j, j < tiles, slice kb < kb_n, of this block) or inside `w` (tiles
                    // (p, kb, 0..2) of the packed panels, p < p1 <= panels); the tilestored
                    // writes rows x 64 bytes inside `cbuf` (32 rows of 128 bytes). Prefetches
                    // do not fault, and their addresses are computed with wrapping arithmetic.
                    unsafe {
                        // Two part tiles (9-16 data rows): four accumulators, one operand set.
                        asm!(
                            "tilezero tmm0",
                            "tilezero tmm1",
                            "tilezero tmm2",
                            "tilezero tmm3",
                            options(nostack)
                        );
                        let wb = task.w.as_ptr().add(p * kb_n * 1024);
                        for kb in 0..kb_n {
                            let wt = wb.add(kb * 1024);
                            let ahead = wt.wrapping_add(PREFETCH * 1024).cast::<i8>();
                            for line in 0..32 {
                                _mm_prefetch::<_MM_HINT_T0>(ahead.wrapping_add(64 * line));
                            }
                            let at = a0.add(kb * 512);
                            asm!(
                                "tileloadd tmm6, [{w} + {s}]",
                                "tileloadd tmm7, [{w2} + {s}]",
                                "tileloadd tmm4, [{a} + {s}]",
                                "tdpbf16ps tmm0, tmm4, tmm6",
                                "tdpbf16ps tmm1, tmm4, tmm7",
                                "tileloadd tmm5, [{a2} + {s}]",
                                "tdpbf16ps tmm2, tmm5, tmm6",
                                "tdpbf16ps tmm3, tmm5, tmm7",
                                w = in(reg) wt,
                                w2 = in(reg) wt.add(512),
                                a = in(reg) at,
                                a2 = in(reg) at.add(a_tile),
                                s = in(reg) 64usize,
                                options(nostack),
                            );
                        }
                        let c = cbuf.0.as_mut_ptr().cast::<f32>();
                        let cs = LANES * 4;
                        asm!(
                            "tilestored [{c} + {s}], tmm0",
                            "tilestored [{c1} + {s}], tmm1",
                            "tilestored [{c2} + {s}], tmm2",
                            "tilestored [{c3} + {s}], tmm3",
                            c = in(reg) c,
                            c1 = in(reg) c.add(16),
                            c2 = in(reg) c.add(16 * LANES),
                            c3 = in(reg) c.add(16 * LANES + 16),
                            s = in(reg) cs,
                            options(nostack),
                        );
                    }
                }
                let c0 = p * LANES;
                let valid = n.saturating_sub(c0).min(LANES);
                for r in 0..b {
                    // SAFETY: rows r and b + r < 2b <= 32 of `cbuf`, 32 values each.
                    let mut v = unsafe {
                        let hi = s.load(cbuf.0[r].as_ptr());
                        let lo = s.load(cbuf.0[b + r].as_ptr());
                        s.add(hi, lo)
                    };
                    if let Some(bias) = task.bias {
                        // SAFETY: c0 + valid <= n <= bias length (checked in `run`).
                        let bv = unsafe { s.load_partial(bias.as_ptr().add(c0), valid) };
                        v = s.add(v, bv);
                    }
                    if task.act == Act::Gelu {
                        v = s.gelu(v);
                    }
                    // SAFETY: row g0 + base + r < m and c0 + valid <= n, inside out (m * n);
                    // this task owns the columns of panels p0..p1.
                    unsafe {
                        let o = task.out.add((g0 + base + r) * n + c0);
                        if valid == LANES {
                            s.store(o, v);
                        } else {
                            s.store_partial(o, v, valid);
                        }
                    }
                }
            }
        }
        g0 += g;
    }
    if configured != 0 {
        // SAFETY: releases the tile state this function configured.
        unsafe { asm!("tilerelease", options(nostack)) };
    }
}

#[repr(C, align(64))]
struct Aligned<T>(T);

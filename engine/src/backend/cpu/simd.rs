//! The per-ISA SIMD layer: one 32-lane f32 vector type per instruction set and the handful of
//! operations the kernels need (load, fma, reduce, exp).
//!
//! Every kernel is written once, generic over [`Simd`], and instantiated per ISA inside a
//! `#[target_feature]` entry point (see `dispatch.rs`), so the trait methods (all
//! `#[inline(always)]`) compile to that ISA's instructions. A value of an ISA's token type
//! exists only once the CPU is known to support the ISA, which is what makes the value
//! operations safe to call; memory operations take raw pointers and stay `unsafe`.
//!
//! Thirty-two lanes is one cache line of bf16 weights, two AVX-512 registers, four AVX2
//! registers, and the head width of the default model.
#![allow(unsafe_code)]

/// Lanes of one [`Simd::V`].
pub const LANES: usize = 32;

/// One instruction set.
pub trait Simd: Copy + Send + Sync + 'static {
    /// 32 f32 lanes.
    type V: Copy;
    /// Largest row block of the GEMM micro-kernel that fits the register file.
    const MR_MAX: usize;
    /// Name for reports.
    const NAME: &'static str;

    /// All lanes zero.
    fn zero(self) -> Self::V;
    /// All lanes `x`.
    fn splat(self, x: f32) -> Self::V;
    /// `a * b + c`.
    fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// `a + b`.
    fn add(self, a: Self::V, b: Self::V) -> Self::V;
    /// `a - b`.
    fn sub(self, a: Self::V, b: Self::V) -> Self::V;
    /// `a * b`.
    fn mul(self, a: Self::V, b: Self::V) -> Self::V;
    /// `a / b`.
    fn div(self, a: Self::V, b: Self::V) -> Self::V;
    /// Lane-wise maximum.
    fn max(self, a: Self::V, b: Self::V) -> Self::V;
    /// Lane-wise minimum.
    fn min(self, a: Self::V, b: Self::V) -> Self::V;
    /// Lanes at index `>= n` replaced by `fill`.
    fn mask_tail(self, v: Self::V, n: usize, fill: f32) -> Self::V;
    /// Sum of all lanes.
    fn reduce_sum(self, v: Self::V) -> f32;
    /// Maximum of all lanes.
    fn reduce_max(self, v: Self::V) -> f32;
    /// `e^x` per lane (relative error about 2e-7; 0 below -87.3, clamped above 88.7).
    fn exp(self, x: Self::V) -> Self::V;

    /// Loads 32 values.
    ///
    /// # Safety
    /// `p` is valid for reading 32 f32 values.
    unsafe fn load(self, p: *const f32) -> Self::V;
    /// Loads `n <= 32` values, the other lanes zero.
    ///
    /// # Safety
    /// `p` is valid for reading `n` f32 values.
    unsafe fn load_partial(self, p: *const f32, n: usize) -> Self::V;
    /// Stores 32 values.
    ///
    /// # Safety
    /// `p` is valid for writing 32 f32 values.
    unsafe fn store(self, p: *mut f32, v: Self::V);
    /// Stores the first `n <= 32` lanes.
    ///
    /// # Safety
    /// `p` is valid for writing `n` f32 values.
    unsafe fn store_partial(self, p: *mut f32, v: Self::V, n: usize);
    /// Loads 32 bf16 values stored interleaved (lane `i < 16` at index `2i`, lane `16 + i` at
    /// index `2i + 1`), widened to f32: the layout [`crate::backend::cpu::gemm`] packs.
    ///
    /// # Safety
    /// `p` is valid for reading 32 u16 values.
    unsafe fn load_bf16(self, p: *const u16) -> Self::V;
    /// Loads 32 IEEE half-precision values in order, widened to f32 (the f16 KV cache).
    ///
    /// # Safety
    /// `p` is valid for reading 32 u16 values.
    unsafe fn load_f16(self, p: *const u16) -> Self::V;

    /// Loads 32 i8 values, widened to f32 (the 8-bit KV cache).
    ///
    /// # Safety
    /// `p` is valid for reading 32 i8 values.
    unsafe fn load_i8(self, p: *const i8) -> Self::V;

    /// `acc[l] + a0 * b[2l] + a1 * b[2l + 1]` for the 32 lanes, where `a0` and `a1` are the
    /// bf16 halves of `pair` (low, high) and `b` holds 64 bf16 values (the bf16 KV cache's
    /// pair layout). AVX-512 runs `vdpbf16ps` (exact products, f32 sums); this default is a
    /// widening emulation for the ISAs that lack it.
    ///
    /// # Safety
    /// `b` is valid for reading 64 values; on [`Avx512`] the CPU has AVX512_BF16 (the bf16
    /// cache, the only caller, exists only with `Isa::Avx512Bf16`).
    #[inline(always)]
    unsafe fn dot_bf16(self, acc: Self::V, pair: u32, b: *const u16) -> Self::V {
        // SAFETY: the caller guarantees 64 readable values.
        let raw = unsafe { b.cast::<[u16; 2 * LANES]>().read_unaligned() };
        let mut a = [0.0f32; LANES];
        // SAFETY: `a` holds 32 values.
        unsafe { self.store(a.as_mut_ptr(), acc) };
        let widen = |x: u16| f32::from_bits(u32::from(x) << 16);
        let (a0, a1) = (
            f32::from_bits(pair << 16),
            f32::from_bits(pair & 0xFFFF_0000),
        );
        for (l, v) in a.iter_mut().enumerate() {
            *v += a0 * widen(raw[2 * l]) + a1 * widen(raw[2 * l + 1]);
        }
        // SAFETY: as above.
        unsafe { self.load(a.as_ptr()) }
    }

    /// The 32 lanes rounded to bf16 (nearest even) and packed two by two: pair `i` holds
    /// lane `2i` in its low half and lane `2i + 1` in its high half.
    ///
    /// # Safety
    /// On [`Avx512`] the CPU has AVX512_BF16 (as for [`Simd::dot_bf16`]).
    #[inline(always)]
    unsafe fn bf16_pairs(self, v: Self::V) -> [u32; LANES / 2] {
        let mut a = [0.0f32; LANES];
        // SAFETY: `a` holds 32 values.
        unsafe { self.store(a.as_mut_ptr(), v) };
        let b = |x: f32| u32::from(half::bf16::from_f32(x).to_bits());
        std::array::from_fn(|i| b(a[2 * i]) | (b(a[2 * i + 1]) << 16))
    }

    /// GELU, tanh approximation (MODEL_SPEC.md section 3).
    #[inline(always)]
    fn gelu(self, x: Self::V) -> Self::V {
        // tanh(u) = 1 - 2 / (1 + e^{2u}). `u` is clamped to [-9, 9], where tanh is +-1 to
        // within 3e-8: past it e^{2u} reaches 1e38 and 2 / (1 + e^{2u}) is subnormal, and
        // every subnormal operand costs a microcode assist (measured: a GEMM epilogue over
        // large pre-activations ran 3.5x slower than over small ones).
        let c = self.splat(0.797_884_6); // sqrt(2 / pi)
        let x3 = self.mul(self.mul(x, x), x);
        let u = self.mul(c, self.fma(self.splat(0.044_715), x3, x));
        let u = self.min(self.max(u, self.splat(-GELU_U_MAX)), self.splat(GELU_U_MAX));
        let e = self.exp(self.add(u, u));
        let one = self.splat(1.0);
        let t = self.sub(one, self.div(self.splat(2.0), self.add(one, e)));
        self.mul(self.mul(self.splat(0.5), x), self.add(one, t))
    }
}

/// Where the vector GELU's tanh argument is clamped.
const GELU_U_MAX: f32 = 9.0;

#[cfg(test)]
/// Scalar GELU with the same formula, for tails and the reference kernels.
pub fn gelu_scalar(x: f32) -> f32 {
    0.5 * x * (1.0 + (0.797_884_6 * (x + 0.044_715 * x * x * x)).tanh())
}

// Constants of the exp range reduction (Cephes).
const EXP_HI: f32 = 88.7;
const EXP_LO: f32 = -87.3;
const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
const P0: f32 = 1.987_569_1e-4;
const P1: f32 = 1.398_199_9e-3;
const P2: f32 = 8.333_452e-3;
const P3: f32 = 4.166_579_6e-2;
const P4: f32 = 1.666_666_5e-1;
const P5: f32 = 0.5;

/// The portable path: plain arrays the compiler vectorises for the baseline target.
#[derive(Debug, Clone, Copy)]
pub struct Scalar;

impl Simd for Scalar {
    type V = [f32; LANES];
    const MR_MAX: usize = 4;
    const NAME: &'static str = "scalar";

    #[inline(always)]
    fn zero(self) -> Self::V {
        [0.0; LANES]
    }
    #[inline(always)]
    fn splat(self, x: f32) -> Self::V {
        [x; LANES]
    }
    #[inline(always)]
    fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i] * b[i] + c[i])
    }
    #[inline(always)]
    fn add(self, a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i] + b[i])
    }
    #[inline(always)]
    fn sub(self, a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i] - b[i])
    }
    #[inline(always)]
    fn mul(self, a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i] * b[i])
    }
    #[inline(always)]
    fn div(self, a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i] / b[i])
    }
    #[inline(always)]
    fn max(self, a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i].max(b[i]))
    }
    #[inline(always)]
    fn min(self, a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i].min(b[i]))
    }
    #[inline(always)]
    fn mask_tail(self, v: Self::V, n: usize, fill: f32) -> Self::V {
        std::array::from_fn(|i| if i < n { v[i] } else { fill })
    }
    #[inline(always)]
    fn reduce_sum(self, v: Self::V) -> f32 {
        v.iter().sum()
    }
    #[inline(always)]
    fn reduce_max(self, v: Self::V) -> f32 {
        v.iter().copied().fold(f32::NEG_INFINITY, f32::max)
    }
    #[inline(always)]
    fn exp(self, x: Self::V) -> Self::V {
        std::array::from_fn(|i| {
            if x[i] < EXP_LO {
                0.0
            } else {
                x[i].min(EXP_HI).exp()
            }
        })
    }
    #[inline(always)]
    unsafe fn load(self, p: *const f32) -> Self::V {
        // SAFETY: the caller guarantees 32 readable values.
        unsafe { p.cast::<[f32; LANES]>().read_unaligned() }
    }
    #[inline(always)]
    unsafe fn load_partial(self, p: *const f32, n: usize) -> Self::V {
        let mut v = [0.0; LANES];
        for (i, slot) in v.iter_mut().enumerate().take(n.min(LANES)) {
            // SAFETY: i < n and the caller guarantees n readable values.
            *slot = unsafe { *p.add(i) };
        }
        v
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32, v: Self::V) {
        // SAFETY: the caller guarantees 32 writable values.
        unsafe { p.cast::<[f32; LANES]>().write_unaligned(v) }
    }
    #[inline(always)]
    unsafe fn store_partial(self, p: *mut f32, v: Self::V, n: usize) {
        for (i, &x) in v.iter().enumerate().take(n.min(LANES)) {
            // SAFETY: i < n and the caller guarantees n writable values.
            unsafe { *p.add(i) = x };
        }
    }
    #[inline(always)]
    unsafe fn load_bf16(self, p: *const u16) -> Self::V {
        // SAFETY: the caller guarantees 32 readable values.
        let raw = unsafe { p.cast::<[u16; LANES]>().read_unaligned() };
        std::array::from_fn(|i| {
            let b = if i < 16 {
                raw[2 * i]
            } else {
                raw[2 * (i - 16) + 1]
            };
            half::bf16::from_bits(b).to_f32()
        })
    }

    unsafe fn load_f16(self, p: *const u16) -> Self::V {
        // SAFETY: the caller guarantees 32 readable values.
        let raw = unsafe { p.cast::<[u16; LANES]>().read_unaligned() };
        std::array::from_fn(|i| half::f16::from_bits(raw[i]).to_f32())
    }

    unsafe fn load_i8(self, p: *const i8) -> Self::V {
        // SAFETY: the caller guarantees 32 readable values.
        let raw = unsafe { p.cast::<[i8; LANES]>().read_unaligned() };
        std::array::from_fn(|i| f32::from(raw[i]))
    }
}

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx512};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::*;

    /// AVX-512 (F, BW, DQ, VL) with FMA; a value proves the CPU has them.
    #[derive(Debug, Clone, Copy)]
    pub struct Avx512(());

    impl Avx512 {
        /// The token, if this CPU supports the ISA.
        pub fn detect() -> Option<Self> {
            (is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512dq")
                && is_x86_feature_detected!("avx512vl")
                && is_x86_feature_detected!("fma"))
            .then_some(Self(()))
        }
    }

    #[inline(always)]
    fn tail_masks(n: usize) -> (u16, u16) {
        let lo = if n >= 16 {
            0xFFFF
        } else {
            (1u32 << n) as u16 - 1
        };
        let hi = if n >= 32 {
            0xFFFF
        } else if n <= 16 {
            0
        } else {
            (1u32 << (n - 16)) as u16 - 1
        };
        (lo, hi)
    }

    // All value operations below: SAFETY: an `Avx512` value exists only after `detect`
    // confirmed avx512f/bw/dq/vl and fma, which is all these intrinsics need.
    impl Simd for Avx512 {
        type V = [__m512; 2];
        const MR_MAX: usize = 8;
        const NAME: &'static str = "avx512";

        #[inline(always)]
        fn zero(self) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_setzero_ps(); 2] }
        }
        #[inline(always)]
        fn splat(self, x: f32) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_set1_ps(x); 2] }
        }
        #[inline(always)]
        fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe {
                [
                    _mm512_fmadd_ps(a[0], b[0], c[0]),
                    _mm512_fmadd_ps(a[1], b[1], c[1]),
                ]
            }
        }
        #[inline(always)]
        fn add(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_add_ps(a[0], b[0]), _mm512_add_ps(a[1], b[1])] }
        }
        #[inline(always)]
        fn sub(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_sub_ps(a[0], b[0]), _mm512_sub_ps(a[1], b[1])] }
        }
        #[inline(always)]
        fn mul(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_mul_ps(a[0], b[0]), _mm512_mul_ps(a[1], b[1])] }
        }
        #[inline(always)]
        fn div(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_div_ps(a[0], b[0]), _mm512_div_ps(a[1], b[1])] }
        }
        #[inline(always)]
        fn max(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_max_ps(a[0], b[0]), _mm512_max_ps(a[1], b[1])] }
        }
        #[inline(always)]
        fn min(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm512_min_ps(a[0], b[0]), _mm512_min_ps(a[1], b[1])] }
        }
        #[inline(always)]
        fn mask_tail(self, v: Self::V, n: usize, fill: f32) -> Self::V {
            let (lo, hi) = tail_masks(n);
            // SAFETY: see the impl comment.
            unsafe {
                let f = _mm512_set1_ps(fill);
                [
                    _mm512_mask_blend_ps(lo, f, v[0]),
                    _mm512_mask_blend_ps(hi, f, v[1]),
                ]
            }
        }
        #[inline(always)]
        fn reduce_sum(self, v: Self::V) -> f32 {
            // SAFETY: see the impl comment.
            unsafe { _mm512_reduce_add_ps(_mm512_add_ps(v[0], v[1])) }
        }
        #[inline(always)]
        fn reduce_max(self, v: Self::V) -> f32 {
            // SAFETY: see the impl comment.
            unsafe { _mm512_reduce_max_ps(_mm512_max_ps(v[0], v[1])) }
        }
        #[inline(always)]
        fn exp(self, x: Self::V) -> Self::V {
            #[inline(always)]
            fn one(x: __m512) -> __m512 {
                // SAFETY: see the impl comment.
                unsafe {
                    let under = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, _mm512_set1_ps(EXP_LO));
                    let x = _mm512_min_ps(x, _mm512_set1_ps(EXP_HI));
                    let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
                        _mm512_mul_ps(x, _mm512_set1_ps(LOG2E)),
                    );
                    let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(LN2_HI), x);
                    let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(LN2_LO), r);
                    let mut p = _mm512_set1_ps(P0);
                    for c in [P1, P2, P3, P4, P5] {
                        p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c));
                    }
                    let r2 = _mm512_mul_ps(r, r);
                    let p = _mm512_fmadd_ps(p, r2, _mm512_add_ps(r, _mm512_set1_ps(1.0)));
                    _mm512_maskz_mov_ps(!under, _mm512_scalef_ps(p, n))
                }
            }
            [one(x[0]), one(x[1])]
        }
        #[inline(always)]
        unsafe fn load(self, p: *const f32) -> Self::V {
            // SAFETY: the caller guarantees 32 readable values; unaligned loads.
            unsafe { [_mm512_loadu_ps(p), _mm512_loadu_ps(p.add(16))] }
        }
        #[inline(always)]
        unsafe fn load_partial(self, p: *const f32, n: usize) -> Self::V {
            let (lo, hi) = tail_masks(n);
            // SAFETY: masked-off lanes are not accessed, so only the n valid values are read.
            unsafe {
                [
                    _mm512_maskz_loadu_ps(lo, p),
                    _mm512_maskz_loadu_ps(hi, p.wrapping_add(16)),
                ]
            }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f32, v: Self::V) {
            // SAFETY: the caller guarantees 32 writable values.
            unsafe {
                _mm512_storeu_ps(p, v[0]);
                _mm512_storeu_ps(p.add(16), v[1]);
            }
        }
        #[inline(always)]
        unsafe fn store_partial(self, p: *mut f32, v: Self::V, n: usize) {
            let (lo, hi) = tail_masks(n);
            // SAFETY: masked-off lanes are not written, so only the n valid slots are touched.
            unsafe {
                _mm512_mask_storeu_ps(p, lo, v[0]);
                _mm512_mask_storeu_ps(p.wrapping_add(16), hi, v[1]);
            }
        }
        #[inline(always)]
        unsafe fn load_bf16(self, p: *const u16) -> Self::V {
            // SAFETY: the caller guarantees 64 readable bytes.
            unsafe {
                let raw = _mm512_loadu_si512(p.cast());
                let lo = _mm512_slli_epi32::<16>(raw);
                let hi = _mm512_and_si512(raw, _mm512_set1_epi32(0xFFFF_0000_u32 as i32));
                [_mm512_castsi512_ps(lo), _mm512_castsi512_ps(hi)]
            }
        }
        #[inline(always)]
        unsafe fn load_f16(self, p: *const u16) -> Self::V {
            // SAFETY: the caller guarantees 64 readable bytes.
            unsafe {
                [
                    _mm512_cvtph_ps(_mm256_loadu_si256(p.cast())),
                    _mm512_cvtph_ps(_mm256_loadu_si256(p.add(16).cast())),
                ]
            }
        }
        #[inline(always)]
        unsafe fn dot_bf16(self, acc: Self::V, pair: u32, b: *const u16) -> Self::V {
            // SAFETY: the caller guarantees 64 readable values and AVX512_BF16; the casts
            // reinterpret 32 bf16 bit patterns.
            unsafe {
                let a: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair as i32));
                let lo: __m512bh = std::mem::transmute(_mm512_loadu_si512(b.cast()));
                let hi: __m512bh = std::mem::transmute(_mm512_loadu_si512(b.add(32).cast()));
                [
                    _mm512_dpbf16_ps(acc[0], a, lo),
                    _mm512_dpbf16_ps(acc[1], a, hi),
                ]
            }
        }
        #[inline(always)]
        unsafe fn bf16_pairs(self, v: Self::V) -> [u32; LANES / 2] {
            // SAFETY: the caller guarantees AVX512_BF16; the store writes 64 bytes into the
            // 64-byte array.
            unsafe {
                let b = _mm512_cvtne2ps_pbh(v[1], v[0]);
                let mut out = [0u32; LANES / 2];
                _mm512_storeu_si512(
                    out.as_mut_ptr().cast(),
                    std::mem::transmute::<__m512bh, __m512i>(b),
                );
                out
            }
        }
        #[inline(always)]
        unsafe fn load_i8(self, p: *const i8) -> Self::V {
            // SAFETY: the caller guarantees 32 readable bytes.
            unsafe {
                [
                    _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_loadu_si128(p.cast()))),
                    _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_loadu_si128(p.add(16).cast()))),
                ]
            }
        }
    }

    /// AVX2 with FMA and F16C; a value proves the CPU has them.
    #[derive(Debug, Clone, Copy)]
    pub struct Avx2(());

    impl Avx2 {
        /// The token, if this CPU supports the ISA.
        pub fn detect() -> Option<Self> {
            (is_x86_feature_detected!("avx2")
                && is_x86_feature_detected!("fma")
                && is_x86_feature_detected!("f16c"))
            .then_some(Self(()))
        }
    }

    /// `[e(0), e(1), e(2), e(3)]` for an expression `e` of the index, expanded in place.
    ///
    /// A macro, not a function taking a closure: a closure is its own function, compiled
    /// without the caller's `#[target_feature]`s, so every intrinsic inside it became a real
    /// call (measured: `_mm256_fmadd_ps` and `exp` showed up as separate symbols in a profile
    /// of the AVX2 GEMM).
    macro_rules! map4 {
        (|$i:ident| $e:expr) => {
            [
                {
                    let $i = 0;
                    $e
                },
                {
                    let $i = 1;
                    $e
                },
                {
                    let $i = 2;
                    $e
                },
                {
                    let $i = 3;
                    $e
                },
            ]
        };
    }

    // All value operations below: SAFETY: an `Avx2` value exists only after `detect`
    // confirmed avx2 and fma, which is all these intrinsics need.
    impl Simd for Avx2 {
        type V = [__m256; 4];
        const MR_MAX: usize = 2;
        const NAME: &'static str = "avx2";

        #[inline(always)]
        fn zero(self) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm256_setzero_ps(); 4] }
        }
        #[inline(always)]
        fn splat(self, x: f32) -> Self::V {
            // SAFETY: see the impl comment.
            unsafe { [_mm256_set1_ps(x); 4] }
        }
        #[inline(always)]
        fn fma(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            map4!(|i| unsafe { _mm256_fmadd_ps(a[i], b[i], c[i]) })
        }
        #[inline(always)]
        fn add(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            map4!(|i| unsafe { _mm256_add_ps(a[i], b[i]) })
        }
        #[inline(always)]
        fn sub(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            map4!(|i| unsafe { _mm256_sub_ps(a[i], b[i]) })
        }
        #[inline(always)]
        fn mul(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            map4!(|i| unsafe { _mm256_mul_ps(a[i], b[i]) })
        }
        #[inline(always)]
        fn div(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            map4!(|i| unsafe { _mm256_div_ps(a[i], b[i]) })
        }
        #[inline(always)]
        fn max(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            map4!(|i| unsafe { _mm256_max_ps(a[i], b[i]) })
        }
        #[inline(always)]
        fn min(self, a: Self::V, b: Self::V) -> Self::V {
            // SAFETY: see the impl comment.
            map4!(|i| unsafe { _mm256_min_ps(a[i], b[i]) })
        }
        #[inline(always)]
        fn mask_tail(self, v: Self::V, n: usize, fill: f32) -> Self::V {
            let mut lanes = [0.0f32; LANES];
            // SAFETY: `lanes` has 32 writable values.
            unsafe { self.store(lanes.as_mut_ptr(), v) };
            for x in lanes.iter_mut().skip(n) {
                *x = fill;
            }
            // SAFETY: `lanes` has 32 readable values.
            unsafe { self.load(lanes.as_ptr()) }
        }
        #[inline(always)]
        fn reduce_sum(self, v: Self::V) -> f32 {
            // SAFETY: see the impl comment.
            unsafe {
                let s = _mm256_add_ps(_mm256_add_ps(v[0], v[1]), _mm256_add_ps(v[2], v[3]));
                let s = _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s));
                let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
                let s = _mm_add_ss(s, _mm_shuffle_ps::<0b01>(s, s));
                _mm_cvtss_f32(s)
            }
        }
        #[inline(always)]
        fn reduce_max(self, v: Self::V) -> f32 {
            // SAFETY: see the impl comment.
            unsafe {
                let s = _mm256_max_ps(_mm256_max_ps(v[0], v[1]), _mm256_max_ps(v[2], v[3]));
                let s = _mm_max_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s));
                let s = _mm_max_ps(s, _mm_movehl_ps(s, s));
                let s = _mm_max_ss(s, _mm_shuffle_ps::<0b01>(s, s));
                _mm_cvtss_f32(s)
            }
        }
        #[inline(always)]
        fn exp(self, x: Self::V) -> Self::V {
            #[inline(always)]
            fn one(x: __m256) -> __m256 {
                // SAFETY: see the impl comment.
                unsafe {
                    let under = _mm256_cmp_ps::<_CMP_LT_OQ>(x, _mm256_set1_ps(EXP_LO));
                    let x = _mm256_min_ps(x, _mm256_set1_ps(EXP_HI));
                    let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
                        _mm256_mul_ps(x, _mm256_set1_ps(LOG2E)),
                    );
                    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(LN2_HI), x);
                    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(LN2_LO), r);
                    let mut p = _mm256_set1_ps(P0);
                    for c in [P1, P2, P3, P4, P5] {
                        p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c));
                    }
                    let r2 = _mm256_mul_ps(r, r);
                    let p = _mm256_fmadd_ps(p, r2, _mm256_add_ps(r, _mm256_set1_ps(1.0)));
                    // 2^n from the exponent bits; n lies in [-126, 128] after the clamps, and
                    // n = 128 is split in two factors so the bit pattern stays finite.
                    let ni = _mm256_cvtps_epi32(n);
                    let half = _mm256_srai_epi32::<1>(ni);
                    let bias = _mm256_set1_epi32(127);
                    let s1 =
                        _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(half, bias)));
                    let s2 = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(
                        _mm256_sub_epi32(ni, half),
                        bias,
                    )));
                    let y = _mm256_mul_ps(_mm256_mul_ps(p, s1), s2);
                    _mm256_andnot_ps(under, y)
                }
            }
            map4!(|i| one(x[i]))
        }
        #[inline(always)]
        unsafe fn load(self, p: *const f32) -> Self::V {
            // SAFETY: the caller guarantees 32 readable values; unaligned loads.
            map4!(|i| unsafe { _mm256_loadu_ps(p.add(8 * i)) })
        }
        #[inline(always)]
        unsafe fn load_partial(self, p: *const f32, n: usize) -> Self::V {
            let mut lanes = [0.0f32; LANES];
            let n = n.min(LANES);
            // SAFETY: the caller guarantees n readable values; `lanes` holds 32.
            unsafe { std::ptr::copy_nonoverlapping(p, lanes.as_mut_ptr(), n) };
            // SAFETY: `lanes` has 32 readable values.
            unsafe { self.load(lanes.as_ptr()) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f32, v: Self::V) {
            for (i, &x) in v.iter().enumerate() {
                // SAFETY: the caller guarantees 32 writable values.
                unsafe { _mm256_storeu_ps(p.add(8 * i), x) };
            }
        }
        #[inline(always)]
        unsafe fn store_partial(self, p: *mut f32, v: Self::V, n: usize) {
            let mut lanes = [0.0f32; LANES];
            // SAFETY: `lanes` has 32 writable values.
            unsafe { self.store(lanes.as_mut_ptr(), v) };
            // SAFETY: the caller guarantees n writable values.
            unsafe { std::ptr::copy_nonoverlapping(lanes.as_ptr(), p, n.min(LANES)) };
        }
        #[inline(always)]
        unsafe fn load_bf16(self, p: *const u16) -> Self::V {
            // SAFETY: the caller guarantees 64 readable bytes.
            unsafe {
                let a = _mm256_loadu_si256(p.cast());
                let b = _mm256_loadu_si256(p.add(16).cast());
                let m = _mm256_set1_epi32(0xFFFF_0000_u32 as i32);
                [
                    _mm256_castsi256_ps(_mm256_slli_epi32::<16>(a)),
                    _mm256_castsi256_ps(_mm256_slli_epi32::<16>(b)),
                    _mm256_castsi256_ps(_mm256_and_si256(a, m)),
                    _mm256_castsi256_ps(_mm256_and_si256(b, m)),
                ]
            }
        }
        #[inline(always)]
        unsafe fn load_f16(self, p: *const u16) -> Self::V {
            // SAFETY: the caller guarantees 64 readable bytes.
            map4!(|i| unsafe { _mm256_cvtph_ps(_mm_loadu_si128(p.add(8 * i).cast())) })
        }
        #[inline(always)]
        unsafe fn load_i8(self, p: *const i8) -> Self::V {
            // SAFETY: the caller guarantees 32 readable bytes.
            map4!(|i| unsafe {
                _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64(p.add(8 * i).cast())))
            })
        }
    }
}

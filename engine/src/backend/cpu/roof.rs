//! The multiply-add roof of an ISA on these cores, measured: every thread of the pool runs
//! independent chains of the ISA's widest multiply-add (`vdpbf16ps` for `avx512-bf16`,
//! `vfmadd` on zmm or ymm registers otherwise) on registers only, so the figure is what the
//! cores can issue at their current clock, with no memory traffic. The bench prints it beside
//! the GEMMs' achieved rate.
#![allow(unsafe_code)]

use std::time::Instant;

use super::dispatch::Isa;
use super::pool::ThreadPool;

/// Iterations of the chains per measurement (about 10-20 ms on a 2-4 GHz core).
const ITERS: usize = 1 << 20;

/// Independent accumulator chains: enough to cover a 4-6 cycle latency at 2 per cycle.
const CHAINS: usize = 12;

/// Peak GFLOP/s (one multiply-add = 2 FLOPs) of `isa` on `pool`'s threads: the best of
/// `rounds` timings. `None` for the portable code, which has no single instruction to time.
pub fn peak_gflops(isa: Isa, pool: &ThreadPool, rounds: usize) -> Option<f64> {
    let flops_per_iter = flops_per_iter(isa)?;
    let threads = pool.threads();
    let mut best = 0.0f64;
    for _ in 0..rounds.max(1) {
        let start = Instant::now();
        pool.run(threads, &|_| chains(isa));
        let secs = start.elapsed().as_secs_f64();
        let flops = (threads * ITERS * CHAINS) as f64 * flops_per_iter;
        best = best.max(flops / secs * 1e-9);
    }
    Some(best)
}

/// FLOPs of one chain step: lanes x multiply-adds per lane x 2.
fn flops_per_iter(isa: Isa) -> Option<f64> {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512Bf16(_) => Some(16.0 * 2.0 * 2.0),
        #[cfg(target_arch = "x86_64")]
        Isa::Amx(_) | Isa::Avx512(_) => Some(16.0 * 2.0),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2(_) => Some(8.0 * 2.0),
        Isa::Scalar => None,
    }
}

/// One thread's chains; the result is kept alive through `black_box`.
fn chains(isa: Isa) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512Bf16(_) => {
            // SAFETY: the token in `isa` proves the CPU has AVX-512 and AVX512_BF16.
            unsafe { x86::dpbf16() }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Amx(_) | Isa::Avx512(_) => {
            // SAFETY: the token in `isa` proves the CPU has AVX-512F and FMA.
            unsafe { x86::fma512() }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2(_) => {
            // SAFETY: the token in `isa` proves the CPU has AVX2 and FMA.
            unsafe { x86::fma256() }
        }
        Isa::Scalar => {}
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;
    use std::hint::black_box;

    use super::{CHAINS, ITERS};

    /// # Safety
    /// The CPU has AVX-512F and AVX512_BF16.
    #[target_feature(enable = "avx512f,avx512bf16")]
    pub(super) unsafe fn dpbf16() {
        let one = black_box(_mm512_set1_ps(1.0));
        let a = _mm512_cvtne2ps_pbh(one, one);
        let mut acc = [_mm512_setzero_ps(); CHAINS];
        for _ in 0..ITERS {
            for c in acc.iter_mut() {
                *c = _mm512_dpbf16_ps(*c, a, a);
            }
        }
        black_box(acc);
    }

    /// # Safety
    /// The CPU has AVX-512F and FMA.
    #[target_feature(enable = "avx512f,fma")]
    pub(super) unsafe fn fma512() {
        let a = black_box(_mm512_set1_ps(1.0));
        let mut acc = [_mm512_setzero_ps(); CHAINS];
        for _ in 0..ITERS {
            for c in acc.iter_mut() {
                *c = _mm512_fmadd_ps(a, a, *c);
            }
        }
        black_box(acc);
    }

    /// # Safety
    /// The CPU has AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn fma256() {
        let a = black_box(_mm256_set1_ps(1.0));
        let mut acc = [_mm256_setzero_ps(); CHAINS];
        for _ in 0..ITERS {
            for c in acc.iter_mut() {
                *c = _mm256_fmadd_ps(a, a, *c);
            }
        }
        black_box(acc);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_vector_isa_has_a_positive_roof_and_scalar_none() {
        let pool = ThreadPool::new(1);
        for isa in Isa::available() {
            let peak = peak_gflops(isa, &pool, 1);
            match isa {
                Isa::Scalar => assert!(peak.is_none()),
                _ => assert!(
                    peak.is_some_and(|p| p > 0.0 && p.is_finite()),
                    "{}",
                    isa.name()
                ),
            }
        }
    }
}

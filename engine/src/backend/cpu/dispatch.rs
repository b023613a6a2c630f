//! Run-time ISA choice and the `#[target_feature]` entry points of the generic kernels.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
use super::amx::Amx;
use super::simd::Scalar;
#[cfg(target_arch = "x86_64")]
use super::simd::{Avx2, Avx512};

/// The instruction set the CPU kernels run with.
#[derive(Debug, Clone, Copy)]
pub enum Isa {
    /// AVX-512 kernels, with bf16-weight GEMMs on AMX (`amx.rs`).
    #[cfg(target_arch = "x86_64")]
    Amx(Amx),
    /// AVX-512 F/BW/DQ/VL + FMA.
    #[cfg(target_arch = "x86_64")]
    Avx512(Avx512),
    /// AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    Avx2(Avx2),
    /// Portable code.
    Scalar,
}

impl Isa {
    /// The best ISA this CPU supports.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if let Some(t) = Amx::detect() {
                return Isa::Amx(t);
            }
            if let Some(t) = Avx512::detect() {
                return Isa::Avx512(t);
            }
            if let Some(t) = Avx2::detect() {
                return Isa::Avx2(t);
            }
        }
        Isa::Scalar
    }

    /// Every ISA this CPU supports, best first (the tests compare them all with scalar).
    pub fn available() -> Vec<Self> {
        let mut v = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if let Some(t) = Amx::detect() {
                v.push(Isa::Amx(t));
            }
            if let Some(t) = Avx512::detect() {
                v.push(Isa::Avx512(t));
            }
            if let Some(t) = Avx2::detect() {
                v.push(Isa::Avx2(t));
            }
        }
        v.push(Isa::Scalar);
        v
    }

    /// Name for reports (`avx512-amx`, `avx512`, `avx2`, `scalar`).
    pub fn name(self) -> &'static str {
        use super::simd::Simd;
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Amx(_) => "avx512-amx",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512(_) => Avx512::NAME,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2(_) => Avx2::NAME,
            Isa::Scalar => Scalar::NAME,
        }
    }
}

/// Defines `pub fn $name(isa, args) -> ret` that runs the generic `$generic::<S>(token, args)`
/// compiled for the chosen ISA.
macro_rules! isa_entry {
    ($(#[$doc:meta])* $name:ident => $generic:ident ( $arg:ident : $args:ty ) -> $ret:ty) => {
        $(#[$doc])*
        fn $name(isa: $crate::backend::cpu::dispatch::Isa, $arg: $args) -> $ret {
            use $crate::backend::cpu::dispatch::Isa;
            // AMX changes only the GEMM of AMX-packed weights (`gemm.rs`); every other
            // kernel runs its AVX-512 form.
            let isa = match isa {
                #[cfg(target_arch = "x86_64")]
                Isa::Amx(t) => Isa::Avx512(t.avx512()),
                other => other,
            };
            match isa {
                #[cfg(target_arch = "x86_64")]
                Isa::Amx(_) => unreachable!("mapped to Avx512 above"),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512(t) => {
                    /// # Safety
                    /// The CPU supports the enabled features (the token proves it).
                    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,fma")]
                    unsafe fn entry(t: $crate::backend::cpu::simd::Avx512, $arg: $args) -> $ret {
                        $generic(t, $arg)
                    }
                    // SAFETY: an `Avx512` token exists only on a CPU with these features.
                    unsafe { entry(t, $arg) }
                }
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2(t) => {
                    /// # Safety
                    /// The CPU supports the enabled features (the token proves it).
                    #[target_feature(enable = "avx2,fma,f16c")]
                    unsafe fn entry(t: $crate::backend::cpu::simd::Avx2, $arg: $args) -> $ret {
                        $generic(t, $arg)
                    }
                    // SAFETY: an `Avx2` token exists only on a CPU with these features.
                    unsafe { entry(t, $arg) }
                }
                Isa::Scalar => $generic($crate::backend::cpu::simd::Scalar, $arg),
            }
        }
    };
}
pub(crate) use isa_entry;

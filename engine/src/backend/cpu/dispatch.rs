//! Run-time ISA choice and the `#[target_feature]` entry points of the generic kernels.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
use super::amx::Amx;
#[cfg(target_arch = "x86_64")]
use super::dpbf16::Avx512Bf16;
use super::simd::Scalar;
#[cfg(target_arch = "x86_64")]
use super::simd::{Avx2, Avx512};

/// The environment variable that picks the ISA (`amx`, `avx512-bf16`, `avx512`, `avx2`,
/// `scalar`); unset or empty: the best this CPU has.
pub const ISA_ENV: &str = "MESHPAD_CPU_ISA";

/// The instruction set the CPU kernels run with.
#[derive(Debug, Clone, Copy)]
pub enum Isa {
    /// AVX-512 kernels, with bf16-weight GEMMs on AMX (`amx.rs`).
    #[cfg(target_arch = "x86_64")]
    Amx(Amx),
    /// AVX-512 kernels, with bf16-weight GEMMs on `vdpbf16ps` over bf16-rounded
    /// activations (`dpbf16.rs`).
    #[cfg(target_arch = "x86_64")]
    Avx512Bf16(Avx512Bf16),
    /// AVX-512 F/BW/DQ/VL + FMA.
    #[cfg(target_arch = "x86_64")]
    Avx512(Avx512),
    /// AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    Avx2(Avx2),
    /// Portable code.
    Scalar,
}

/// An ISA asked for by name that is not one, or that this CPU lacks.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IsaError {
    /// Not one of the names.
    #[error("unknown CPU ISA {name:?} (one of amx, avx512-bf16, avx512, avx2, scalar)")]
    Unknown {
        /// The name given.
        name: String,
    },
    /// A real ISA this CPU does not support.
    #[error("this CPU does not support the {name} kernels (it has: {available})")]
    Unsupported {
        /// The name given.
        name: String,
        /// The names this CPU supports, best first.
        available: String,
    },
}

/// Every ISA name, best first.
pub const ISA_NAMES: [&str; 5] = ["amx", "avx512-bf16", "avx512", "avx2", "scalar"];

impl Isa {
    /// The ISA [`ISA_ENV`] names, else the best this CPU supports. A name that is wrong or
    /// unsupported here falls back to the best with a warning on stderr; binaries check
    /// [`Isa::requested`] first to refuse it instead.
    pub fn detect() -> Self {
        match Self::requested() {
            Ok(Some(isa)) => isa,
            Ok(None) => Self::best(),
            Err(e) => {
                eprintln!(
                    "meshpad-engine: {ISA_ENV}: {e}; using {}",
                    Self::best().name()
                );
                Self::best()
            }
        }
    }

    /// The best ISA this CPU supports.
    pub fn best() -> Self {
        Self::available()[0]
    }

    /// The ISA [`ISA_ENV`] asks for (`None` when it is unset or empty).
    pub fn requested() -> Result<Option<Self>, IsaError> {
        match std::env::var(ISA_ENV) {
            Ok(v) if !v.trim().is_empty() => Self::by_name(v.trim()).map(Some),
            _ => Ok(None),
        }
    }

    /// The ISA of this name, if this CPU supports it.
    pub fn by_name(name: &str) -> Result<Self, IsaError> {
        if !ISA_NAMES.contains(&name) {
            return Err(IsaError::Unknown {
                name: name.to_owned(),
            });
        }
        let available = Self::available();
        available
            .iter()
            .copied()
            .find(|i| i.name() == name)
            .ok_or_else(|| IsaError::Unsupported {
                name: name.to_owned(),
                available: available
                    .iter()
                    .map(|i| i.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Every ISA this CPU supports, best first (the tests compare them all with scalar).
    pub fn available() -> Vec<Self> {
        let mut v = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if let Some(t) = Amx::detect() {
                v.push(Isa::Amx(t));
            }
            if let Some(t) = Avx512Bf16::detect() {
                v.push(Isa::Avx512Bf16(t));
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

    /// Whether bf16-weight GEMMs round the activations to bf16 ([`Isa::Avx512Bf16`]:
    /// ~2^-9 relative per input) rather than keep them f32 (~2^-18 on AMX, exact elsewhere).
    pub fn rounds_activations(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        if let Isa::Avx512Bf16(_) = self {
            return true;
        }
        false
    }

    /// Whether the kernels compiled for this ISA have `vdpbf16ps` (what the bf16 KV cache
    /// needs).
    pub fn has_bf16_dot(self) -> bool {
        self.rounds_activations()
    }

    /// Name for reports and [`ISA_ENV`] (`amx`, `avx512-bf16`, `avx512`, `avx2`, `scalar`).
    pub fn name(self) -> &'static str {
        use super::simd::Simd;
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Amx(_) => "amx",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512Bf16(_) => "avx512-bf16",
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
            // AMX changes only the GEMMs of weights packed for it (`gemm.rs`); every other
            // kernel runs its AVX-512 form.
            let isa = match isa {
                #[cfg(target_arch = "x86_64")]
                Isa::Amx(t) => Isa::Avx512(t.avx512()),
                other => other,
            };
            match isa {
                #[cfg(target_arch = "x86_64")]
                Isa::Amx(_) => unreachable!("mapped to Avx512 above"),
                // The AVX-512 kernels, compiled with AVX512_BF16 too: the bf16 KV cache's
                // `Simd::dot_bf16` becomes `vdpbf16ps` here (its GEMMs run in `dpbf16.rs`).
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512Bf16(t) => {
                    /// # Safety
                    /// The CPU supports the enabled features (the token proves it).
                    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,fma,avx512bf16")]
                    unsafe fn entry(t: $crate::backend::cpu::simd::Avx512, $arg: $args) -> $ret {
                        $generic(t, $arg)
                    }
                    // SAFETY: an `Avx512Bf16` token exists only on a CPU with these features.
                    unsafe { entry(t.avx512(), $arg) }
                }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_available_isa_is_found_by_its_name_and_others_are_refused() {
        for isa in Isa::available() {
            assert_eq!(Isa::by_name(isa.name()).map(Isa::name), Ok(isa.name()));
        }
        assert!(matches!(
            Isa::by_name("avx9000"),
            Err(IsaError::Unknown { .. })
        ));
        for name in ISA_NAMES {
            if !Isa::available().iter().any(|i| i.name() == name) {
                let e = Isa::by_name(name).map(Isa::name).unwrap_err();
                assert!(matches!(e, IsaError::Unsupported { .. }), "{name}: {e}");
                assert!(e.to_string().contains("scalar"), "{e}");
            }
        }
        assert_eq!(Isa::best().name(), Isa::available()[0].name());
    }
}

//! Choosing the backend at run time, by `MESHPAD_BACKEND=cpu|vulkan|auto` or a flag.
//!
//! `auto` (the default) runs on a Vulkan GPU where there is one (a discrete or integrated
//! device, or the device `MESHPAD_VULKAN_DEVICE` names) and on the CPU backend otherwise: a
//! machine without libvulkan, or whose only Vulkan device is a software one (lavapipe, far
//! slower than the CPU backend's own kernels), runs on the CPU and [`Chosen::note`] says why.
//! `vulkan` insists: without a device it is an error, not a fallback.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use super::cpu::CpuBackend;
use super::vulkan::{self, DeviceInfo, VulkanBackend};
use super::{Backend, BackendError};

/// The environment variable naming the backend.
pub const BACKEND_ENV: &str = "MESHPAD_BACKEND";

/// The environment variable naming the Vulkan device (an index or part of its name).
pub const VULKAN_DEVICE_ENV: &str = "MESHPAD_VULKAN_DEVICE";

/// Which backend to run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendKind {
    /// The CPU backend.
    Cpu,
    /// The Vulkan backend; an error where no device can be opened.
    Vulkan,
    /// Vulkan on a GPU where there is one, else the CPU.
    #[default]
    Auto,
}

impl FromStr for BackendKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "cpu" => Ok(Self::Cpu),
            "vulkan" => Ok(Self::Vulkan),
            "auto" | "" => Ok(Self::Auto),
            other => Err(format!(
                "unknown backend {other:?}: expected cpu, vulkan or auto"
            )),
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Cpu => "cpu",
            Self::Vulkan => "vulkan",
            Self::Auto => "auto",
        })
    }
}

/// The backend chosen; code written once for any [`Backend`] runs on either arm.
#[derive(Debug, Clone)]
pub enum Selected {
    /// The CPU backend.
    Cpu(Arc<CpuBackend>),
    /// A Vulkan device.
    Vulkan(Arc<VulkanBackend>),
}

impl Selected {
    /// The backend's short description ([`Backend::name`]).
    pub fn name(&self) -> String {
        match self {
            Self::Cpu(b) => b.name(),
            Self::Vulkan(b) => b.name(),
        }
    }

    /// The Vulkan device, where that is what was chosen.
    pub fn device(&self) -> Option<&DeviceInfo> {
        match self {
            Self::Cpu(_) => None,
            Self::Vulkan(b) => Some(b.info()),
        }
    }
}

/// What [`choose`] decided.
#[derive(Debug, Clone)]
pub struct Chosen {
    /// The backend.
    pub backend: Selected,
    /// Why `auto` fell back to the CPU, if it did (to be said once, at start).
    pub note: Option<String>,
}

/// Opens the backend `kind` asks for; `cpu` builds the CPU backend where that is the one
/// (its thread pool is not started otherwise).
pub fn choose(kind: BackendKind, cpu: impl FnOnce() -> CpuBackend) -> Result<Chosen, BackendError> {
    let on_cpu = |note: Option<String>, cpu: CpuBackend| Chosen {
        backend: Selected::Cpu(Arc::new(cpu)),
        note,
    };
    match kind {
        BackendKind::Cpu => Ok(on_cpu(None, cpu())),
        BackendKind::Vulkan => Ok(Chosen {
            backend: Selected::Vulkan(Arc::new(VulkanBackend::new()?)),
            note: None,
        }),
        BackendKind::Auto => {
            let selector = std::env::var(VULKAN_DEVICE_ENV).ok();
            // Asking which device there is costs milliseconds; opening one (pipelines
            // compiled by the driver) costs far more, so only a device that will be used is
            // opened.
            match vulkan::probe(selector.as_deref()) {
                Ok(info) if is_gpu(&info) || selector.is_some() => Ok(Chosen {
                    backend: Selected::Vulkan(Arc::new(VulkanBackend::new()?)),
                    note: None,
                }),
                Ok(info) => {
                    let note = format!(
                        "the only Vulkan device is {} ({}), slower than the CPU backend: running on the CPU",
                        info.name, info.device_type
                    );
                    Ok(on_cpu(Some(note), cpu()))
                }
                Err(e) => Ok(on_cpu(
                    Some(format!("no Vulkan GPU ({e}): running on the CPU")),
                    cpu(),
                )),
            }
        }
    }
}

fn is_gpu(info: &DeviceInfo) -> bool {
    matches!(info.device_type.as_str(), "discrete" | "integrated")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse_and_print() {
        for k in [BackendKind::Cpu, BackendKind::Vulkan, BackendKind::Auto] {
            assert_eq!(k.to_string().parse::<BackendKind>(), Ok(k));
        }
        assert_eq!(" Vulkan ".parse::<BackendKind>(), Ok(BackendKind::Vulkan));
        let e = "cuda".parse::<BackendKind>().unwrap_err();
        assert!(e.contains("cpu, vulkan or auto"), "{e}");
    }

    #[test]
    fn auto_opens_a_gpu_and_otherwise_says_why_it_stays_on_the_cpu() {
        if std::env::var_os(VULKAN_DEVICE_ENV).is_some() {
            return; // an explicit device choice is honoured whatever it is
        }
        let c = choose(BackendKind::Auto, || CpuBackend::new(1)).unwrap();
        match vulkan::probe(None) {
            Ok(info) if is_gpu(&info) => {
                assert_eq!(c.backend.device().map(|d| &d.name), Some(&info.name));
                assert!(c.note.is_none());
            }
            Ok(info) => {
                assert!(matches!(c.backend, Selected::Cpu(_)));
                let note = c.note.expect("a note saying why");
                assert!(note.contains(&info.name), "{note}");
            }
            Err(e) => {
                assert!(matches!(c.backend, Selected::Cpu(_)));
                let note = c.note.expect("a note saying why");
                assert!(note.contains(&e.to_string()), "{note}");
            }
        }
    }

    #[test]
    fn cpu_is_always_available() {
        let c = choose(BackendKind::Cpu, || CpuBackend::new(1)).unwrap();
        assert!(matches!(c.backend, Selected::Cpu(_)));
        assert!(c.note.is_none());
        assert!(c.backend.device().is_none());
    }
}

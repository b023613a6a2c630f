//! How Vulkan and allocator failures become [`BackendError`]s.

use ash::vk;
use gpu_allocator::AllocationError;

use crate::backend::BackendError;

/// A failed Vulkan call, where no allocation size is known.
pub fn vk_error(r: vk::Result) -> BackendError {
    vk_error_sized(r, 0)
}

/// A failed Vulkan call that was allocating `bytes`.
pub fn vk_error_sized(r: vk::Result, bytes: u64) -> BackendError {
    match r {
        vk::Result::ERROR_DEVICE_LOST => BackendError::DeviceLost(format!("Vulkan: {r}")),
        vk::Result::ERROR_OUT_OF_DEVICE_MEMORY | vk::Result::ERROR_OUT_OF_HOST_MEMORY => {
            BackendError::OutOfMemory { bytes }
        }
        other => BackendError::Device(format!("Vulkan: {other}")),
    }
}

/// A failed gpu-allocator allocation of `bytes`.
pub fn alloc_error(e: AllocationError, bytes: u64) -> BackendError {
    match e {
        AllocationError::OutOfMemory => BackendError::OutOfMemory { bytes },
        other => BackendError::Device(format!("allocating {bytes} bytes: {other}")),
    }
}

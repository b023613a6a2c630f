//! Buffers and their memory, through gpu-allocator: device-local storage for weights,
//! tensors and caches, host-visible buffers for uploads and readbacks.
#![allow(unsafe_code)]

use std::sync::Mutex;

use ash::vk;
use gpu_allocator::vulkan::{
    Allocation, AllocationCreateDesc, AllocationScheme, Allocator, AllocatorCreateDesc,
};
pub use gpu_allocator::MemoryLocation;

use super::device::Device;
use super::error::{alloc_error, vk_error, vk_error_sized};
use crate::backend::{BackendError, BackendResult};

/// A buffer with its memory. Not freed on drop: owners hand it to [`Memory::free`] once no
/// recorded work uses it (see `recorder.rs`).
#[derive(Debug)]
pub struct Buffer {
    pub raw: vk::Buffer,
    pub size: u64,
    alloc: Option<Allocation>,
}

impl Buffer {
    /// The mapped bytes of a host-visible buffer.
    pub fn mapped_mut(&mut self) -> Option<&mut [u8]> {
        self.alloc.as_mut().and_then(Allocation::mapped_slice_mut)
    }

    /// The mapped bytes of a host-visible buffer.
    pub fn mapped(&self) -> Option<&[u8]> {
        self.alloc.as_ref().and_then(Allocation::mapped_slice)
    }
}

/// The allocator; taken out (and dropped) before the device is destroyed.
pub struct Memory {
    alloc: Mutex<Option<Allocator>>,
}

impl std::fmt::Debug for Memory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Memory")
    }
}

impl Memory {
    pub fn new(dev: &Device) -> BackendResult<Self> {
        let alloc = Allocator::new(&AllocatorCreateDesc {
            instance: dev.instance.clone(),
            device: dev.device.clone(),
            physical_device: dev.physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        })
        .map_err(|e| alloc_error(e, 0))?;
        Ok(Self {
            alloc: Mutex::new(Some(alloc)),
        })
    }

    /// A buffer of `size` bytes (at least 16) usable as storage and as copy source and
    /// destination.
    pub fn buffer(
        &self,
        dev: &Device,
        size: u64,
        location: MemoryLocation,
        name: &str,
    ) -> BackendResult<Buffer> {
        let size = size.max(16).next_multiple_of(4);
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(
                vk::BufferUsageFlags::STORAGE_BUFFER
                    | vk::BufferUsageFlags::TRANSFER_SRC
                    | vk::BufferUsageFlags::TRANSFER_DST,
            )
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: `info` is a valid create info for the live device.
        let raw = unsafe { dev.device.create_buffer(&info, None) }
            .map_err(|e| vk_error_sized(e, size))?;
        // SAFETY: `raw` was just created on this device.
        let requirements = unsafe { dev.device.get_buffer_memory_requirements(raw) };
        let allocated = {
            let mut guard = self.alloc.lock().unwrap_or_else(|p| p.into_inner());
            match guard.as_mut() {
                Some(a) => a
                    .allocate(&AllocationCreateDesc {
                        name,
                        requirements,
                        location,
                        linear: true,
                        allocation_scheme: AllocationScheme::GpuAllocatorManaged,
                    })
                    .map_err(|e| alloc_error(e, size)),
                None => Err(BackendError::Device("allocator already released".into())),
            }
        };
        let alloc = match allocated {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: `raw` has no memory bound and no work uses it.
                unsafe { dev.device.destroy_buffer(raw, None) };
                return Err(e);
            }
        };
        // SAFETY: the allocation satisfies `raw`'s requirements and outlives the binding
        // (both are released together in `free`).
        let bound = unsafe {
            dev.device
                .bind_buffer_memory(raw, alloc.memory(), alloc.offset())
        };
        let buf = Buffer {
            raw,
            size,
            alloc: Some(alloc),
        };
        if let Err(e) = bound {
            self.free(dev, buf);
            return Err(vk_error(e));
        }
        Ok(buf)
    }

    /// Destroys `buf`; no pending work may use it.
    pub fn free(&self, dev: &Device, mut buf: Buffer) {
        // SAFETY: the caller guarantees no pending command uses the buffer.
        unsafe { dev.device.destroy_buffer(buf.raw, None) };
        if let Some(a) = buf.alloc.take() {
            let mut guard = self.alloc.lock().unwrap_or_else(|p| p.into_inner());
            if let Some(alloc) = guard.as_mut() {
                // A failed free leaks the block; there is nothing better to do with it.
                let _ = alloc.free(a);
            }
        }
    }

    /// Drops the allocator (all buffers must be freed first).
    pub fn release(&self) {
        let mut guard = self.alloc.lock().unwrap_or_else(|p| p.into_inner());
        guard.take();
    }
}

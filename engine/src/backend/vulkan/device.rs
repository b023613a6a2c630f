//! The Vulkan device: loading libvulkan at run time, the instance, choosing a physical device
//! (`MESHPAD_VULKAN_DEVICE` or discrete > integrated > virtual > CPU), one compute queue, and
//! what callers are told about the device ([`DeviceInfo`]).
#![allow(unsafe_code)]

use std::ffi::CStr;

use ash::vk;

use super::error::vk_error;
use crate::backend::{BackendError, BackendResult};

/// What the backend runs on, for logs and reports.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceInfo {
    /// The device's name (`NVIDIA H100 80GB HBM3`, `llvmpipe (LLVM 15.0.6, 256 bits)`).
    pub name: String,
    /// `discrete`, `integrated`, `virtual`, `cpu` or `other`.
    pub device_type: String,
    /// The driver's name and version string (`llvmpipe Mesa 22.3.6 (LLVM 15.0.6)`).
    pub driver: String,
    /// Vulkan API version the device supports (`1.3.230`).
    pub api_version: String,
    /// Subgroup (warp, wave) width.
    pub subgroup_size: u32,
    /// Workgroup memory available to one compute workgroup, bytes.
    pub max_shared_memory: u32,
    /// Largest range one storage-buffer binding may cover, bytes.
    pub max_storage_buffer_range: u32,
}

/// The instance, device and queue; destroyed on drop (after everything made from them,
/// which [`super::Shared`] guarantees by dropping its other fields first).
pub struct Device {
    _entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    pub queue_family: u32,
    pub info: DeviceInfo,
}

impl std::fmt::Debug for Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Device").field("info", &self.info).finish()
    }
}

fn type_name(t: vk::PhysicalDeviceType) -> &'static str {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual",
        vk::PhysicalDeviceType::CPU => "cpu",
        _ => "other",
    }
}

fn type_rank(t: vk::PhysicalDeviceType) -> u32 {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

fn version(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}

fn c_str(s: Result<&CStr, std::ffi::FromBytesUntilNulError>) -> String {
    s.map(|c| c.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// One candidate physical device.
#[derive(Clone)]
struct Candidate {
    physical: vk::PhysicalDevice,
    props: vk::PhysicalDeviceProperties,
    name: String,
    queue_family: Option<u32>,
}

/// The device [`Device::new`] would open, without opening it (no logical device, no
/// pipelines): what `auto` backend selection asks before deciding.
pub fn probe(selector: Option<&str>) -> BackendResult<DeviceInfo> {
    let (_entry, instance) = Device::instance()?;
    let picked = Device::pick(&instance, selector).map(|(_, info)| info);
    // SAFETY: nothing was created from the instance, and it is not used again.
    unsafe { instance.destroy_instance(None) };
    picked
}

impl Device {
    /// Loads the loader, makes an instance and opens the device `selector` names (an index
    /// or a case-insensitive part of the name), or by default the best kind there is.
    pub fn new(selector: Option<&str>) -> BackendResult<Self> {
        let (entry, instance) = Self::instance()?;
        match Self::open(entry, instance.clone(), selector) {
            Ok(d) => Ok(d),
            Err(e) => {
                // SAFETY: nothing was created from the instance (open failed before or
                // destroyed what it made), and it is not used again.
                unsafe { instance.destroy_instance(None) };
                Err(e)
            }
        }
    }

    /// The loader and a Vulkan 1.2 instance.
    fn instance() -> BackendResult<(ash::Entry, ash::Instance)> {
        // SAFETY: loading libvulkan runs its initialisers; the Vulkan loader is a well-behaved
        // shared library, and the returned entry keeps it loaded for as long as it lives.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| {
            BackendError::Unavailable(format!("cannot load the Vulkan loader (libvulkan): {e}"))
        })?;
        // SAFETY: the entry is loaded; the call has no preconditions.
        let api = unsafe { entry.try_enumerate_instance_version() }
            .map_err(vk_error)?
            .unwrap_or(vk::API_VERSION_1_0);
        if api < vk::API_VERSION_1_2 {
            return Err(BackendError::Unavailable(format!(
                "the Vulkan loader supports {} only; 1.2 is required",
                version(api)
            )));
        }
        let app = vk::ApplicationInfo::default()
            .application_name(c"meshpad")
            .engine_name(c"meshpad-engine")
            .api_version(vk::API_VERSION_1_2);
        let create = vk::InstanceCreateInfo::default().application_info(&app);
        // SAFETY: `create` and what it points to live across the call.
        let instance = unsafe { entry.create_instance(&create, None) }.map_err(|e| {
            BackendError::Unavailable(format!("cannot create a Vulkan instance: {e}"))
        })?;
        Ok((entry, instance))
    }

    fn open(
        entry: ash::Entry,
        instance: ash::Instance,
        selector: Option<&str>,
    ) -> BackendResult<Self> {
        let (chosen, info) = Self::pick(&instance, selector)?;
        let queue_family = chosen.queue_family.unwrap_or(0);
        let physical = chosen.physical;
        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities)];
        let create = vk::DeviceCreateInfo::default().queue_create_infos(&queues);
        // SAFETY: `physical` belongs to this instance; `create` and its arrays outlive the call.
        let device =
            unsafe { instance.create_device(physical, &create, None) }.map_err(vk_error)?;
        // SAFETY: the device was created with one queue in `queue_family`.
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        Ok(Self {
            _entry: entry,
            instance,
            physical,
            device,
            queue,
            queue_family,
            info,
        })
    }

    /// The physical device `selector` names (or the best kind there is) and what it is.
    fn pick(
        instance: &ash::Instance,
        selector: Option<&str>,
    ) -> BackendResult<(Candidate, DeviceInfo)> {
        // SAFETY: the instance is valid.
        let physicals = unsafe { instance.enumerate_physical_devices() }.map_err(vk_error)?;
        let candidates: Vec<Candidate> = physicals
            .into_iter()
            .map(|physical| {
                // SAFETY: `physical` was enumerated from this instance.
                let props = unsafe { instance.get_physical_device_properties(physical) };
                // SAFETY: as above.
                let families =
                    unsafe { instance.get_physical_device_queue_family_properties(physical) };
                let queue_family = families
                    .iter()
                    .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
                    .map(|i| i as u32);
                Candidate {
                    physical,
                    name: c_str(props.device_name_as_c_str()),
                    props,
                    queue_family,
                }
            })
            .collect();
        let listing = || {
            candidates
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    format!(
                        "{i}: {} ({}, Vulkan {})",
                        c.name,
                        type_name(c.props.device_type),
                        version(c.props.api_version)
                    )
                })
                .collect::<Vec<_>>()
                .join("; ")
        };
        let usable =
            |c: &Candidate| c.props.api_version >= vk::API_VERSION_1_2 && c.queue_family.is_some();
        let chosen = match selector.map(str::trim) {
            Some(want) if !want.is_empty() => {
                let hit = match want.parse::<usize>() {
                    Ok(i) => candidates.get(i),
                    Err(_) => {
                        let w = want.to_lowercase();
                        candidates
                            .iter()
                            .find(|c| c.name.to_lowercase().contains(&w))
                    }
                };
                match hit {
                    Some(c) if usable(c) => c,
                    Some(c) => {
                        return Err(BackendError::Unavailable(format!(
                            "Vulkan device selector {want:?} (MESHPAD_VULKAN_DEVICE) chose {}, which lacks Vulkan 1.2 or a compute queue (devices: {})",
                            c.name,
                            listing()
                        )))
                    }
                    None => {
                        return Err(BackendError::Unavailable(format!(
                            "Vulkan device selector {want:?} (MESHPAD_VULKAN_DEVICE) matches no Vulkan device (devices: {})",
                            if candidates.is_empty() { "none".to_string() } else { listing() }
                        )))
                    }
                }
            }
            _ => candidates
                .iter()
                .filter(|c| usable(c))
                .min_by_key(|c| type_rank(c.props.device_type))
                .ok_or_else(|| {
                    BackendError::Unavailable(if candidates.is_empty() {
                        "no Vulkan device found".to_string()
                    } else {
                        format!(
                            "no Vulkan 1.2 device with a compute queue (devices: {})",
                            listing()
                        )
                    })
                })?,
        };
        let physical = chosen.physical;

        let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
        let mut driver = vk::PhysicalDeviceDriverProperties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default()
            .push_next(&mut subgroup)
            .push_next(&mut driver);
        // SAFETY: the chain holds structures of the 1.1/1.2 core the device supports, and they
        // outlive the call.
        unsafe { instance.get_physical_device_properties2(physical, &mut props2) };
        let limits = chosen.props.limits;
        let driver_text = format!(
            "{} {}",
            c_str(driver.driver_name_as_c_str()),
            c_str(driver.driver_info_as_c_str())
        );
        let info = DeviceInfo {
            name: chosen.name.clone(),
            device_type: type_name(chosen.props.device_type).to_string(),
            driver: driver_text.trim().to_string(),
            api_version: version(chosen.props.api_version),
            subgroup_size: subgroup.subgroup_size,
            max_shared_memory: limits.max_compute_shared_memory_size,
            max_storage_buffer_range: limits.max_storage_buffer_range,
        };
        if info.max_shared_memory < 32 * 1024 {
            return Err(BackendError::Unavailable(format!(
                "{} has {} bytes of workgroup memory; the kernels need 32 KiB",
                info.name, info.max_shared_memory
            )));
        }
        Ok((chosen.clone(), info))
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: everything made from the device has been destroyed by the owner
        // (`Shared` drops its other fields first), and the device is idle.
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
            self.instance.destroy_instance(None);
        }
    }
}

impl Device {
    /// Waits until the device has finished all work (teardown only).
    pub fn wait_idle(&self) {
        // SAFETY: the device is live; waiting has no other precondition.
        let _ = unsafe { self.device.device_wait_idle() };
    }
}

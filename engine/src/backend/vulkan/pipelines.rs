//! The compute pipelines: SPIR-V embedded from `build.rs`, one descriptor-set layout of
//! storage buffers per kernel, and a 128-byte push-constant range (the minimum every device
//! offers) for the kernel's scalar parameters. All are created once when the backend starts.
#![allow(unsafe_code)]

use std::collections::HashMap;

use ash::vk;

use super::device::Device;
use super::error::vk_error;
use crate::backend::{BackendError, BackendResult};

/// Bytes of push constants every pipeline layout declares.
pub const PUSH_BYTES: u32 = 128;

macro_rules! spv {
    ($name:literal) => {
        (
            $name,
            include_bytes!(concat!(env!("OUT_DIR"), "/", $name, ".spv")).as_slice(),
        )
    };
}

/// Every kernel: name, SPIR-V, storage buffers it binds.
fn modules() -> Vec<(&'static str, &'static [u8], u32)> {
    let with = |(n, b): (&'static str, &'static [u8]), bindings| (n, b, bindings);
    vec![
        with(spv!("matmul_f32_64"), 4),
        with(spv!("matmul_f32_32"), 4),
        with(spv!("matmul_bf16_64"), 4),
        with(spv!("matmul_bf16_32"), 4),
        with(spv!("matvec_f32_r1"), 4),
        with(spv!("matvec_f32_r2"), 4),
        with(spv!("matvec_f32_r4"), 4),
        with(spv!("matvec_f32_r8"), 4),
        with(spv!("matvec_bf16_r1"), 4),
        with(spv!("matvec_bf16_r2"), 4),
        with(spv!("matvec_bf16_r4"), 4),
        with(spv!("matvec_bf16_r8"), 4),
        with(spv!("norm"), 7),
        with(spv!("add"), 2),
        with(spv!("embed"), 3),
        with(spv!("gather"), 3),
        with(spv!("kv_store"), 4),
        with(spv!("attn_flash_d16"), 5),
        with(spv!("attn_flash_d32"), 5),
        with(spv!("attn_flash_d64"), 5),
        with(spv!("attn_flash_d128"), 5),
        with(spv!("attn_split_d16"), 5),
        with(spv!("attn_split_d32"), 5),
        with(spv!("attn_split_d64"), 5),
        with(spv!("attn_split_d128"), 5),
        with(spv!("attn_combine"), 3),
    ]
}

/// One kernel's pipeline.
#[derive(Debug)]
pub struct Pipeline {
    pub pipeline: vk::Pipeline,
    pub layout: vk::PipelineLayout,
    pub set_layout: vk::DescriptorSetLayout,
    pub bindings: u32,
}

/// All kernels by name.
#[derive(Debug, Default)]
pub struct Pipelines {
    map: HashMap<&'static str, Pipeline>,
}

impl Pipelines {
    pub fn new(dev: &Device) -> BackendResult<Self> {
        let mut p = Self::default();
        for (name, bytes, bindings) in modules() {
            match Self::create(dev, bytes, bindings) {
                Ok(pl) => {
                    p.map.insert(name, pl);
                }
                Err(e) => {
                    p.destroy(dev);
                    return Err(match e {
                        BackendError::Device(m) => {
                            BackendError::Device(format!("pipeline {name}: {m}"))
                        }
                        other => other,
                    });
                }
            }
        }
        Ok(p)
    }

    /// The pipeline of kernel `name` (a name from [`modules`]).
    pub fn get(&self, name: &str) -> &Pipeline {
        self.map
            .get(name)
            .unwrap_or_else(|| panic!("no kernel {name}"))
    }

    fn create(dev: &Device, bytes: &[u8], bindings: u32) -> BackendResult<Pipeline> {
        let d = &dev.device;
        let words = ash::util::read_spv(&mut std::io::Cursor::new(bytes))
            .map_err(|e| BackendError::Device(format!("embedded SPIR-V: {e}")))?;
        let binds: Vec<_> = (0..bindings)
            .map(|i| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(i)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let set_info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&binds);
        // SAFETY: `set_info` and `binds` outlive the call on the live device.
        let set_layout =
            unsafe { d.create_descriptor_set_layout(&set_info, None) }.map_err(vk_error)?;
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
            .offset(0)
            .size(PUSH_BYTES)];
        let layouts = [set_layout];
        let layout_info = vk::PipelineLayoutCreateInfo::default()
            .set_layouts(&layouts)
            .push_constant_ranges(&ranges);
        // SAFETY: as above; `set_layout` is live.
        let layout = match unsafe { d.create_pipeline_layout(&layout_info, None) } {
            Ok(l) => l,
            Err(e) => {
                // SAFETY: nothing uses the set layout yet.
                unsafe { d.destroy_descriptor_set_layout(set_layout, None) };
                return Err(vk_error(e));
            }
        };
        let module_info = vk::ShaderModuleCreateInfo::default().code(&words);
        // SAFETY: `words` is SPIR-V that naga produced and validated at build time.
        let module = match unsafe { d.create_shader_module(&module_info, None) } {
            Ok(m) => m,
            Err(e) => {
                // SAFETY: nothing uses the layouts yet.
                unsafe {
                    d.destroy_pipeline_layout(layout, None);
                    d.destroy_descriptor_set_layout(set_layout, None);
                }
                return Err(vk_error(e));
            }
        };
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(c"main");
        let info = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(layout)];
        // SAFETY: the module and layout are live; the create infos outlive the call.
        let made = unsafe { d.create_compute_pipelines(vk::PipelineCache::null(), &info, None) };
        // SAFETY: a pipeline does not need its module after creation.
        unsafe { d.destroy_shader_module(module, None) };
        match made {
            Ok(p) => Ok(Pipeline {
                pipeline: p[0],
                layout,
                set_layout,
                bindings,
            }),
            Err((_, e)) => {
                // SAFETY: no pipeline uses the layouts.
                unsafe {
                    d.destroy_pipeline_layout(layout, None);
                    d.destroy_descriptor_set_layout(set_layout, None);
                }
                Err(vk_error(e))
            }
        }
    }

    /// Destroys every pipeline; the device must be idle.
    pub fn destroy(&mut self, dev: &Device) {
        for (_, p) in self.map.drain() {
            // SAFETY: the caller guarantees no pending work uses these objects.
            unsafe {
                dev.device.destroy_pipeline(p.pipeline, None);
                dev.device.destroy_pipeline_layout(p.layout, None);
                dev.device.destroy_descriptor_set_layout(p.set_layout, None);
            }
        }
    }
}

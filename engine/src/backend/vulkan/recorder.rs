//! Recording: the one command buffer that operations append to, the barriers between them,
//! descriptor sets from a pool reset after every submit, the host-visible upload arena and
//! readback buffer, and buffers whose freeing waits for the work that uses them.
//!
//! Work runs only at a submit ([`Recorder::flush`], from `read` and `finish`), which waits on
//! a fence; so at any time at most one batch is in flight, and the lock around the recorder
//! (held for the whole submit) orders everything.
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use ash::vk;

use super::device::Device;
use super::error::vk_error;
use super::memory::{Buffer, Memory, MemoryLocation};
use super::pipelines::Pipeline;
use crate::backend::{BackendError, BackendResult};

/// Descriptor sets per batch before a submit is forced.
const SETS: u32 = 2048;
/// Upload arena size to start with; it doubles when a batch needs more.
const ARENA_BYTES: u64 = 1 << 20;
/// Uploads larger than this get a staging buffer of their own.
const BIG_UPLOAD: u64 = 8 << 20;
/// How long a batch may run before the device is taken to have hung.
const FENCE_TIMEOUT: Duration = Duration::from_secs(300);

/// What the recorder needs from the backend around it.
#[derive(Clone, Copy)]
pub struct Ctx<'a> {
    pub dev: &'a Device,
    pub mem: &'a Memory,
    /// Buffers of dropped objects, freed after the next completed submit.
    pub deferred: &'a Mutex<Vec<Buffer>>,
    pub lost: &'a AtomicBool,
}

impl Ctx<'_> {
    /// Records a device loss, so that every later operation fails fast.
    fn check(&self, e: BackendError) -> BackendError {
        if matches!(e, BackendError::DeviceLost(_)) {
            self.lost.store(true, Ordering::SeqCst);
        }
        e
    }
}

/// The command buffer and the resources of the batch being recorded.
#[derive(Debug)]
pub struct Recorder {
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    desc_pool: vk::DescriptorPool,
    recording: bool,
    /// Commands were recorded since the last barrier.
    dirty: bool,
    arena: Option<Buffer>,
    arena_used: u64,
    /// Bytes uploaded in this batch (arena and staging buffers).
    staged: u64,
    readback: Option<Buffer>,
    scratch: Option<Buffer>,
    /// Buffers the current batch may still use, freed once it completes.
    retired: Vec<Buffer>,
}

impl Recorder {
    pub fn new(ctx: Ctx<'_>) -> BackendResult<Self> {
        let d = &ctx.dev.device;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(ctx.dev.queue_family)
            .flags(vk::CommandPoolCreateFlags::TRANSIENT);
        // SAFETY: valid create info on the live device.
        let pool = unsafe { d.create_command_pool(&pool_info, None) }.map_err(vk_error)?;
        let mut r = Self {
            pool,
            cmd: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            desc_pool: vk::DescriptorPool::null(),
            recording: false,
            dirty: false,
            arena: None,
            arena_used: 0,
            staged: 0,
            readback: None,
            scratch: None,
            retired: Vec::new(),
        };
        if let Err(e) = r.init(ctx) {
            r.destroy(ctx);
            return Err(e);
        }
        Ok(r)
    }

    fn init(&mut self, ctx: Ctx<'_>) -> BackendResult<()> {
        let d = &ctx.dev.device;
        let alloc = vk::CommandBufferAllocateInfo::default()
            .command_pool(self.pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool is live.
        self.cmd = unsafe { d.allocate_command_buffers(&alloc) }.map_err(vk_error)?[0];
        // SAFETY: valid create info.
        self.fence =
            unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }.map_err(vk_error)?;
        let sizes = [vk::DescriptorPoolSize::default()
            .ty(vk::DescriptorType::STORAGE_BUFFER)
            .descriptor_count(SETS * 8)];
        let info = vk::DescriptorPoolCreateInfo::default()
            .max_sets(SETS)
            .pool_sizes(&sizes);
        // SAFETY: valid create info.
        self.desc_pool = unsafe { d.create_descriptor_pool(&info, None) }.map_err(vk_error)?;
        self.arena = Some(ctx.mem.buffer(
            ctx.dev,
            ARENA_BYTES,
            MemoryLocation::CpuToGpu,
            "upload arena",
        )?);
        Ok(())
    }

    fn begin(&mut self, ctx: Ctx<'_>) -> BackendResult<()> {
        if !self.recording {
            let info = vk::CommandBufferBeginInfo::default()
                .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            // SAFETY: the command buffer is in the initial state (its pool was reset after
            // the last submit completed).
            unsafe { ctx.dev.device.begin_command_buffer(self.cmd, &info) }.map_err(vk_error)?;
            self.recording = true;
            self.dirty = false;
        }
        Ok(())
    }

    /// Makes everything recorded so far visible to the next command.
    fn barrier(&mut self, ctx: Ctx<'_>) {
        if !self.dirty {
            return;
        }
        let stages = vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER;
        let mb = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(
                vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_READ
                    | vk::AccessFlags::TRANSFER_WRITE,
            )];
        // SAFETY: the command buffer is recording (callers ran `begin`).
        unsafe {
            ctx.dev.device.cmd_pipeline_barrier(
                self.cmd,
                stages,
                stages,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            )
        };
        self.dirty = false;
    }

    /// Starts a command that depends on everything before it.
    fn command(&mut self, ctx: Ctx<'_>) -> BackendResult<()> {
        self.begin(ctx)?;
        self.barrier(ctx);
        self.dirty = true;
        Ok(())
    }

    fn descriptor_set(&mut self, ctx: Ctx<'_>, p: &Pipeline) -> BackendResult<vk::DescriptorSet> {
        let layouts = [p.set_layout];
        let info = vk::DescriptorSetAllocateInfo::default()
            .descriptor_pool(self.desc_pool)
            .set_layouts(&layouts);
        for attempt in 0..2 {
            // SAFETY: the pool and layout are live; sets are not freed individually.
            match unsafe { ctx.dev.device.allocate_descriptor_sets(&info) } {
                Ok(s) => return Ok(s[0]),
                Err(vk::Result::ERROR_OUT_OF_POOL_MEMORY | vk::Result::ERROR_FRAGMENTED_POOL)
                    if attempt == 0 =>
                {
                    // The pool is sized for a batch; a longer one runs what it has first. The
                    // operation being recorded may have uploaded already: keep the arena.
                    self.flush_inner(ctx, true)?;
                }
                Err(e) => return Err(vk_error(e)),
            }
        }
        Err(BackendError::Device("descriptor pool exhausted".into()))
    }

    /// Records `p` over `buffers` (bound whole, in binding order) with push constants
    /// `push`, `groups` workgroups.
    pub fn dispatch(
        &mut self,
        ctx: Ctx<'_>,
        p: &Pipeline,
        buffers: &[vk::Buffer],
        push: &[u32],
        groups: [u32; 3],
    ) -> BackendResult<()> {
        assert_eq!(buffers.len(), p.bindings as usize, "kernel bindings");
        assert!(push.len() * 4 <= super::pipelines::PUSH_BYTES as usize);
        if groups.contains(&0) {
            return Ok(());
        }
        let set = self.descriptor_set(ctx, p)?;
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = buffers
            .iter()
            .map(|&b| {
                [vk::DescriptorBufferInfo::default()
                    .buffer(b)
                    .offset(0)
                    .range(vk::WHOLE_SIZE)]
            })
            .collect();
        let writes: Vec<vk::WriteDescriptorSet<'_>> = infos
            .iter()
            .enumerate()
            .map(|(i, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(i as u32)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .buffer_info(info)
            })
            .collect();
        // SAFETY: the set is fresh from the pool and not in use; the buffers are live.
        unsafe { ctx.dev.device.update_descriptor_sets(&writes, &[]) };
        self.command(ctx)?;
        let bytes: Vec<u8> = push.iter().flat_map(|w| w.to_le_bytes()).collect();
        let d = &ctx.dev.device;
        // SAFETY: recording; pipeline, layout and set are live and compatible, the push
        // range lies within the layout's, and the buffers stay alive until the batch
        // completes (owners defer their freeing).
        unsafe {
            d.cmd_bind_pipeline(self.cmd, vk::PipelineBindPoint::COMPUTE, p.pipeline);
            d.cmd_bind_descriptor_sets(
                self.cmd,
                vk::PipelineBindPoint::COMPUTE,
                p.layout,
                0,
                &[set],
                &[],
            );
            if !bytes.is_empty() {
                d.cmd_push_constants(self.cmd, p.layout, vk::ShaderStageFlags::COMPUTE, 0, &bytes);
            }
            d.cmd_dispatch(self.cmd, groups[0], groups[1], groups[2]);
        }
        Ok(())
    }

    /// Records a buffer-to-buffer copy.
    pub fn copy(
        &mut self,
        ctx: Ctx<'_>,
        src: vk::Buffer,
        dst: vk::Buffer,
        regions: &[vk::BufferCopy],
    ) -> BackendResult<()> {
        let regions: Vec<_> = regions.iter().copied().filter(|r| r.size > 0).collect();
        if regions.is_empty() {
            return Ok(());
        }
        self.command(ctx)?;
        // SAFETY: recording; the regions lie within both live buffers (callers check).
        unsafe { ctx.dev.device.cmd_copy_buffer(self.cmd, src, dst, &regions) };
        Ok(())
    }

    /// Records zeroing `size` bytes of `dst` from `offset` (both multiples of 4).
    pub fn zero(
        &mut self,
        ctx: Ctx<'_>,
        dst: vk::Buffer,
        offset: u64,
        size: u64,
    ) -> BackendResult<()> {
        if size == 0 {
            return Ok(());
        }
        self.command(ctx)?;
        // SAFETY: recording; the range lies within the live buffer and is 4-byte aligned.
        unsafe {
            ctx.dev
                .device
                .cmd_fill_buffer(self.cmd, dst, offset, size, 0)
        };
        Ok(())
    }

    /// Copies `bytes` into host-visible memory that the current batch can read: returns the
    /// buffer and the byte offset (a multiple of 256).
    pub fn upload(&mut self, ctx: Ctx<'_>, bytes: &[u8]) -> BackendResult<(vk::Buffer, u64)> {
        let len = bytes.len() as u64;
        self.staged += len;
        if len > BIG_UPLOAD {
            let mut b = ctx
                .mem
                .buffer(ctx.dev, len, MemoryLocation::CpuToGpu, "staging")?;
            write_mapped(&mut b, 0, bytes)?;
            let raw = b.raw;
            self.retired.push(b);
            return Ok((raw, 0));
        }
        let size = self.arena.as_ref().map_or(0, |a| a.size);
        if self.arena_used + len > size {
            let grown = (size * 2)
                .max(ARENA_BYTES)
                .max((len * 2).next_power_of_two());
            let fresh = ctx
                .mem
                .buffer(ctx.dev, grown, MemoryLocation::CpuToGpu, "upload arena")?;
            if let Some(old) = self.arena.replace(fresh) {
                self.retired.push(old);
            }
            self.arena_used = 0;
        }
        let at = self.arena_used;
        let arena = self
            .arena
            .as_mut()
            .ok_or_else(|| BackendError::Device("no upload arena".into()))?;
        write_mapped(arena, at, bytes)?;
        self.arena_used = (at + len).next_multiple_of(256);
        Ok((arena.raw, at))
    }

    /// A device-local buffer of at least `bytes` for a kernel's intermediate results; its
    /// contents last until the next call.
    pub fn scratch(&mut self, ctx: Ctx<'_>, bytes: u64) -> BackendResult<vk::Buffer> {
        if self.scratch.as_ref().is_none_or(|s| s.size < bytes) {
            let b = ctx.mem.buffer(
                ctx.dev,
                bytes.next_power_of_two(),
                MemoryLocation::GpuOnly,
                "scratch",
            )?;
            if let Some(old) = self.scratch.replace(b) {
                self.retired.push(old);
            }
        }
        Ok(self.scratch.as_ref().map_or(vk::Buffer::null(), |s| s.raw))
    }

    /// Bytes uploaded since the last submit: host-visible memory held until it completes.
    pub fn staged(&self) -> u64 {
        self.staged
    }

    /// Runs everything recorded and waits for it.
    pub fn flush(&mut self, ctx: Ctx<'_>) -> BackendResult<()> {
        self.flush_inner(ctx, false)
    }

    fn flush_inner(&mut self, ctx: Ctx<'_>, keep_uploads: bool) -> BackendResult<()> {
        if ctx.lost.load(Ordering::SeqCst) {
            return Err(BackendError::DeviceLost(
                "the Vulkan device was lost earlier".into(),
            ));
        }
        if self.recording {
            let r = self.submit(ctx);
            if let Err(e) = r {
                return Err(ctx.check(e));
            }
        }
        if !keep_uploads {
            self.arena_used = 0;
            self.staged = 0;
        }
        for b in self.retired.drain(..) {
            ctx.mem.free(ctx.dev, b);
        }
        let dropped: Vec<Buffer> =
            std::mem::take(&mut *ctx.deferred.lock().unwrap_or_else(|p| p.into_inner()));
        for b in dropped {
            ctx.mem.free(ctx.dev, b);
        }
        Ok(())
    }

    fn submit(&mut self, ctx: Ctx<'_>) -> BackendResult<()> {
        let d = &ctx.dev.device;
        let mb = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ)];
        // SAFETY: recording; then the buffer is ended and submitted once with the fence,
        // which is unsignalled (reset after every wait).
        let submitted = unsafe {
            d.cmd_pipeline_barrier(
                self.cmd,
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            );
            d.end_command_buffer(self.cmd).and_then(|()| {
                let cmds = [self.cmd];
                let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
                d.queue_submit(ctx.dev.queue, &submit, self.fence)
            })
        };
        if let Err(e) = submitted {
            self.reset(ctx);
            return Err(vk_error(e));
        }
        // SAFETY: the fence belongs to this device and was just submitted.
        let waited =
            unsafe { d.wait_for_fences(&[self.fence], true, FENCE_TIMEOUT.as_nanos() as u64) };
        match waited {
            Ok(()) => {
                self.reset(ctx);
                Ok(())
            }
            Err(vk::Result::TIMEOUT) => Err(BackendError::DeviceLost(format!(
                "a command batch ran longer than {} s",
                FENCE_TIMEOUT.as_secs()
            ))),
            Err(e) => Err(vk_error(e)),
        }
    }

    /// Returns the command buffer, fence and descriptor pool to their initial state; the
    /// batch is complete or was never submitted.
    fn reset(&mut self, ctx: Ctx<'_>) {
        let d = &ctx.dev.device;
        // SAFETY: nothing recorded is pending (see above), so the pool's command buffer and
        // descriptor sets are not in use.
        unsafe {
            let _ = d.reset_fences(&[self.fence]);
            let _ = d.reset_command_pool(self.pool, vk::CommandPoolResetFlags::empty());
            let _ = d.reset_descriptor_pool(self.desc_pool, vk::DescriptorPoolResetFlags::empty());
        }
        self.recording = false;
        self.dirty = false;
    }

    /// Records a copy of `out.len()` bytes of `src` from `offset`, runs the batch and copies
    /// the bytes into `out`.
    pub fn read(
        &mut self,
        ctx: Ctx<'_>,
        src: vk::Buffer,
        offset: u64,
        out: &mut [u8],
    ) -> BackendResult<()> {
        let len = out.len() as u64;
        if self.readback.as_ref().is_none_or(|b| b.size < len) {
            let b = ctx.mem.buffer(
                ctx.dev,
                len.next_power_of_two(),
                MemoryLocation::GpuToCpu,
                "readback",
            )?;
            if let Some(old) = self.readback.replace(b) {
                self.retired.push(old);
            }
        }
        let dst = self.readback.as_ref().map_or(vk::Buffer::null(), |b| b.raw);
        self.copy(
            ctx,
            src,
            dst,
            &[vk::BufferCopy {
                src_offset: offset,
                dst_offset: 0,
                size: len,
            }],
        )?;
        self.flush(ctx)?;
        let mapped = self
            .readback
            .as_ref()
            .and_then(Buffer::mapped)
            .ok_or_else(|| BackendError::Device("readback buffer is not host-visible".into()))?;
        out.copy_from_slice(&mapped[..out.len()]);
        Ok(())
    }

    /// Frees everything; the device must be idle.
    pub fn destroy(&mut self, ctx: Ctx<'_>) {
        for b in self
            .retired
            .drain(..)
            .chain(self.arena.take())
            .chain(self.readback.take())
            .chain(self.scratch.take())
        {
            ctx.mem.free(ctx.dev, b);
        }
        let d = &ctx.dev.device;
        // SAFETY: the device is idle (caller), so none of these objects is in use; null
        // handles are ignored by the destroy functions.
        unsafe {
            d.destroy_descriptor_pool(self.desc_pool, None);
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.pool, None);
        }
    }
}

fn write_mapped(buf: &mut Buffer, at: u64, bytes: &[u8]) -> BackendResult<()> {
    let map = buf
        .mapped_mut()
        .ok_or_else(|| BackendError::Device("upload buffer is not host-visible".into()))?;
    let at = at as usize;
    map[at..at + bytes.len()].copy_from_slice(bytes);
    Ok(())
}

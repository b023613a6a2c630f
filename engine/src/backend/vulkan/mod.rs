//! The Vulkan backend: the engine's operations as WGSL compute kernels (compiled to SPIR-V at
//! build time) on any Vulkan 1.2 device, through `ash` with libvulkan loaded at run time.
//!
//! Operations record into one command buffer; `read` and `finish` submit it and wait, so a
//! forward step is one submit. Weights live in device-local memory (bf16 stays bf16, two per
//! word), tensors and KV caches too; host-visible memory is only for uploads and readbacks.
//! This file is safe code: sizes are checked here, Vulkan is touched only in the submodules
//! (`device`, `memory`, `pipelines`, `recorder`), and `kernels` picks variants and grids.

mod device;
mod error;
mod kernels;
mod memory;
mod pipelines;
mod recorder;

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use ash::vk;

use self::device::Device;
pub use self::device::{probe, DeviceInfo};
use self::kernels::{KvShape, LinearShape, HEAD_VARIANTS, K};
use self::memory::{Buffer, Memory, MemoryLocation};
use self::pipelines::Pipelines;
use self::recorder::{Ctx, Recorder};
use super::{Act, AttnSeq, Backend, BackendError, BackendResult};
use crate::weights::TensorData;

/// Everything the backend and its objects share; dropped when the last object goes.
struct Shared {
    pipes: Pipelines,
    rec: Mutex<Recorder>,
    deferred: Mutex<Vec<Buffer>>,
    mem: Memory,
    lost: AtomicBool,
    // Last: destroyed after everything made from it.
    dev: Device,
}

impl Shared {
    fn ctx(&self) -> Ctx<'_> {
        Ctx {
            dev: &self.dev,
            mem: &self.mem,
            deferred: &self.deferred,
            lost: &self.lost,
        }
    }

    /// The recorder, or `DeviceLost` once the device is gone.
    fn lock(&self) -> BackendResult<MutexGuard<'_, Recorder>> {
        if self.lost.load(Ordering::SeqCst) {
            return Err(BackendError::DeviceLost(
                "the Vulkan device was lost earlier".into(),
            ));
        }
        Ok(self.rec.lock().unwrap_or_else(|p| p.into_inner()))
    }

    fn buffer(&self, bytes: u64, name: &str) -> BackendResult<Buffer> {
        if bytes > u64::from(self.dev.info.max_storage_buffer_range) {
            return Err(BackendError::OutOfMemory { bytes });
        }
        self.mem
            .buffer(&self.dev, bytes, MemoryLocation::GpuOnly, name)
    }

    /// Frees `b` after the work recorded so far has run.
    fn defer(&self, b: Buffer) {
        self.deferred
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(b);
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        self.dev.wait_idle();
        let ctx = Ctx {
            dev: &self.dev,
            mem: &self.mem,
            deferred: &self.deferred,
            lost: &self.lost,
        };
        self.rec
            .get_mut()
            .unwrap_or_else(|p| p.into_inner())
            .destroy(ctx);
        let dropped = std::mem::take(self.deferred.get_mut().unwrap_or_else(|p| p.into_inner()));
        for b in dropped {
            self.mem.free(&self.dev, b);
        }
        self.pipes.destroy(&self.dev);
        self.mem.release();
    }
}

/// The Vulkan backend; see the module docs.
#[derive(Clone)]
pub struct VulkanBackend {
    s: Arc<Shared>,
}

impl fmt::Debug for VulkanBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VulkanBackend")
            .field("device", &self.s.dev.info)
            .finish()
    }
}

/// An f32 tensor `[rows, cols]` in device memory with room for `cap` rows.
pub struct VulkanTensor {
    buf: Option<Buffer>,
    rows: usize,
    cols: usize,
    cap: usize,
    s: Arc<Shared>,
}

/// A weight matrix `[rows, cols]` in device memory, rows padded to `ks` values (f32, or bf16
/// two per word).
pub struct VulkanMatrix {
    buf: Option<Buffer>,
    rows: usize,
    cols: usize,
    ks: usize,
    bf16: bool,
    s: Arc<Shared>,
}

/// Keys and values of `slots` sequences, f32, laid out `[slot][layer][head][position][dh]`.
pub struct VulkanKvCache {
    k: Option<Buffer>,
    v: Option<Buffer>,
    shape: KvShape,
    slots: usize,
    s: Arc<Shared>,
}

fn raw(b: &Option<Buffer>) -> vk::Buffer {
    b.as_ref().map_or(vk::Buffer::null(), |b| b.raw)
}

impl VulkanTensor {
    fn raw(&self) -> vk::Buffer {
        raw(&self.buf)
    }
}

impl VulkanMatrix {
    fn raw(&self) -> vk::Buffer {
        raw(&self.buf)
    }
}

macro_rules! deferred_drop {
    ($t:ty, $($f:ident),+) => {
        impl Drop for $t {
            fn drop(&mut self) {
                $(if let Some(b) = self.$f.take() {
                    self.s.defer(b);
                })+
            }
        }
    };
}
deferred_drop!(VulkanTensor, buf);
deferred_drop!(VulkanMatrix, buf);
deferred_drop!(VulkanKvCache, k, v);

impl fmt::Debug for VulkanTensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "VulkanTensor[{}x{} cap {}]",
            self.rows, self.cols, self.cap
        )
    }
}

impl fmt::Debug for VulkanMatrix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = if self.bf16 { "bf16" } else { "f32" };
        write!(f, "VulkanMatrix[{}x{} {t}]", self.rows, self.cols)
    }
}

impl fmt::Debug for VulkanKvCache {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "VulkanKvCache[{:?} x{} slots]", self.shape, self.slots)
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl VulkanBackend {
    /// Opens the Vulkan device (see [`DeviceInfo`]; `MESHPAD_VULKAN_DEVICE` picks one by
    /// index or name) and creates every pipeline. `Unavailable` where there is no loader or no
    /// usable device.
    pub fn new() -> BackendResult<Self> {
        let selector = std::env::var(super::select::VULKAN_DEVICE_ENV).ok();
        Self::with_device(selector.as_deref())
    }

    /// As [`VulkanBackend::new`] on the device `selector` names (an index into the
    /// enumeration, or a case-insensitive part of the device name); `None` picks the best
    /// kind there is. A selector that matches nothing is `Unavailable`, naming the devices.
    pub fn with_device(selector: Option<&str>) -> BackendResult<Self> {
        let dev = Device::new(selector)?;
        let mem = Memory::new(&dev)?;
        let deferred = Mutex::new(Vec::new());
        let lost = AtomicBool::new(false);
        let ctx = Ctx {
            dev: &dev,
            mem: &mem,
            deferred: &deferred,
            lost: &lost,
        };
        let mut rec = Recorder::new(ctx)?;
        let pipes = match Pipelines::new(&dev) {
            Ok(p) => p,
            Err(e) => {
                rec.destroy(ctx);
                return Err(e);
            }
        };
        Ok(Self {
            s: Arc::new(Shared {
                pipes,
                rec: Mutex::new(rec),
                deferred,
                mem,
                lost,
                dev,
            }),
        })
    }

    /// The device in use.
    pub fn info(&self) -> &DeviceInfo {
        &self.s.dev.info
    }

    fn tensor_buf(&self, rows: usize, cols: usize) -> BackendResult<VulkanTensor> {
        let buf = self.s.buffer((rows * cols * 4) as u64, "tensor")?;
        Ok(VulkanTensor {
            buf: Some(buf),
            rows,
            cols,
            cap: rows,
            s: Arc::clone(&self.s),
        })
    }

    /// Runs `f` with the recorder borrowed for one operation.
    fn with<T>(&self, f: impl FnOnce(&mut K<'_>) -> BackendResult<T>) -> BackendResult<T> {
        let mut rec = self.s.lock()?;
        let mut k = K {
            rec: &mut rec,
            ctx: self.s.ctx(),
            pipes: &self.s.pipes,
        };
        let r = f(&mut k);
        if let Err(BackendError::DeviceLost(_)) = &r {
            self.s.lost.store(true, Ordering::SeqCst);
        }
        r
    }

    fn check_tensor(&self, t: &VulkanTensor) {
        assert!(
            Arc::ptr_eq(&self.s, &t.s),
            "tensor of another Vulkan backend"
        );
    }
}

/// Uploaded bytes after which loading weights submits what it has recorded.
const STAGING_FLUSH: u64 = 64 << 20;

fn bytes(n: usize) -> u64 {
    (n * 4) as u64
}

impl Backend for VulkanBackend {
    type Matrix = VulkanMatrix;
    type Tensor = VulkanTensor;
    type KvCache = VulkanKvCache;

    fn name(&self) -> String {
        let i = &self.s.dev.info;
        format!(
            "vulkan {} sg{} smem{}K",
            i.name,
            i.subgroup_size,
            i.max_shared_memory / 1024
        )
    }

    fn matrix(&self, rows: usize, cols: usize, data: &TensorData) -> BackendResult<VulkanMatrix> {
        let ks = cols.next_multiple_of(8);
        let (bf16, host): (bool, Vec<u8>) = match data {
            TensorData::F32(v) => {
                assert!(v.len() >= rows * cols, "matrix: data size");
                let mut b = vec![0u8; rows * ks * 4];
                for r in 0..rows {
                    b[r * ks * 4..(r * ks + cols) * 4]
                        .copy_from_slice(&f32_bytes(&v[r * cols..(r + 1) * cols]));
                }
                (false, b)
            }
            TensorData::Bf16(v) => {
                assert!(v.len() >= rows * cols, "matrix: data size");
                // bf16 values as stored, in little-endian u16 order: the shader reads word
                // `i / 2` and takes the low half for even `i`.
                let mut b = vec![0u8; rows * ks * 2];
                for r in 0..rows {
                    for (c, x) in v[r * cols..(r + 1) * cols].iter().enumerate() {
                        b[(r * ks + c) * 2..(r * ks + c) * 2 + 2].copy_from_slice(&x.to_le_bytes());
                    }
                }
                (true, b)
            }
        };
        let buf = self.s.buffer(host.len() as u64, "matrix")?;
        let m = VulkanMatrix {
            buf: Some(buf),
            rows,
            cols,
            ks,
            bf16,
            s: Arc::clone(&self.s),
        };
        let dst = m.raw();
        self.with(|k| {
            let (src, off) = k.rec.upload(k.ctx, &host)?;
            k.rec.copy(
                k.ctx,
                src,
                dst,
                &[vk::BufferCopy {
                    src_offset: off,
                    dst_offset: 0,
                    size: host.len() as u64,
                }],
            )?;
            // Loading a large model would otherwise hold a host-visible copy of every weight
            // until the first read.
            if k.rec.staged() > STAGING_FLUSH {
                k.rec.flush(k.ctx)?;
            }
            Ok(())
        })?;
        Ok(m)
    }

    fn tensor(&self, rows: usize, cols: usize) -> BackendResult<VulkanTensor> {
        let t = self.tensor_buf(rows, cols)?;
        let dst = t.raw();
        self.with(|k| k.rec.zero(k.ctx, dst, 0, vk::WHOLE_SIZE))?;
        Ok(t)
    }

    fn tensor_from(&self, rows: usize, cols: usize, data: &[f32]) -> BackendResult<VulkanTensor> {
        let mut t = self.tensor(rows, cols)?;
        self.write(&mut t, 0, &data[..rows * cols])?;
        Ok(t)
    }

    fn rows(&self, t: &VulkanTensor) -> usize {
        t.rows
    }

    fn set_rows(&self, t: &mut VulkanTensor, rows: usize) -> BackendResult<()> {
        if rows > t.cap {
            let cap = rows.max(t.cap + t.cap / 2);
            let fresh = self.s.buffer(bytes(cap * t.cols), "tensor")?;
            let (old_raw, new_raw) = (t.raw(), fresh.raw);
            let old_bytes = bytes(t.cap * t.cols);
            let new_bytes = fresh.size;
            self.with(|k| {
                k.rec.zero(k.ctx, new_raw, 0, new_bytes)?;
                k.rec.copy(
                    k.ctx,
                    old_raw,
                    new_raw,
                    &[vk::BufferCopy {
                        src_offset: 0,
                        dst_offset: 0,
                        size: old_bytes,
                    }],
                )
            })?;
            if let Some(old) = t.buf.replace(fresh) {
                self.s.defer(old);
            }
            t.cap = cap;
        }
        t.rows = rows;
        Ok(())
    }

    fn write(&self, t: &mut VulkanTensor, row0: usize, data: &[f32]) -> BackendResult<()> {
        assert!(
            row0 * t.cols + data.len() <= t.rows * t.cols,
            "write: out of range"
        );
        if data.is_empty() {
            return Ok(());
        }
        let dst = t.raw();
        let host = f32_bytes(data);
        self.with(|k| {
            let (src, off) = k.rec.upload(k.ctx, &host)?;
            k.rec.copy(
                k.ctx,
                src,
                dst,
                &[vk::BufferCopy {
                    src_offset: off,
                    dst_offset: bytes(row0 * t.cols),
                    size: host.len() as u64,
                }],
            )
        })
    }

    fn read(&self, t: &VulkanTensor, row0: usize, out: &mut [f32]) -> BackendResult<()> {
        assert!(
            row0 * t.cols + out.len() <= t.rows * t.cols,
            "read: out of range"
        );
        if out.is_empty() {
            return self.finish();
        }
        let src = t.raw();
        let mut host = vec![0u8; out.len() * 4];
        self.with(|k| k.rec.read(k.ctx, src, bytes(row0 * t.cols), &mut host))?;
        for (o, c) in out.iter_mut().zip(host.chunks_exact(4)) {
            *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    }

    fn finish(&self) -> BackendResult<()> {
        self.with(|k| k.rec.flush(k.ctx))
    }

    fn copy_rows(
        &self,
        src: &VulkanTensor,
        src_row0: usize,
        rows: usize,
        dst: &mut VulkanTensor,
        dst_row0: usize,
    ) -> BackendResult<()> {
        let d = src.cols;
        assert_eq!(d, dst.cols, "copy_rows: width");
        assert!(
            src_row0 + rows <= src.rows && dst_row0 + rows <= dst.rows,
            "copy_rows: range"
        );
        let (s, t) = (src.raw(), dst.raw());
        self.with(|k| {
            k.rec.copy(
                k.ctx,
                s,
                t,
                &[vk::BufferCopy {
                    src_offset: bytes(src_row0 * d),
                    dst_offset: bytes(dst_row0 * d),
                    size: bytes(rows * d),
                }],
            )
        })
    }

    fn embed(
        &self,
        tables: &[&VulkanTensor],
        ids: &[u32],
        out: &mut VulkanTensor,
    ) -> BackendResult<()> {
        let (d, rows, n) = (out.cols, out.rows, tables.len());
        assert!(ids.len() >= rows * n, "embed: ids");
        for (j, t) in tables.iter().enumerate() {
            assert_eq!(t.cols, d, "embed: table width");
            for r in 0..rows {
                assert!((ids[r * n + j] as usize) < t.rows, "embed: id out of range");
            }
        }
        let o = out.raw();
        if n == 0 {
            return self.with(|k| k.rec.zero(k.ctx, o, 0, bytes(rows * d)));
        }
        if rows == 0 {
            return Ok(());
        }
        self.with(|k| {
            let ids = k.upload_words(&ids[..rows * n])?;
            for (j, t) in tables.iter().enumerate() {
                k.embed(rows, d, n, j, t.raw(), ids, o)?;
            }
            Ok(())
        })
    }

    fn add(&self, x: &mut VulkanTensor, y: &VulkanTensor) -> BackendResult<()> {
        assert!(x.cols == y.cols && y.rows >= x.rows, "add: shape");
        let n = x.rows * x.cols;
        if n == 0 {
            return Ok(());
        }
        let (xb, yb) = (x.raw(), y.raw());
        self.with(|k| k.add(n, xb, yb))
    }

    fn linear(
        &self,
        x: &VulkanTensor,
        w: &VulkanMatrix,
        bias: Option<&VulkanTensor>,
        act: Act,
        out: &mut VulkanTensor,
    ) -> BackendResult<()> {
        self.check_tensor(x);
        assert_eq!(x.cols, w.cols, "linear: input width");
        assert_eq!(out.cols, w.rows, "linear: output width");
        if let Some(b) = bias {
            assert!(b.rows * b.cols >= w.rows, "linear: bias size");
        }
        let m = x.rows;
        self.set_rows(out, m)?;
        let shape = LinearShape {
            m,
            n: w.rows,
            k: w.cols,
            ks: w.ks,
            bf16: w.bf16,
        };
        let (xb, wb, bb, ob) = (x.raw(), w.raw(), bias.map(VulkanTensor::raw), out.raw());
        self.with(|k| k.linear(shape, xb, wb, bb, act, ob))
    }

    fn layer_norm(
        &self,
        x: &VulkanTensor,
        w: &VulkanTensor,
        b: &VulkanTensor,
        eps: f32,
        out: &mut VulkanTensor,
    ) -> BackendResult<()> {
        let (rows, d) = (x.rows, x.cols);
        assert_eq!(out.cols, d, "layer_norm: width");
        self.set_rows(out, rows)?;
        let (xb, wb, bb, ob) = (x.raw(), w.raw(), b.raw(), out.raw());
        self.with(|k| k.norm(0, rows, d, eps, 0.0, [xb, xb, wb, bb, ob, xb, xb], 0))
    }

    fn add_layer_norm(
        &self,
        x: &mut VulkanTensor,
        delta: &VulkanTensor,
        w: &VulkanTensor,
        b: &VulkanTensor,
        eps: f32,
        out: &mut VulkanTensor,
    ) -> BackendResult<()> {
        let (rows, d) = (x.rows, x.cols);
        assert!(
            out.cols == d && delta.cols == d && delta.rows >= rows,
            "add_layer_norm: shape"
        );
        self.set_rows(out, rows)?;
        let (xb, db, wb, bb, ob) = (x.raw(), delta.raw(), w.raw(), b.raw(), out.raw());
        self.with(|k| k.norm(1, rows, d, eps, 0.0, [xb, db, wb, bb, ob, xb, xb], 0))
    }

    fn spec_mix(
        &self,
        x: &VulkanTensor,
        table: &VulkanTensor,
        ids: &[u32],
        alpha: f32,
        w: &VulkanTensor,
        b: &VulkanTensor,
        eps: f32,
        out: &mut VulkanTensor,
    ) -> BackendResult<()> {
        let (rows, d) = (x.rows, x.cols);
        assert!(
            out.cols == d && table.cols == d && ids.len() >= rows,
            "spec_mix: shape"
        );
        assert!(
            ids[..rows].iter().all(|&i| (i as usize) < table.rows),
            "spec_mix: id out of range"
        );
        self.set_rows(out, rows)?;
        if rows == 0 {
            return Ok(());
        }
        let (xb, tb, wb, bb, ob) = (x.raw(), table.raw(), w.raw(), b.raw(), out.raw());
        self.with(|k| {
            let (ib, off) = k.upload_words(&ids[..rows])?;
            k.norm(2, rows, d, eps, alpha, [xb, xb, wb, bb, ob, tb, ib], off)
        })
    }

    fn gather_rows(
        &self,
        x: &VulkanTensor,
        starts: &[usize],
        width: usize,
        out: &mut VulkanTensor,
    ) -> BackendResult<()> {
        let d = x.cols;
        assert_eq!(out.cols, d * width, "gather_rows: output width");
        assert!(
            starts.iter().all(|&s| s + width <= x.rows),
            "gather_rows: range"
        );
        self.set_rows(out, starts.len())?;
        if starts.is_empty() || width == 0 || d == 0 {
            return Ok(());
        }
        let st: Vec<u32> = starts.iter().map(|&s| s as u32).collect();
        let (xb, ob) = (x.raw(), out.raw());
        self.with(|k| {
            let s = k.upload_words(&st)?;
            k.gather(st.len(), d * width, d, xb, s, ob)
        })
    }

    fn kv_cache(
        &self,
        layers: usize,
        heads: usize,
        head_dim: usize,
        capacity: usize,
        slots: usize,
    ) -> BackendResult<VulkanKvCache> {
        if head_dim > HEAD_VARIANTS[HEAD_VARIANTS.len() - 1] {
            return Err(BackendError::Device(format!(
                "head size {head_dim} exceeds the attention kernels' {}",
                HEAD_VARIANTS[HEAD_VARIANTS.len() - 1]
            )));
        }
        let mut c = VulkanKvCache {
            k: None,
            v: None,
            shape: KvShape {
                layers,
                heads,
                dh: head_dim,
                cap: capacity.div_ceil(32).max(1) * 32,
            },
            slots: 0,
            s: Arc::clone(&self.s),
        };
        self.kv_ensure_slots(&mut c, slots.max(1))?;
        Ok(c)
    }

    fn kv_ensure_slots(&self, cache: &mut VulkanKvCache, slots: usize) -> BackendResult<()> {
        if slots <= cache.slots && cache.k.is_some() {
            return Ok(());
        }
        let sh = cache.shape;
        let per = bytes(sh.layers * sh.heads * sh.cap * sh.dh);
        let total = per * slots as u64;
        let old = cache.slots as u64 * per;
        let k = self.s.buffer(total, "kv keys")?;
        let v = self.s.buffer(total, "kv values")?;
        let (kn, vn) = (k.raw, v.raw);
        let (ko, vo) = (raw(&cache.k), raw(&cache.v));
        let r = self.with(|kk| {
            kk.rec.zero(kk.ctx, kn, 0, vk::WHOLE_SIZE)?;
            kk.rec.zero(kk.ctx, vn, 0, vk::WHOLE_SIZE)?;
            if old > 0 {
                let region = [vk::BufferCopy {
                    src_offset: 0,
                    dst_offset: 0,
                    size: old,
                }];
                kk.rec.copy(kk.ctx, ko, kn, &region)?;
                kk.rec.copy(kk.ctx, vo, vn, &region)?;
            }
            Ok(())
        });
        if let Err(e) = r {
            self.s.defer(k);
            self.s.defer(v);
            return Err(e);
        }
        for b in [cache.k.replace(k), cache.v.replace(v)]
            .into_iter()
            .flatten()
        {
            self.s.defer(b);
        }
        cache.slots = slots;
        Ok(())
    }

    fn kv_copy_prefix(
        &self,
        src: Option<&VulkanKvCache>,
        src_slot: usize,
        dst: &mut VulkanKvCache,
        dst_slot: usize,
        positions: usize,
    ) -> BackendResult<()> {
        let sh = dst.shape;
        let (src_slots, same_shape) = src.map_or((dst.slots, true), |s| {
            (
                s.slots,
                (s.shape.layers, s.shape.heads, s.shape.dh, s.shape.cap)
                    == (sh.layers, sh.heads, sh.dh, sh.cap),
            )
        });
        assert!(
            same_shape
                && src_slot < src_slots
                && dst_slot < dst.slots
                && positions <= sh.cap
                && (src.is_some() || src_slot != dst_slot),
            "kv_copy_prefix: bad slot, shape or length"
        );
        // `[slot][layer][head][position][dh]`: one region per (layer, head).
        let block = sh.cap * sh.dh;
        let regions: Vec<vk::BufferCopy> = (0..sh.layers * sh.heads)
            .map(|lh| vk::BufferCopy {
                src_offset: bytes((src_slot * sh.layers * sh.heads + lh) * block),
                dst_offset: bytes((dst_slot * sh.layers * sh.heads + lh) * block),
                size: bytes(positions * sh.dh),
            })
            .collect();
        let (sk, sv) = match src {
            Some(s) => (raw(&s.k), raw(&s.v)),
            None => (raw(&dst.k), raw(&dst.v)),
        };
        let (dk, dv) = (raw(&dst.k), raw(&dst.v));
        self.with(|k| {
            k.rec.copy(k.ctx, sk, dk, &regions)?;
            k.rec.copy(k.ctx, sv, dv, &regions)
        })
    }

    fn attention(
        &self,
        qkv: &VulkanTensor,
        cache: &mut VulkanKvCache,
        layer: usize,
        seqs: &[AttnSeq],
        out: &mut VulkanTensor,
    ) -> BackendResult<()> {
        let sh = cache.shape;
        let d = sh.heads * sh.dh;
        assert!(
            qkv.cols == 3 * d && out.cols == d && layer < sh.layers,
            "attention: shape"
        );
        for s in seqs {
            assert!(
                s.slot < cache.slots && s.pos0 + s.rows <= sh.cap && s.row0 + s.rows <= qkv.rows,
                "attention: bad sequence"
            );
        }
        self.set_rows(out, qkv.rows)?;
        let (qb, kb, vb, ob) = (qkv.raw(), raw(&cache.k), raw(&cache.v), out.raw());
        self.with(|k| k.attention(sh, layer, seqs, qb, kb, vb, ob))
    }
}

//! The CPU backend: hand-written SIMD kernels (AVX-512, AVX2+FMA, portable) on one persistent
//! thread pool.
//!
//! Kernel modules (`simd`, `gemm`, `amx`, `dpbf16`, `avx2`, `attention`, `huge`, `slab`, `norm`,
//! `pool`, `roof`, `dispatch`) are private and hold the CPU backend's `unsafe`; this file is safe code that
//! checks sizes and calls them. [`kernels`] exposes the kernel entry points to the
//! benchmarks; everything else goes through [`Backend`].

#[cfg(target_arch = "x86_64")]
mod amx;
mod attention;
#[cfg(target_arch = "x86_64")]
mod avx2;
mod dispatch;
#[cfg(target_arch = "x86_64")]
mod dpbf16;
mod gemm;
mod huge;
mod norm;
mod pool;
mod roof;
mod simd;
mod slab;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use self::attention::KvStore;
pub use self::attention::{KvPrecision, UnknownKvPrecision, MAX_HEAD_DIM};
pub use self::dispatch::{Isa, IsaError, ISA_ENV, ISA_NAMES};
use self::gemm::{GemmArgs, PackedMatrix};
use self::norm::{NormArgs, NormOp};
use self::pool::ThreadPool;
use super::{Act, AttnSeq, Backend, BackendResult};
use crate::weights::TensorData;

/// The kernels behind the CPU backend's operations, for `benches/kernels.rs` (which times
/// them apart from the model graphs).
pub mod kernels {
    #[cfg(target_arch = "x86_64")]
    pub use super::amx::Amx;
    pub use super::attention::{attention, KvStore};
    #[cfg(target_arch = "x86_64")]
    pub use super::dpbf16::Avx512Bf16;
    pub use super::gemm::{gemm, GemmArgs, PackedMatrix};
    pub use super::norm::{row_norm, NormArgs, NormOp};
    pub use super::pool::ThreadPool;
}

/// An f32 tensor `[rows, cols]` in host memory, with spare row capacity.
#[derive(Debug, Clone, PartialEq)]
pub struct CpuTensor {
    data: Vec<f32>,
    rows: usize,
    cols: usize,
}

impl CpuTensor {
    /// The logical values, `rows * cols`.
    pub fn as_slice(&self) -> &[f32] {
        &self.data[..self.rows * self.cols]
    }

    fn as_mut_slice(&mut self) -> &mut [f32] {
        let n = self.rows * self.cols;
        &mut self.data[..n]
    }

    fn set_rows(&mut self, rows: usize) {
        if self.data.len() < rows * self.cols {
            self.data.resize(rows * self.cols, 0.0);
        }
        self.rows = rows;
    }
}

/// The CPU backend.
#[derive(Debug, Clone)]
pub struct CpuBackend {
    isa: Isa,
    pool: Arc<ThreadPool>,
    /// A one-thread pool (no workers: jobs run inline) for the views `run_parts` hands out.
    serial: Arc<ThreadPool>,
    /// Storage of the KV caches this backend makes.
    kv: KvPrecision,
    /// Thread-nanoseconds spent in attention, shared with the `run_parts` views.
    attention_ns: Arc<AtomicU64>,
}

impl CpuBackend {
    /// The best ISA of this CPU on `threads` threads (0: one per available core).
    pub fn new(threads: usize) -> Self {
        Self::with_isa(Isa::detect(), threads)
    }

    /// A backend forced to `isa` (tests compare ISAs).
    pub fn with_isa(isa: Isa, threads: usize) -> Self {
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        Self {
            isa,
            pool: Arc::new(ThreadPool::new(threads)),
            serial: Arc::new(ThreadPool::new(1)),
            kv: KvPrecision::default(),
            attention_ns: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The same backend making KV caches of `precision` (default [`KvPrecision::F16`];
    /// [`KvPrecision::F32`] attends over exactly what the PyTorch reference does).
    ///
    /// ```
    /// use meshpad_engine::backend::cpu::{CpuBackend, KvPrecision};
    /// let exact = CpuBackend::new(1).with_kv_precision(KvPrecision::F32);
    /// assert_eq!(exact.kv_precision(), KvPrecision::F32);
    /// ```
    pub fn with_kv_precision(mut self, precision: KvPrecision) -> Self {
        self.kv = precision;
        self
    }

    /// How this backend's KV caches store keys and values.
    pub fn kv_precision(&self) -> KvPrecision {
        self.kv
    }

    /// The ISA in use.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Threads per kernel, the caller included.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// Thread-seconds spent in attention so far, by this backend and the views it hands
    /// its parts: each call's wall time times the threads it ran on, so that against a
    /// stretch of wall time times [`Self::threads`] it is attention's share of the cores.
    pub fn attention_thread_seconds(&self) -> f64 {
        self.attention_ns.load(Ordering::Relaxed) as f64 * 1e-9
    }

    /// The measured multiply-add roof of this backend's ISA on its threads, in GFLOP/s (the
    /// best of `rounds` short register-only runs; `None` on the portable code). For AMX it is
    /// the AVX-512 FMA roof: the tile unit's is not measured.
    pub fn peak_gflops(&self, rounds: usize) -> Option<f64> {
        roof::peak_gflops(self.isa, &self.pool, rounds)
    }

    /// The pool (for the kernel benchmarks).
    pub fn pool(&self) -> &ThreadPool {
        &self.pool
    }
}

impl Backend for CpuBackend {
    type Matrix = PackedMatrix;
    type Tensor = CpuTensor;
    type KvCache = KvStore;

    fn name(&self) -> String {
        format!(
            "cpu-{} x{} kv-{}",
            self.isa.name(),
            self.pool.threads(),
            self.kv.name()
        )
    }

    fn matrix(&self, rows: usize, cols: usize, data: &TensorData) -> BackendResult<PackedMatrix> {
        Ok(match (data, self.isa) {
            (TensorData::F32(v), _) => PackedMatrix::from_f32(v, rows, cols),
            #[cfg(target_arch = "x86_64")]
            (TensorData::Bf16(v), Isa::Amx(t)) => PackedMatrix::from_bf16_amx(t, v, rows, cols),
            #[cfg(target_arch = "x86_64")]
            (TensorData::Bf16(v), Isa::Avx512Bf16(t)) => {
                PackedMatrix::from_bf16_dp(t, v, rows, cols)
            }
            (TensorData::Bf16(v), _) => PackedMatrix::from_bf16(v, rows, cols),
        })
    }

    fn tensor(&self, rows: usize, cols: usize) -> BackendResult<CpuTensor> {
        Ok(CpuTensor {
            data: vec![0.0; rows * cols],
            rows,
            cols,
        })
    }

    fn tensor_from(&self, rows: usize, cols: usize, data: &[f32]) -> BackendResult<CpuTensor> {
        Ok(CpuTensor {
            data: data[..rows * cols].to_vec(),
            rows,
            cols,
        })
    }

    fn rows(&self, t: &CpuTensor) -> usize {
        t.rows
    }

    fn set_rows(&self, t: &mut CpuTensor, rows: usize) -> BackendResult<()> {
        t.set_rows(rows);
        Ok(())
    }

    fn write(&self, t: &mut CpuTensor, row0: usize, data: &[f32]) -> BackendResult<()> {
        let start = row0 * t.cols;
        t.as_mut_slice()[start..start + data.len()].copy_from_slice(data);
        Ok(())
    }

    fn read(&self, t: &CpuTensor, row0: usize, out: &mut [f32]) -> BackendResult<()> {
        let start = row0 * t.cols;
        out.copy_from_slice(&t.as_slice()[start..start + out.len()]);
        Ok(())
    }

    fn copy_rows(
        &self,
        src: &CpuTensor,
        src_row0: usize,
        rows: usize,
        dst: &mut CpuTensor,
        dst_row0: usize,
    ) -> BackendResult<()> {
        let d = src.cols;
        assert_eq!(d, dst.cols, "copy_rows: width");
        dst.as_mut_slice()[dst_row0 * d..(dst_row0 + rows) * d]
            .copy_from_slice(&src.as_slice()[src_row0 * d..(src_row0 + rows) * d]);
        Ok(())
    }

    fn embed(&self, tables: &[&CpuTensor], ids: &[u32], out: &mut CpuTensor) -> BackendResult<()> {
        let d = out.cols;
        let n = tables.len();
        let rows = out.rows;
        let o = out.as_mut_slice();
        o.fill(0.0);
        for r in 0..rows {
            let dst = &mut o[r * d..(r + 1) * d];
            for (j, t) in tables.iter().enumerate() {
                let id = ids[r * n + j] as usize;
                let src = &t.as_slice()[id * d..(id + 1) * d];
                for (a, b) in dst.iter_mut().zip(src) {
                    *a += b;
                }
            }
        }
        Ok(())
    }

    fn add(&self, x: &mut CpuTensor, y: &CpuTensor) -> BackendResult<()> {
        for (a, b) in x.as_mut_slice().iter_mut().zip(y.as_slice()) {
            *a += b;
        }
        Ok(())
    }

    fn linear(
        &self,
        x: &CpuTensor,
        w: &PackedMatrix,
        bias: Option<&CpuTensor>,
        act: Act,
        out: &mut CpuTensor,
    ) -> BackendResult<()> {
        assert_eq!(x.cols, w.cols(), "linear: input width");
        assert_eq!(out.cols, w.rows(), "linear: output width");
        let m = x.rows;
        out.set_rows(m);
        let args = GemmArgs {
            x: x.as_slice(),
            m,
            w,
            bias: bias.map(CpuTensor::as_slice),
            act,
        };
        gemm::gemm(self.isa, &self.pool, &args, out.as_mut_slice());
        Ok(())
    }

    fn layer_norm(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        b: &CpuTensor,
        eps: f32,
        out: &mut CpuTensor,
    ) -> BackendResult<()> {
        let rows = x.rows;
        out.set_rows(rows);
        let a = NormArgs {
            d: x.cols,
            weight: w.as_slice(),
            bias: b.as_slice(),
            eps,
        };
        norm::row_norm(
            self.isa,
            rows,
            &a,
            NormOp::LayerNorm { x: x.as_slice() },
            out.as_mut_slice(),
        );
        Ok(())
    }

    fn add_layer_norm(
        &self,
        x: &mut CpuTensor,
        delta: &CpuTensor,
        w: &CpuTensor,
        b: &CpuTensor,
        eps: f32,
        out: &mut CpuTensor,
    ) -> BackendResult<()> {
        let rows = x.rows;
        out.set_rows(rows);
        let a = NormArgs {
            d: x.cols,
            weight: w.as_slice(),
            bias: b.as_slice(),
            eps,
        };
        let op = NormOp::AddLayerNorm {
            x: x.as_mut_slice(),
            delta: delta.as_slice(),
        };
        norm::row_norm(self.isa, rows, &a, op, out.as_mut_slice());
        Ok(())
    }

    fn spec_mix(
        &self,
        x: &CpuTensor,
        table: &CpuTensor,
        ids: &[u32],
        alpha: f32,
        w: &CpuTensor,
        b: &CpuTensor,
        eps: f32,
        out: &mut CpuTensor,
    ) -> BackendResult<()> {
        let rows = x.rows;
        out.set_rows(rows);
        let a = NormArgs {
            d: x.cols,
            weight: w.as_slice(),
            bias: b.as_slice(),
            eps,
        };
        let op = NormOp::SpecMix {
            x: x.as_slice(),
            table: table.as_slice(),
            ids,
            alpha,
        };
        norm::row_norm(self.isa, rows, &a, op, out.as_mut_slice());
        Ok(())
    }

    fn gather_rows(
        &self,
        x: &CpuTensor,
        starts: &[usize],
        width: usize,
        out: &mut CpuTensor,
    ) -> BackendResult<()> {
        let d = x.cols;
        assert_eq!(out.cols, d * width, "gather_rows: output width");
        out.set_rows(starts.len());
        let src = x.as_slice();
        let dst = out.as_mut_slice();
        for (i, &s) in starts.iter().enumerate() {
            dst[i * d * width..(i + 1) * d * width].copy_from_slice(&src[s * d..(s + width) * d]);
        }
        Ok(())
    }

    fn parallel_parts(&self) -> usize {
        self.pool.threads()
    }

    fn run_parts(
        &self,
        parts: usize,
        f: &(dyn Fn(usize, &Self) -> BackendResult<()> + Sync),
    ) -> BackendResult<()> {
        if parts <= 1 || self.pool.threads() == 1 {
            for i in 0..parts {
                f(i, self)?;
            }
            return Ok(());
        }
        // Each part runs its kernels inline on the thread that claimed it.
        let one = CpuBackend {
            isa: self.isa,
            pool: Arc::clone(&self.serial),
            serial: Arc::clone(&self.serial),
            kv: self.kv,
            attention_ns: Arc::clone(&self.attention_ns),
        };
        // The CPU backend's operations do not fail; the first error (if one ever did) wins.
        let first = std::sync::Mutex::new(Ok(()));
        self.pool.run(parts, &|i| {
            if let Err(e) = f(i, &one) {
                let mut r = first
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                if r.is_ok() {
                    *r = Err(e);
                }
            }
        });
        first
            .into_inner()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn kv_cache(
        &self,
        layers: usize,
        heads: usize,
        head_dim: usize,
        capacity: usize,
        slots: usize,
    ) -> BackendResult<KvStore> {
        if !self.kv.runs_on(self.isa, head_dim) {
            return Err(crate::backend::BackendError::Unavailable(format!(
                "a {} KV cache needs the avx512-bf16 kernels (this backend runs {}) and heads \
                 of a multiple of 32 values (these have {head_dim})",
                self.kv.name(),
                self.isa.name()
            )));
        }
        Ok(KvStore::new(
            self.kv, layers, heads, head_dim, capacity, slots,
        ))
    }

    fn kv_ensure_slots(&self, cache: &mut KvStore, slots: usize) -> BackendResult<()> {
        cache.ensure_slots(slots);
        Ok(())
    }

    fn kv_copy_prefix(
        &self,
        src: Option<&KvStore>,
        src_slot: usize,
        dst: &mut KvStore,
        dst_slot: usize,
        positions: usize,
    ) -> BackendResult<()> {
        let src_slots = src.map_or(dst.slots(), KvStore::slots);
        assert!(
            src_slot < src_slots && dst_slot < dst.slots() && positions <= dst.capacity(),
            "kv_copy_prefix: bad slot or length"
        );
        dst.copy_prefix(src, src_slot, dst_slot, positions);
        Ok(())
    }

    fn attention(
        &self,
        qkv: &CpuTensor,
        cache: &mut KvStore,
        layer: usize,
        seqs: &[AttnSeq],
        out: &mut CpuTensor,
    ) -> BackendResult<()> {
        out.set_rows(qkv.rows);
        let start = Instant::now();
        attention::attention(
            self.isa,
            &self.pool,
            cache,
            layer,
            qkv.as_slice(),
            seqs,
            out.as_mut_slice(),
        );
        let ns = start.elapsed().as_nanos() as u64 * self.pool.threads() as u64;
        self.attention_ns.fetch_add(ns, Ordering::Relaxed);
        Ok(())
    }
}

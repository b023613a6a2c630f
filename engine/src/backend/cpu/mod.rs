//! The CPU backend: hand-written SIMD kernels (AVX-512, AVX2+FMA, portable) on one persistent
//! thread pool.
//!
//! Kernel modules (`simd`, `gemm`, `amx`, `avx2`, `attention`, `huge`, `slab`, `norm`, `pool`, `dispatch`) hold
//! all of the crate's `unsafe`; this file is safe code that checks sizes and calls them.

#[cfg(target_arch = "x86_64")]
pub mod amx;
pub mod attention;
#[cfg(target_arch = "x86_64")]
mod avx2;
pub mod dispatch;
pub mod gemm;
pub mod huge;
pub mod norm;
pub mod pool;
pub mod simd;
pub mod slab;

use std::sync::Arc;

pub use self::attention::KvPrecision;
use self::attention::{AttnSeq, KvStore};
use self::dispatch::Isa;
use self::gemm::{Act, GemmArgs, PackedMatrix};
use self::norm::{NormArgs, NormOp};
use self::pool::ThreadPool;
use super::Backend;
use crate::weights::TensorData;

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
        let kv = match self.kv {
            KvPrecision::F32 => "kv-f32",
            KvPrecision::F16 => "kv-f16",
        };
        format!("cpu-{} x{} {kv}", self.isa.name(), self.pool.threads())
    }

    fn matrix(&self, rows: usize, cols: usize, data: &TensorData) -> PackedMatrix {
        match (data, self.isa) {
            (TensorData::F32(v), _) => PackedMatrix::from_f32(v, rows, cols),
            #[cfg(target_arch = "x86_64")]
            (TensorData::Bf16(v), Isa::Amx(t)) => PackedMatrix::from_bf16_amx(t, v, rows, cols),
            (TensorData::Bf16(v), _) => PackedMatrix::from_bf16(v, rows, cols),
        }
    }

    fn tensor(&self, rows: usize, cols: usize) -> CpuTensor {
        CpuTensor {
            data: vec![0.0; rows * cols],
            rows,
            cols,
        }
    }

    fn tensor_from(&self, rows: usize, cols: usize, data: &[f32]) -> CpuTensor {
        let mut t = self.tensor(rows, cols);
        t.data.copy_from_slice(&data[..rows * cols]);
        t
    }

    fn rows(&self, t: &CpuTensor) -> usize {
        t.rows
    }

    fn set_rows(&self, t: &mut CpuTensor, rows: usize) {
        if t.data.len() < rows * t.cols {
            t.data.resize(rows * t.cols, 0.0);
        }
        t.rows = rows;
    }

    fn write(&self, t: &mut CpuTensor, row0: usize, data: &[f32]) {
        let start = row0 * t.cols;
        t.as_mut_slice()[start..start + data.len()].copy_from_slice(data);
    }

    fn read(&self, t: &CpuTensor, row0: usize, out: &mut [f32]) {
        let start = row0 * t.cols;
        out.copy_from_slice(&t.as_slice()[start..start + out.len()]);
    }

    fn copy_rows(
        &self,
        src: &CpuTensor,
        src_row0: usize,
        rows: usize,
        dst: &mut CpuTensor,
        dst_row0: usize,
    ) {
        let d = src.cols;
        assert_eq!(d, dst.cols, "copy_rows: width");
        dst.as_mut_slice()[dst_row0 * d..(dst_row0 + rows) * d]
            .copy_from_slice(&src.as_slice()[src_row0 * d..(src_row0 + rows) * d]);
    }

    fn embed(&self, tables: &[&CpuTensor], ids: &[u32], out: &mut CpuTensor) {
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
    }

    fn add(&self, x: &mut CpuTensor, y: &CpuTensor) {
        for (a, b) in x.as_mut_slice().iter_mut().zip(y.as_slice()) {
            *a += b;
        }
    }

    fn linear(
        &self,
        x: &CpuTensor,
        w: &PackedMatrix,
        bias: Option<&CpuTensor>,
        act: Act,
        out: &mut CpuTensor,
    ) {
        assert_eq!(x.cols, w.cols(), "linear: input width");
        assert_eq!(out.cols, w.rows(), "linear: output width");
        let m = x.rows;
        self.set_rows(out, m);
        let args = GemmArgs {
            x: x.as_slice(),
            m,
            w,
            bias: bias.map(CpuTensor::as_slice),
            act,
        };
        gemm::gemm(self.isa, &self.pool, &args, out.as_mut_slice());
    }

    fn layer_norm(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        b: &CpuTensor,
        eps: f32,
        out: &mut CpuTensor,
    ) {
        let rows = x.rows;
        self.set_rows(out, rows);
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
    }

    fn add_layer_norm(
        &self,
        x: &mut CpuTensor,
        delta: &CpuTensor,
        w: &CpuTensor,
        b: &CpuTensor,
        eps: f32,
        out: &mut CpuTensor,
    ) {
        let rows = x.rows;
        self.set_rows(out, rows);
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
    ) {
        let rows = x.rows;
        self.set_rows(out, rows);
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
    }

    fn gather_rows(&self, x: &CpuTensor, starts: &[usize], width: usize, out: &mut CpuTensor) {
        let d = x.cols;
        assert_eq!(out.cols, d * width, "gather_rows: output width");
        self.set_rows(out, starts.len());
        let src = x.as_slice();
        let dst = out.as_mut_slice();
        for (i, &s) in starts.iter().enumerate() {
            dst[i * d * width..(i + 1) * d * width].copy_from_slice(&src[s * d..(s + width) * d]);
        }
    }

    fn parallel_parts(&self) -> usize {
        self.pool.threads()
    }

    fn run_parts(&self, parts: usize, f: &(dyn Fn(usize, &Self) + Sync)) {
        if parts <= 1 || self.pool.threads() == 1 {
            for i in 0..parts {
                f(i, self);
            }
            return;
        }
        // Each part runs its kernels inline on the thread that claimed it.
        let one = CpuBackend {
            isa: self.isa,
            pool: Arc::clone(&self.serial),
            serial: Arc::clone(&self.serial),
            kv: self.kv,
        };
        self.pool.run(parts, &|i| f(i, &one));
    }

    fn kv_cache(
        &self,
        layers: usize,
        heads: usize,
        head_dim: usize,
        capacity: usize,
        slots: usize,
    ) -> KvStore {
        KvStore::new(self.kv, layers, heads, head_dim, capacity, slots)
    }

    fn kv_ensure_slots(&self, cache: &mut KvStore, slots: usize) {
        cache.ensure_slots(slots);
    }

    fn attention(
        &self,
        qkv: &CpuTensor,
        cache: &mut KvStore,
        layer: usize,
        seqs: &[AttnSeq],
        out: &mut CpuTensor,
    ) {
        self.set_rows(out, qkv.rows);
        attention::attention(
            self.isa,
            &self.pool,
            cache,
            layer,
            qkv.as_slice(),
            seqs,
            out.as_mut_slice(),
        );
    }
}

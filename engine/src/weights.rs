//! Weights from `model.safetensors`, memory-mapped, checked tensor by tensor.
//!
//! Model code asks for tensors through a [`VarBuilder`] whose prefixes nest like the weight-name
//! tree (`layers` / `0` / `attn` / `q` gives `layers.0.attn.q.weight`). Every request checks the
//! name, shape and dtype; [`Weights::finish`] then reports any tensor that no layer asked for,
//! so a file and the spec cannot drift apart silently.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::fs::File;
use std::path::Path;

use memmap2::Mmap;
use safetensors::{Dtype, SafeTensors};

use crate::error::LoadError;

/// Element type of a weight file (all tensors of one file share it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightDtype {
    /// 32-bit float.
    F32,
    /// bfloat16, kept as bf16 in memory and widened inside the kernels.
    Bf16,
    /// IEEE half; widened to f32 at load (the kernels have no f16 path).
    F16,
}

/// Tensor values as they are kept in host memory.
#[derive(Debug, Clone, PartialEq)]
pub enum TensorData {
    /// f32 values.
    F32(Vec<f32>),
    /// Raw bf16 bit patterns.
    Bf16(Vec<u16>),
}

impl TensorData {
    /// The values widened to f32.
    pub fn to_f32(&self) -> Vec<f32> {
        match self {
            TensorData::F32(v) => v.clone(),
            TensorData::Bf16(v) => v.iter().map(|&b| bf16_to_f32(b)).collect(),
        }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            TensorData::F32(v) => v.len(),
            TensorData::Bf16(v) => v.len(),
        }
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Widens a bf16 bit pattern.
pub fn bf16_to_f32(b: u16) -> f32 {
    half::bf16::from_bits(b).to_f32()
}

/// One checked tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct HostTensor {
    /// Full name.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: TensorData,
}

/// An open, memory-mapped weight file.
#[derive(Debug)]
pub struct Weights {
    mmap: Mmap,
    dtype: WeightDtype,
    used: RefCell<BTreeSet<String>>,
}

impl Weights {
    /// Maps `path` and checks its header and the common dtype.
    pub fn open(path: &Path) -> Result<Self, LoadError> {
        let io = |source| LoadError::Io {
            path: path.to_owned(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        // SAFETY: the map is read-only and private to this process; the engine never writes
        // model files, and a file truncated underneath would be a deployment error of the
        // same kind as replacing a binary while it runs.
        #[allow(unsafe_code)]
        let mmap = unsafe { Mmap::map(&file) }.map_err(io)?;
        let st =
            SafeTensors::deserialize(&mmap).map_err(|e| LoadError::Safetensors(e.to_string()))?;
        let mut dtype = None;
        let mut names: Vec<_> = st.names().into_iter().map(str::to_owned).collect();
        names.sort();
        for name in &names {
            let view = st
                .tensor(name)
                .map_err(|e| LoadError::Safetensors(e.to_string()))?;
            let this = match view.dtype() {
                Dtype::F32 => WeightDtype::F32,
                Dtype::BF16 => WeightDtype::Bf16,
                Dtype::F16 => WeightDtype::F16,
                other => {
                    return Err(LoadError::TensorDtype {
                        name: name.clone(),
                        expected: "F32, BF16 or F16".into(),
                        found: format!("{other:?}"),
                    })
                }
            };
            match dtype {
                None => dtype = Some(this),
                Some(d) if d != this => {
                    return Err(LoadError::TensorDtype {
                        name: name.clone(),
                        expected: format!("{d:?} like the file's other tensors"),
                        found: format!("{this:?}"),
                    })
                }
                Some(_) => {}
            }
        }
        Ok(Self {
            mmap,
            dtype: dtype.unwrap_or(WeightDtype::F32),
            used: RefCell::new(BTreeSet::new()),
        })
    }

    /// The file's dtype.
    pub fn dtype(&self) -> WeightDtype {
        self.dtype
    }

    /// A builder at the root of the name tree.
    pub fn root(&self) -> VarBuilder<'_> {
        VarBuilder {
            weights: self,
            prefix: String::new(),
        }
    }

    fn take(&self, name: &str, shape: &[usize]) -> Result<HostTensor, LoadError> {
        let st = SafeTensors::deserialize(&self.mmap)
            .map_err(|e| LoadError::Safetensors(e.to_string()))?;
        let view = st.tensor(name).map_err(|_| LoadError::MissingTensor {
            name: name.to_owned(),
        })?;
        if view.shape() != shape {
            return Err(LoadError::TensorShape {
                name: name.to_owned(),
                expected: shape.to_vec(),
                found: view.shape().to_vec(),
            });
        }
        let bytes = view.data();
        let data = match self.dtype {
            WeightDtype::F32 => TensorData::F32(
                bytes
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            WeightDtype::Bf16 => TensorData::Bf16(
                bytes
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes([c[0], c[1]]))
                    .collect(),
            ),
            WeightDtype::F16 => TensorData::F32(
                bytes
                    .chunks_exact(2)
                    .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                    .collect(),
            ),
        };
        let finite = match &data {
            TensorData::F32(v) => v.iter().all(|x| x.is_finite()),
            TensorData::Bf16(v) => v.iter().all(|&b| bf16_to_f32(b).is_finite()),
        };
        if !finite {
            return Err(LoadError::NonFinite {
                name: name.to_owned(),
            });
        }
        self.used.borrow_mut().insert(name.to_owned());
        Ok(HostTensor {
            name: name.to_owned(),
            shape: shape.to_vec(),
            data,
        })
    }

    /// Fails with [`LoadError::UnexpectedTensor`] if the file holds a tensor no layer asked for.
    pub fn finish(&self) -> Result<(), LoadError> {
        let st = SafeTensors::deserialize(&self.mmap)
            .map_err(|e| LoadError::Safetensors(e.to_string()))?;
        let used = self.used.borrow();
        let mut extra: Vec<&str> = st
            .names()
            .into_iter()
            .filter(|n| !used.contains(*n))
            .collect();
        extra.sort_unstable();
        match extra.first() {
            Some(name) => Err(LoadError::UnexpectedTensor {
                name: (*name).to_owned(),
            }),
            None => Ok(()),
        }
    }
}

/// A position in the weight-name tree.
#[derive(Debug, Clone)]
pub struct VarBuilder<'a> {
    weights: &'a Weights,
    prefix: String,
}

impl<'a> VarBuilder<'a> {
    /// The builder one level down, at `{prefix}.{name}`.
    pub fn pp(&self, name: impl std::fmt::Display) -> VarBuilder<'a> {
        let prefix = if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        };
        VarBuilder {
            weights: self.weights,
            prefix,
        }
    }

    /// The tensor `{prefix}.{name}`, checked against `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<HostTensor, LoadError> {
        let full = if self.prefix.is_empty() {
            name.to_owned()
        } else {
            format!("{}.{name}", self.prefix)
        };
        self.weights.take(&full, shape)
    }

    /// The tensor named by the prefix itself (`sketch.pos`, `embed.token`).
    pub fn get_self(&self, shape: &[usize]) -> Result<HostTensor, LoadError> {
        self.weights.take(&self.prefix, shape)
    }
}

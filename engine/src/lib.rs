//! Model execution for MeshPad: weights, kernels, model graphs and decoding.
//!
//! Owns: the networks of `MODEL_SPEC.md` (the [sketch encoder](models::sketch_encoder), the
//! [`AdditionModel`] with its vertex-aligned [speculator](models::speculator), the
//! [`DeletionModel`]), their conditioning inputs ([`conditioning`]: the sketch's camera
//! [`ViewAngles`] and the deletion vertex counts), loading them from a model directory
//! ([`config`], [`weights`]), the [`Backend`] seam with its [CPU](CpuBackend) and
//! [Vulkan](backend::vulkan::VulkanBackend) implementations and the run-time choice between
//! them ([`backend::select`]), and decoding: grammar mask, coordinate constraints, sampling, the step-level [`DecodeBatch`] for continuous
//! batching, the one loop driving it ([`decode_all`]) and the blocking [`generate`]. Does not
//! own: tokenization and meshes (`meshpad-mesh`), sketches (`meshpad-sketch`), what a request
//! does (`meshpad-pipeline`), serving.
//!
//! ```no_run
//! use std::sync::Arc;
//! use meshpad_engine::{
//!     generate, AdditionModel, AdditionRequest, CancelToken, CpuBackend, SamplingParams, ViewAngles,
//! };
//!
//! let backend = Arc::new(CpuBackend::new(0));
//! let model = Arc::new(AdditionModel::load("models/addition".as_ref(), backend)?);
//! let request = AdditionRequest {
//!     sketch: vec![0.0; 2 * 128 * 128],
//!     // The camera the sketch was drawn from (meshpad_sketch::Camera's angles).
//!     view: Some(ViewAngles { azimuth_deg: -45.0, elevation_deg: 30.0 }),
//!     kept: Vec::new(),
//!     sampling: SamplingParams::default(),
//!     use_speculator: true,
//!     max_faces: 400,
//!     min_new_tokens: 0,
//!     constraint: None,
//! };
//! let out = generate(&model, &request, &CancelToken::new(), |_event| {})?;
//! println!("{} faces, {:?}", out.faces, out.finish);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! `unsafe` is confined to the CPU kernel modules (`backend::cpu`'s private `simd`, `gemm`,
//! `attention`, `norm`, `pool`, `dispatch`, `slab`, `amx`, `avx2`), the Vulkan calls
//! (`backend::vulkan`'s `device`, `memory`, `pipelines`, `recorder`) and the memory map of the
//! weight file.
#![deny(missing_docs)]
#![deny(unsafe_code)]

pub mod backend;
pub mod conditioning;
pub mod config;
pub mod decode;
pub mod error;
pub mod layout;
pub mod models;
pub mod random;
pub mod weights;

pub use backend::cpu::CpuBackend;
pub use backend::Backend;
pub use conditioning::{view_features, VertexCounts, ViewAngles};
pub use config::{Config, ModelType, RawConfig};
pub use decode::batch::{AdditionRequest, DecodeBatch, SeqEvent, SeqId};
pub use decode::constraint::{Constraint, CoordinateConstraint, CoordinateMask};
pub use decode::generate::{generate, CancelToken, Generation};
pub use decode::grammar::{Face, FinishReason};
pub use decode::queue::{
    decode_all, decode_groups, BatchOptions, DecodeStats, Decoded, Group, Occupancy, OCCUPANCY_BINS,
};
pub use decode::sampling::SamplingParams;
pub use error::{DecodeError, LoadError};
pub use models::addition::AdditionModel;
pub use models::deletion::{deletion_mask, DeletionMask, DeletionModel, MAX_DELETION_WINDOWS};
pub use models::deletion_rule::{Decision, DeletionRule, PartRule, RuleKind};

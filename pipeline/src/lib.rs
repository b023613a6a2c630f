//! `meshpad-pipeline`: what a MeshPad request does, from its inputs to its outputs.
//!
//! Owns the operations of the paper (Sec. 3) in [`Pipeline`]: generate (sketch to mesh,
//! candidates reranked), edit (the sketch diff, deletion of what was erased, addition of what
//! was drawn, both in one call), add and delete with an explicit stroke split, import, and
//! sequences of edits; image input through edge detection ([`input::SketchKind::Image`]);
//! the shipped recipe ([`GenerationSettings`], [`recipe`]: candidates, sampling, reranking by
//! how each candidate's render matches the sketch and how near it lies to the training shapes
//! whose sketches match it, [`rerank`], [`prior`]; decoding held to the region the
//! sketch encloses, [`constraint`]); the two frames of a request ([`frame`]: the models see a normalised,
//! quantized copy, results come back in the client's frame with every kept face bit for bit,
//! [`assemble`]); the preview of a generation while it runs ([`preview`]: the leading
//! candidate's faces in the result's frame); the sketch regenerated from every result ([`render`]); and validation of
//! raw request parts ([`input`]).
//!
//! It is written once against two seams ([`Deleter`], [`Adder`]); [`local`] implements them
//! over the engine in this process, the services over gRPC. It does not own the networks or
//! decoding (`meshpad-engine`), meshes, file formats and the tokenizer (`meshpad-mesh`),
//! rendering, stroke sets and the diff (`meshpad-sketch`), transport, or the evaluation
//! (`meshpad-eval`, which measures this crate's recipe).
//!
//! ```no_run
//! use std::sync::Arc;
//! use meshpad_engine::{CancelToken, CpuBackend};
//! use meshpad_pipeline::local::{default_models_dir, load_addition, load_deletion};
//! use meshpad_pipeline::{input, LocalAdder, LocalDeleter, Options, Pipeline};
//!
//! let backend = Arc::new(CpuBackend::new(0));
//! let models = default_models_dir();
//! let pipeline = Pipeline::new(
//!     Arc::new(LocalDeleter::new(load_deletion(&models, backend.clone())?)),
//!     Arc::new(LocalAdder::new(load_addition(&models, backend)?, 32)),
//! )?;
//! let png = std::fs::read("examples/sketches/chair.png")?;
//! let sketch = input::read_nonempty_sketch(&png, Default::default(), pipeline.image_size(), "sketch")?;
//! let camera = input::parse_view("top-front-left")?;
//! let out = pipeline.generate(&sketch, camera, &Options::default(), &CancelToken::new(), &mut |_| {})?;
//! println!("{} faces; next edit's old sketch: {} stroke pixels", out.mesh.faces().len(), out.sketch.count());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod assemble;
pub mod constraint;
pub mod error;
pub mod frame;
pub mod input;
pub mod library;
pub mod local;
pub mod manifest;
pub mod models;
pub mod ops;
pub mod preview;
pub mod prior;
pub mod recipe;
pub mod render;
pub mod rerank;
pub mod settings;
pub mod source;

pub use constraint::SketchHold;
pub use error::{ModelError, PipelineError};
pub use frame::{Frame, ModelCopy};
pub use library::Library;
pub use local::{LocalAdder, LocalDeleter};
pub use meshpad_engine::{DeletionRule, PartRule, RuleKind};
pub use models::{AddRequest, Added, Adder, CandidateTokens, DeleteRequest, Deleter, Deletion};
pub use ops::{
    Change, EditOutcome, Imported, Options, OutputFrame, Pipeline, SequenceState, SequenceStep,
    Stage, Stats, Step, Timings,
};
pub use preview::{Preview, PreviewFace, PreviewUpdate};
pub use prior::ShapePrior;
pub use recipe::{generate_jobs, Candidate, Job, Outcome};
pub use rerank::{Rerank, SketchMatch};
pub use settings::{GenerationSettings, SHIPPED_PART_RULE};
pub use source::{LibraryPick, Source, Sources};

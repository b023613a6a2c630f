//! `meshpad-eval`: the evaluation harness of MeshPad. It measures the product's recipe, the
//! one `meshpad-pipeline` owns ([`GenerationSettings`], candidates reranked by sketch
//! alignment, the in-process deleter and adder), and owns none of it.
//!
//! Owns the metric functions ([`metrics`]: in-frame 3D Chamfer, precision/recall/F1,
//! kept-face preservation), the nearest-neighbour [`retrieval`] baseline, the held-out
//! [`testset`] of either test split (`test`: held-out proportions, `test-novel`: held-out
//! structural variants), directories of [`user_meshes`], the evaluation run
//! ([`suite::evaluate`]) and its [`report`] (JSON, markdown, PNG gallery) with figures
//! [`by_category`], the [`deletion`] figures of every deletion rule on the same model outputs,
//! and a study of the reranking rules on the run's candidates
//! ([`rerank_study`]), candidate pools on the training split scored against the ground truth
//! ([`pool`]) and the training data made from them ([`pool_dataset`]), plus random model directories for tests ([`models`]).
//!
//! It does not own the networks or decoding (`meshpad-engine`), the recipe and finding the
//! shipped models (`meshpad-pipeline`), meshes, the tokenizer or the unit-cube Chamfer
//! distance (`meshpad-mesh`), rendering, edge maps and the 2D sketch Chamfer distance
//! (`meshpad-sketch`), the corpus (`meshpad-data`), or the command line (`meshpad-cli`).
//!
//! ```
//! use meshpad_eval::metrics::{sketch_chamfer_1e3, Confusion};
//! use meshpad_eval::GenerationSettings;
//! use meshpad_sketch::Bitmap;
//!
//! let settings = GenerationSettings::shipped_default();
//! assert!(settings.validate().is_ok());
//!
//! let (mut a, mut b) = (Bitmap::new(128, 128), Bitmap::new(128, 128));
//! a.set(10, 10, true);
//! b.set(10, 14, true);
//! // 4 px apart on a 128 px sketch: 4 / 128 x 1000.
//! assert!((sketch_chamfer_1e3(&a, &b) - 31.25).abs() < 1e-9);
//!
//! let c = Confusion::from_labels(&[true, false, true], &[true, true, true]);
//! assert!((c.recall() - 2.0 / 3.0).abs() < 1e-12 && c.precision() == 1.0);
//! ```

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod by_category;
pub mod deletion;
pub mod error;
pub mod metrics;
pub mod models;
pub mod pool;
pub mod pool_dataset;
pub mod render;
pub mod report;
pub mod rerank_study;
pub mod retrieval;
pub mod suite;
pub mod testset;
pub mod user_meshes;

pub use error::EvalError;
pub use meshpad_pipeline::{GenerationSettings, Job, Outcome};
pub use suite::{evaluate, evaluate_deletion, EvalConfig, Evaluation, Source};

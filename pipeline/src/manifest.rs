//! The sequence manifest: a JSON file naming a start mesh (or none) and a list of steps, with
//! file paths relative to the manifest. `meshpad sequence` and batch jobs read it.
//!
//! ```json
//! {
//!   "mesh": "chair.obj",
//!   "view": "top-front-left",
//!   "steps": [
//!     { "op": "edit", "new": "erase-back.png", "seed": 1 },
//!     { "op": "edit", "new": "draw-arm.png", "max_faces": 200 },
//!     { "op": "add", "sketch": "split.png", "view": "20,30" }
//!   ]
//! }
//! ```
//!
//! Ops: `generate` (`sketch`, optional `"image": true` for a photo), `edit` (`new`, optional
//! `old`; without it the old sketch is the current mesh's), `add` and `delete` (`sketch` with
//! black kept and red edit strokes). Every step may set `view`, `seed`, `candidates`,
//! `max_faces`; the top-level `view` is the default.

use std::path::{Path, PathBuf};

use meshpad_mesh::io::Format;
use meshpad_mesh::Mesh;
use serde::Deserialize;

use crate::error::PipelineError;
use crate::input::{mesh_from_file, parse_view, read_nonempty_sketch, read_sketch, SketchKind};
use crate::ops::{Options, SequenceStep, Step};

/// A sequence manifest as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The start mesh file (any supported format); none: start from nothing.
    #[serde(default)]
    pub mesh: Option<PathBuf>,
    /// The default view of the steps.
    #[serde(default)]
    pub view: Option<String>,
    /// The steps, in order.
    pub steps: Vec<ManifestStep>,
}

/// What a step does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepOp {
    /// A new mesh from `sketch`.
    Generate,
    /// The diff of `old` (or the current mesh's sketch) and `new`.
    Edit,
    /// Addition with the explicit split in `sketch`.
    Add,
    /// Deletion with the explicit split in `sketch`.
    Delete,
}

/// One step as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestStep {
    /// What the step does.
    pub op: StepOp,
    /// The view (a name or `AZ,EL`); default: the manifest's.
    #[serde(default)]
    pub view: Option<String>,
    /// The sketch of `generate`, `add`, `delete`.
    #[serde(default)]
    pub sketch: Option<PathBuf>,
    /// `generate` only: the sketch is a photo or render (edges are extracted).
    #[serde(default)]
    pub image: bool,
    /// `edit`: the sketch before the edit.
    #[serde(default)]
    pub old: Option<PathBuf>,
    /// `edit`: the sketch after the edit.
    #[serde(default)]
    pub new: Option<PathBuf>,
    /// Seed of the first candidate (default: the step's index).
    #[serde(default)]
    pub seed: Option<u64>,
    /// Candidates.
    #[serde(default)]
    pub candidates: Option<usize>,
    /// The face budget.
    #[serde(default)]
    pub max_faces: Option<usize>,
}

/// A manifest with its files read: the start mesh and the steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// The start mesh (empty without one).
    pub mesh: Mesh,
    /// The steps.
    pub steps: Vec<SequenceStep>,
}

fn read(base: &Path, path: &Path, field: &'static str) -> Result<Vec<u8>, PipelineError> {
    let full = base.join(path);
    std::fs::read(&full)
        .map_err(|e| PipelineError::invalid(field, format!("reading {}: {e}", full.display())))
}

impl Manifest {
    /// Parses manifest JSON.
    pub fn parse(text: &str) -> Result<Manifest, PipelineError> {
        serde_json::from_str(text).map_err(|e| PipelineError::invalid("manifest", e.to_string()))
    }

    /// Reads every file the manifest names (relative to `base`), sketches at `size`.
    pub fn load(&self, base: &Path, size: u32) -> Result<Sequence, PipelineError> {
        let mesh = match &self.mesh {
            Some(p) => {
                let ext = p.extension().and_then(|e| e.to_str()).unwrap_or_default();
                let format = Format::from_extension(ext).ok_or_else(|| {
                    PipelineError::invalid("manifest.mesh", format!("unknown format {ext:?}"))
                })?;
                mesh_from_file(&read(base, p, "manifest.mesh")?, format, "manifest.mesh")?
            }
            None => Mesh::default(),
        };
        let mut steps = Vec::with_capacity(self.steps.len());
        for (i, s) in self.steps.iter().enumerate() {
            let view = s.view.as_ref().or(self.view.as_ref()).ok_or_else(|| {
                PipelineError::invalid("manifest.steps.view", format!("step {i} has no view"))
            })?;
            let camera = parse_view(view)?;
            let need = |p: &Option<PathBuf>, what: &str| {
                p.clone().ok_or_else(|| {
                    PipelineError::invalid(
                        "manifest.steps",
                        format!("step {i} ({:?}) needs \"{what}\"", s.op),
                    )
                })
            };
            let sketch_at = |p: &Path| -> Result<_, PipelineError> {
                read_sketch(
                    &read(base, p, "manifest.steps.sketch")?,
                    SketchKind::Drawing,
                    size,
                    "manifest.steps.sketch",
                )
            };
            let step = match s.op {
                StepOp::Generate => {
                    let kind = if s.image {
                        SketchKind::Image
                    } else {
                        SketchKind::Drawing
                    };
                    let p = need(&s.sketch, "sketch")?;
                    Step::Generate {
                        sketch: read_nonempty_sketch(
                            &read(base, &p, "manifest.steps.sketch")?,
                            kind,
                            size,
                            "manifest.steps.sketch",
                        )?,
                    }
                }
                StepOp::Edit => Step::Edit {
                    old: match &s.old {
                        Some(p) => Some(sketch_at(p)?.all()),
                        None => None,
                    },
                    new: sketch_at(&need(&s.new, "new")?)?.all(),
                },
                StepOp::Add => Step::Add {
                    strokes: sketch_at(&need(&s.sketch, "sketch")?)?,
                },
                StepOp::Delete => Step::Delete {
                    strokes: sketch_at(&need(&s.sketch, "sketch")?)?,
                },
            };
            steps.push(SequenceStep {
                step,
                camera,
                options: Options {
                    seed: s.seed.unwrap_or(i as u64),
                    candidates: s.candidates,
                    max_faces: s.max_faces,
                    ..Options::default()
                },
            });
        }
        Ok(Sequence { mesh, steps })
    }
}

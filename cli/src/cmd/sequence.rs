//! `meshpad sequence`: a manifest of edit steps applied in order, in process; each step's
//! mesh, sketch and summary are written to the output directory as it finishes.

use std::path::PathBuf;

use anyhow::Context as _;
use meshpad_api::pb::sequence_step::Op;
use meshpad_api::{convert, pb};
use meshpad_engine::CancelToken;
use meshpad_pipeline::manifest::{Manifest, StepOp};
use meshpad_pipeline::EditOutcome;
use std::path::Path;

use super::common::{self, ModelArgs};

/// Arguments of `meshpad sequence`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The manifest (JSON: an optional start "mesh", a default "view", "steps"; see the
    /// pipeline crate's manifest module). Paths in it are relative to its directory.
    pub manifest: PathBuf,
    /// Output directory: step-NN.EXT, step-NN-sketch.png and summary.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Mesh format of the steps' files (glb, gltf, obj, ply or stl).
    #[arg(long, default_value = "glb")]
    pub format: String,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Apply the steps on this orchestrator (http://HOST:PORT) instead of in this process.
    #[arg(long, env = "MESHPAD_SERVER")]
    pub server: Option<String>,
    /// With an https:// server: the CA certificate (PEM) to verify it against.
    #[arg(long, env = "MESHPAD_TLS_CA", requires = "server")]
    pub tls_ca: Option<PathBuf>,
    #[command(flatten)]
    pub auth: meshpad_server::client::ClientAuthArgs,
}

/// The manifest's steps as `ApplySequence` messages, the files' bytes as they are.
pub(super) fn remote_steps(
    manifest: &Manifest,
    base: &Path,
) -> anyhow::Result<Vec<pb::SequenceStep>> {
    let start = match &manifest.mesh {
        Some(p) => Some(convert::mesh_pb(&common::read_mesh(&base.join(p))?)),
        None => None,
    };
    let mut out = Vec::with_capacity(manifest.steps.len());
    for (i, s) in manifest.steps.iter().enumerate() {
        let view = s
            .view
            .as_ref()
            .or(manifest.view.as_ref())
            .with_context(|| format!("step {i} has no view"))?;
        let view = convert::view(&common::view(view)?);
        let file = |p: &Option<PathBuf>, what: &str| -> anyhow::Result<Vec<u8>> {
            let p = p
                .as_ref()
                .with_context(|| format!("step {i} ({:?}) needs \"{what}\"", s.op))?;
            super::remote::read(&base.join(p))
        };
        let sketch = |png: Vec<u8>, kind: pb::SketchKind| pb::Sketch {
            png,
            view: Some(view),
            kind: kind as i32,
        };
        let op = match s.op {
            StepOp::Generate => Op::Generate(sketch(
                file(&s.sketch, "sketch")?,
                if s.image {
                    pb::SketchKind::Image
                } else {
                    pb::SketchKind::Drawing
                },
            )),
            StepOp::Edit => Op::Edit(pb::EditSketches {
                old_sketch: if s.old.is_some() {
                    file(&s.old, "old")?
                } else {
                    Vec::new()
                },
                new_sketch: file(&s.new, "new")?,
            }),
            StepOp::Add => Op::Add(sketch(file(&s.sketch, "sketch")?, pb::SketchKind::Drawing)),
            StepOp::Delete => {
                Op::Delete(sketch(file(&s.sketch, "sketch")?, pb::SketchKind::Drawing))
            }
        };
        let (sampling, output) = convert::options_pb(
            &meshpad_pipeline::Options {
                seed: s.seed.unwrap_or(i as u64),
                candidates: s.candidates,
                max_faces: s.max_faces,
                ..Default::default()
            },
            false,
        );
        out.push(pb::SequenceStep {
            start: if i == 0 { start.clone() } else { None },
            view: Some(view),
            sampling: Some(sampling),
            output: Some(output),
            op: Some(op),
            deletion_rule: None,
        });
    }
    Ok(out)
}

/// Writes a sequence's results into one directory as they arrive: `step-NN.EXT`,
/// `step-NN-sketch.png`, and at the end `summary.json`.
pub(super) struct StepWriter {
    dir: PathBuf,
    format: String,
    steps: Vec<serde_json::Value>,
    failure: Option<anyhow::Error>,
    quiet: bool,
}

impl StepWriter {
    /// Writes into `dir` (which must exist); `quiet` leaves out the line per step.
    pub(super) fn new(dir: &Path, format: &str, quiet: bool) -> StepWriter {
        StepWriter {
            dir: dir.to_owned(),
            format: format.to_owned(),
            steps: Vec::new(),
            failure: None,
            quiet,
        }
    }

    /// One step's files; the first failure is kept and returned by `finish`.
    pub(super) fn step(&mut self, i: usize, out: &EditOutcome) {
        let mesh = self.dir.join(format!("step-{i:02}.{}", self.format));
        let sketch = self.dir.join(format!("step-{i:02}-sketch.png"));
        let r = common::write_mesh(&out.mesh, &mesh, &Default::default())
            .and_then(|()| common::write_atomic(&sketch, &out.sketch_png()));
        if let Err(e) = r {
            self.failure.get_or_insert(e);
        }
        if !self.quiet {
            println!(
                "step {i}: {} faces ({} removed, {} added), {:.0} ms",
                out.stats.faces,
                out.stats.faces_removed,
                out.stats.faces_added,
                out.timings.total_ms()
            );
        }
        self.steps.push(serde_json::json!({
            "step": i,
            "mesh": mesh.file_name().map(|n| n.to_string_lossy().into_owned()),
            "sketch": sketch.file_name().map(|n| n.to_string_lossy().into_owned()),
            "removed_faces": out.removed_faces.len(),
            "stats": out.stats,
            "timings_ms": out.timings.stages,
        }));
    }

    /// `summary.json` of the steps written so far, unless a step's files could not be written.
    pub(super) fn finish(self) -> anyhow::Result<()> {
        if let Some(e) = self.failure {
            return Err(e);
        }
        let summary = serde_json::json!({ "steps": self.steps });
        common::write_atomic(
            &self.dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?.as_bytes(),
        )
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&args.manifest)
        .with_context(|| format!("reading {}", args.manifest.display()))?;
    let manifest = Manifest::parse(&text)?;
    common::check_mesh_output(&PathBuf::from(format!("x.{}", args.format)), false)?;
    let base = args.manifest.parent().unwrap_or(std::path::Path::new("."));
    let mut writer = StepWriter::new(&args.out, &args.format, false);
    let result = if let Some(url) = &args.server {
        let steps = remote_steps(&manifest, base)?;
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        super::remote::Remote::connect(
            url,
            args.tls_ca.as_deref(),
            &args.auth,
            meshpad_server::Priority::Interactive,
        )?
        .sequence(steps, &mut |i, out| {
            writer.step(i, out);
            Ok(())
        })
    } else {
        let pipeline = args.model.pipeline()?;
        let seq = manifest.load(base, pipeline.image_size())?;
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        pipeline
            .sequence(&seq.mesh, &seq.steps, &CancelToken::new(), &mut |i, out| {
                writer.step(i, out)
            })
            .map(|_| ())
            .map_err(|(i, e)| anyhow::Error::new(e).context(format!("step {i}")))
    };
    // A failing step still leaves the summary of the steps before it.
    writer.finish()?;
    result
}

//! What the model-running subcommands share: building the in-process pipeline, reading
//! meshes and sketches, writing results and their summaries.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context as _};
use meshpad_engine::backend::cpu::{Isa, KvPrecision};
use meshpad_engine::backend::select::{self, BackendKind, Selected};
use meshpad_engine::{Backend, CpuBackend};
use meshpad_mesh::io::{self, ExportOptions, Format};
use meshpad_mesh::Mesh;
use meshpad_pipeline::input::{self, SketchKind};
use meshpad_pipeline::local::{
    default_models_dir, load_addition, load_deletion, load_library, DEFAULT_MAX_BATCH,
};
use meshpad_pipeline::{
    EditOutcome, LocalAdder, LocalDeleter, Options, OutputFrame, Pipeline, RuleKind, Sources,
};
use meshpad_sketch::{Camera, StrokeSet};

/// Where the models are and what runs them.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// Directory holding addition/ and deletion/ (default: ./models, else the repository's).
    #[arg(long, env = "MESHPAD_MODELS")]
    pub models: Option<PathBuf>,
    /// Threads of the CPU backend (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Backend: cpu, vulkan (fails without a device) or auto (a Vulkan GPU if there is one,
    /// else the CPU). MESHPAD_VULKAN_DEVICE picks the device by index or name.
    #[arg(long, env = "MESHPAD_BACKEND", default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,
    /// KV-cache storage of the CPU backend: f16, f32 (exact) or i8 (8 bits, a scale per
    /// position and head). The Vulkan backend's cache is f32.
    #[arg(long, env = "MESHPAD_KV", default_value_t = KvPrecision::F16)]
    pub kv: KvPrecision,
    /// Library file (`meshpad library build`) whose items, fitted to the sketch, are
    /// candidates of every generation (default: the models directory's
    /// library/library.safetensors, when there is one).
    #[arg(long, env = "MESHPAD_LIBRARY")]
    pub library: Option<PathBuf>,
}

impl ModelArgs {
    /// The pipeline over the engine in this process.
    pub fn pipeline(&self) -> anyhow::Result<Pipeline> {
        let models = self.models.clone().unwrap_or_else(default_models_dir);
        let cpu = || CpuBackend::new(self.threads).with_kv_precision(self.kv);
        match open_backend(self.backend, cpu)? {
            Selected::Cpu(b) => local_pipeline(&models, self.library.as_deref(), b),
            Selected::Vulkan(b) => local_pipeline(&models, self.library.as_deref(), b),
        }
    }
}

/// Opens the backend `kind` names. Why `auto` stayed on the CPU is not printed: a command's
/// stderr is its error line, and the services log the choice at start instead.
pub fn open_backend(
    kind: BackendKind,
    cpu: impl FnOnce() -> CpuBackend,
) -> anyhow::Result<Selected> {
    // A CPU ISA asked for by MESHPAD_CPU_ISA that is wrong or missing here is refused, not
    // silently replaced.
    Isa::requested()?;
    let chosen =
        select::choose(kind, cpu).with_context(|| format!("opening the {kind} backend"))?;
    Ok(chosen.backend)
}

fn local_pipeline<B: Backend>(
    models: &Path,
    library: Option<&Path>,
    backend: Arc<B>,
) -> anyhow::Result<Pipeline> {
    let adder = LocalAdder::new(
        load_addition(models, Arc::clone(&backend))?,
        DEFAULT_MAX_BATCH,
    );
    let deleter = LocalDeleter::new(load_deletion(models, backend)?);
    Ok(Pipeline::new(Arc::new(deleter), Arc::new(adder))?
        .with_library(load_library(models, library)?))
}

/// Sampling and output options of the generating subcommands.
#[derive(Debug, Clone, clap::Args)]
pub struct GenArgs {
    /// Seed of the first candidate.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Candidates sampled and reranked (default: the shipped settings').
    #[arg(long)]
    pub candidates: Option<usize>,
    /// Face budget of what is added (default: the shipped settings').
    #[arg(long)]
    pub max_faces: Option<usize>,
    /// Write the result in the models' unit-cube frame instead of the input's.
    #[arg(long)]
    pub normalized: bool,
    /// How erased strokes become deleted faces: vertex (paper eq. 1: every face with a
    /// deleted vertex) or part (whole parts where the model agrees, face by face where it
    /// splits; a kept part keeps every face). Default: the shipped settings'.
    #[arg(long, value_name = "RULE")]
    pub deletion_rule: Option<RuleKind>,
    /// Where a generation's candidates come from: both (the model's and the library's fitted
    /// items, reranked together), model or library. Default: the shipped settings' (model).
    #[arg(long, value_name = "SOURCES")]
    pub sources: Option<Sources>,
}

impl GenArgs {
    /// The pipeline's options.
    pub fn options(&self) -> Options {
        Options {
            seed: self.seed,
            candidates: self.candidates,
            max_faces: self.max_faces,
            frame: if self.normalized {
                OutputFrame::Normalized
            } else {
                OutputFrame::Client
            },
            deletion_rule: self.deletion_rule,
            sources: self.sources,
        }
    }
}

/// What every model-running subcommand takes besides its inputs: the view, where the result
/// goes, sampling options and the models.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The view the sketch is drawn in: a name (top-left, top-front-left, top-front,
    /// top-front-right, top-right) or AZIMUTH,ELEVATION in degrees (azimuth -90..90,
    /// elevation 0..60).
    #[arg(long, allow_hyphen_values = true)]
    pub view: String,
    /// Output mesh (.glb, .gltf, .obj, .ply or .stl). GLB, glTF and OBJ carry flat normals,
    /// glTF a default PBR material.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Add texture coordinates from a chart atlas (GLB, glTF and OBJ only).
    #[arg(long)]
    pub uv: bool,
    /// Also write the sketch of the result, ready to be the next edit's old sketch.
    #[arg(long)]
    pub sketch_out: Option<PathBuf>,
    /// Print stats and per-stage timings as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub gen: GenArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Do the work on this orchestrator (http://HOST:PORT) instead of in this process.
    #[arg(long, env = "MESHPAD_SERVER")]
    pub server: Option<String>,
    /// With an https:// server: the CA certificate (PEM) to verify it against.
    #[arg(long, env = "MESHPAD_TLS_CA", requires = "server")]
    pub tls_ca: Option<PathBuf>,
    #[command(flatten)]
    pub auth: meshpad_server::client::ClientAuthArgs,
}

impl RunArgs {
    /// With `--server`: checks the view and the output's extension and connects.
    pub fn remote(&self) -> anyhow::Result<Option<(Camera, super::remote::Remote)>> {
        let Some(url) = &self.server else {
            return Ok(None);
        };
        let camera = view(&self.view)?;
        check_mesh_output(&self.output, self.uv)?;
        Ok(Some((
            camera,
            super::remote::Remote::connect(
                url,
                self.tls_ca.as_deref(),
                &self.auth,
                meshpad_server::Priority::Interactive,
            )?,
        )))
    }

    /// Checks the view and the output's extension before any work; returns the camera and
    /// the pipeline.
    pub fn prepare(&self) -> anyhow::Result<(Camera, Pipeline)> {
        let camera = view(&self.view)?;
        check_mesh_output(&self.output, self.uv)?;
        Ok((camera, self.model.pipeline()?))
    }

    /// Writes the result and prints its summary (see [`finish`]).
    pub fn finish(&self, out: &EditOutcome) -> anyhow::Result<()> {
        let options = ExportOptions { uv: self.uv };
        finish(
            out,
            &self.output,
            &options,
            self.sketch_out.as_deref(),
            self.json,
        )
    }
}

/// Parses `--view`.
pub fn view(text: &str) -> anyhow::Result<Camera> {
    input::parse_view(text).with_context(|| format!("--view {text}"))
}

/// Fails unless `path` ends in an extension a mesh can be written as, and one that carries
/// texture coordinates when `uv`.
pub fn check_mesh_output(path: &Path, uv: bool) -> anyhow::Result<()> {
    let ext = extension(path);
    if !io::EXPORT_EXTENSIONS.contains(&ext.as_str()) {
        bail!(
            "output {} must end in .glb, .gltf, .obj, .ply or .stl",
            path.display()
        );
    }
    if uv && !["glb", "gltf", "obj"].contains(&ext.as_str()) {
        bail!(
            "--uv needs a .glb, .gltf or .obj output ({} carries no texture coordinates)",
            path.display()
        );
    }
    Ok(())
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default()
}

/// Reads a mesh file in any supported format (its extension picks the parser).
pub fn read_mesh(path: &Path) -> anyhow::Result<Mesh> {
    let ext = extension(path);
    let Some(format) = Format::from_extension(&ext) else {
        bail!("{}: unknown mesh format {ext:?}", path.display());
    };
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    input::mesh_from_file(&bytes, format, "mesh")
        .with_context(|| format!("importing {}", path.display()))
}

/// Reads a sketch PNG (or, with `kind` Image, a photo) at the pipeline's size.
pub fn read_sketch(path: &Path, kind: SketchKind, size: u32) -> anyhow::Result<StrokeSet> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    input::read_sketch(&bytes, kind, size, "sketch")
        .with_context(|| format!("reading the sketch {}", path.display()))
}

/// Writes `bytes` to `path` through a temporary file in the same directory, so a reader
/// never sees half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Writes a mesh; the extension picks the format.
pub fn write_mesh(mesh: &Mesh, path: &Path, options: &ExportOptions) -> anyhow::Result<()> {
    let bytes = io::export_bytes_with(mesh, &extension(path), options)
        .with_context(|| format!("encoding {}", path.display()))?;
    write_atomic(path, &bytes)
}

/// Writes the result mesh, its regenerated sketch if asked, and prints the summary (one line,
/// or the JSON of stats and timings).
pub fn finish(
    out: &EditOutcome,
    output: &Path,
    options: &ExportOptions,
    sketch_out: Option<&Path>,
    json: bool,
) -> anyhow::Result<()> {
    write_mesh(&out.mesh, output, options)?;
    if let Some(p) = sketch_out {
        write_atomic(p, &out.sketch_png())?;
    }
    if json {
        let v = serde_json::json!({
            "output": output.display().to_string(),
            "sketch": sketch_out.map(|p| p.display().to_string()),
            "removed_faces": out.removed_faces,
            "kept_faces": out.kept_faces,
            "stats": out.stats,
            "timings_ms": out.timings.stages,
            "source": out.source,
            "library_item": out.library_item,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let s = &out.stats;
        println!(
            "{}: {} faces, {} vertices ({} in, {} removed, {} added); {} tokens; {}{}",
            output.display(),
            s.faces,
            s.vertices,
            s.faces_in,
            s.faces_removed,
            s.faces_added,
            s.tokens,
            out.timings.summary(),
            match &out.library_item {
                Some(item) => format!(
                    "; from the library: {} (sha256 {}{})",
                    item.provenance.path,
                    &item.provenance.sha256[..item.provenance.sha256.len().min(12)],
                    item.provenance
                        .licence
                        .as_deref()
                        .map(|l| format!(", licence: {}", l.lines().next().unwrap_or("")))
                        .unwrap_or_default()
                ),
                None => String::new(),
            }
        );
    }
    Ok(())
}

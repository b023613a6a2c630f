//! `meshpad sketch`: render the sketch (edge map) of a mesh from a camera view to a PNG.

use std::path::PathBuf;

use anyhow::{bail, Context};
use meshpad_mesh::io::{import_path, Limits};
use meshpad_sketch::{
    edge_map, split_strokes, AutoRenderer, Camera, CpuRenderer, Renderer, View, WgpuRenderer,
};

/// Which renderer draws the depth, normal and face-id buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RendererChoice {
    /// The deterministic CPU rasteriser (the reference, used for training data).
    Cpu,
    /// wgpu; fails when no adapter is found.
    Gpu,
    /// wgpu when an adapter is found, otherwise the CPU (said once on stderr).
    Auto,
}

/// Arguments of `meshpad sketch`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input mesh (OBJ, PLY, STL, OFF, glTF or GLB); it is unit-cube normalised first.
    pub mesh: PathBuf,
    /// Camera azimuth in degrees: 0 = front (+z), 90 = right (+x), -90 = left.
    #[arg(
        long,
        allow_hyphen_values = true,
        requires = "elevation",
        conflicts_with = "view"
    )]
    pub azimuth: Option<f32>,
    /// Camera elevation in degrees above the horizon, [0, 89].
    #[arg(long, requires = "azimuth", conflicts_with = "view")]
    pub elevation: Option<f32>,
    /// A named evaluation view (elevation 30): top-left, top-front-left, top-front,
    /// top-front-right, top-right.
    #[arg(long)]
    pub view: Option<View>,
    /// Image side in pixels (the models use 128).
    #[arg(long, default_value_t = 128)]
    pub size: u32,
    /// Faces to draw as red edit strokes (I_r), e.g. `0-11,40`; the rest is black (I_k).
    #[arg(long)]
    pub edit_faces: Option<String>,
    /// Renderer.
    #[arg(long, value_enum, default_value_t = RendererChoice::Cpu)]
    pub renderer: RendererChoice,
    /// Output PNG: white background, black kept strokes, red edit strokes.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let camera = match (args.view, args.azimuth, args.elevation) {
        (Some(v), None, None) => Camera::view(v),
        (None, Some(az), Some(el)) => Camera::new(az, el)?,
        _ => bail!("give either --view NAME or both --azimuth DEG and --elevation DEG"),
    };
    let mesh = import_path(&args.mesh, &Limits::default())
        .with_context(|| format!("importing {}", args.mesh.display()))?
        .normalized();
    let edited = match &args.edit_faces {
        Some(spec) => parse_faces(spec, mesh.faces().len())?,
        None => Vec::new(),
    };
    let (buffers, renderer) = match args.renderer {
        RendererChoice::Cpu => (
            CpuRenderer.render_mesh(&mesh, &camera, args.size)?,
            "cpu".to_owned(),
        ),
        RendererChoice::Gpu => {
            let gpu = WgpuRenderer::new()?;
            let name = format!("gpu: {}", gpu.adapter());
            (gpu.render_mesh(&mesh, &camera, args.size)?, name)
        }
        RendererChoice::Auto => {
            let (r, fallback) = AutoRenderer::detect();
            if let Some(why) = fallback {
                eprintln!("meshpad: {why}; using the CPU renderer");
            }
            (r.render_mesh(&mesh, &camera, args.size)?, r.describe())
        }
    };
    let strokes = split_strokes(&edge_map(&buffers), &buffers, &edited);
    std::fs::write(&args.output, strokes.to_png())
        .with_context(|| format!("writing {}", args.output.display()))?;
    println!(
        "{}",
        serde_json::json!({
            "output": args.output.display().to_string(),
            "azimuth": camera.azimuth_deg(),
            "elevation": camera.elevation_deg(),
            "size": args.size,
            "renderer": renderer,
            "keep_pixels": strokes.keep.count(),
            "edit_pixels": strokes.edit.count(),
        })
    );
    Ok(())
}

/// Parses `0-11,40` into a per-face mask of `face_count` entries.
fn parse_faces(spec: &str, face_count: usize) -> anyhow::Result<Vec<bool>> {
    let mut mask = vec![false; face_count];
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (lo, hi) = match part.split_once('-') {
            Some((a, b)) => (a.trim().parse::<usize>(), b.trim().parse::<usize>()),
            None => (part.parse::<usize>(), part.parse::<usize>()),
        };
        let (Ok(lo), Ok(hi)) = (lo, hi) else {
            bail!("--edit-faces: {part:?} is not a face index or range like 0-11");
        };
        if lo > hi || hi >= face_count {
            bail!("--edit-faces: {part:?} is outside the mesh's {face_count} faces");
        }
        mask[lo..=hi].iter_mut().for_each(|m| *m = true);
    }
    Ok(mask)
}

//! `meshpad render`: a shaded preview of a mesh in a view, as a PNG, to look at a result
//! without another tool (the picture `meshpad demo` writes for each step).

use std::path::PathBuf;

use anyhow::{bail, Context};
use meshpad_mesh::io::{import_path, Limits};
use meshpad_pipeline::render::shaded;

use super::common;

/// Arguments of `meshpad render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input mesh (OBJ, PLY, STL, OFF, glTF or GLB); it is unit-cube normalised first.
    pub mesh: PathBuf,
    /// The view: a name (top-left, top-front-left, top-front, top-front-right, top-right) or
    /// AZIMUTH,ELEVATION in degrees (azimuth -90..90, elevation 0..60).
    #[arg(long, allow_hyphen_values = true)]
    pub view: String,
    /// Image side in pixels.
    #[arg(long, default_value_t = 512)]
    pub size: u32,
    /// Output PNG: the faces coloured by their normals on white.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Largest image side accepted (a 4096 x 4096 RGB picture is 48 MiB).
const MAX_SIZE: u32 = 4096;

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let camera = common::view(&args.view)?;
    if !(1..=MAX_SIZE).contains(&args.size) {
        bail!("--size must be 1..={MAX_SIZE}, not {}", args.size);
    }
    let ext = args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if ext.as_deref() != Some("png") {
        bail!("output {} must end in .png", args.output.display());
    }
    let mesh = import_path(&args.mesh, &Limits::default())
        .with_context(|| format!("importing {}", args.mesh.display()))?;
    let img = shaded(&mesh, &camera, args.size);
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .context("encoding the PNG")?;
    common::write_atomic(&args.output, &png.into_inner())?;
    println!(
        "{}",
        serde_json::json!({
            "output": args.output.display().to_string(),
            "azimuth": camera.azimuth_deg(),
            "elevation": camera.elevation_deg(),
            "size": args.size,
            "faces": mesh.faces().len(),
        })
    );
    Ok(())
}

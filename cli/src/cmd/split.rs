//! `meshpad add` and `meshpad delete`: one addition or deletion with a stroke split the caller
//! made (black strokes kept, red strokes the edit), in process.

use std::path::PathBuf;

use meshpad_engine::CancelToken;
use meshpad_pipeline::input::SketchKind;

use super::common::{self, RunArgs};

/// Arguments of `meshpad add` and `meshpad delete`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The mesh (OBJ, PLY, STL, OFF, glTF or GLB).
    pub mesh: PathBuf,
    /// The sketch: black strokes are kept, red strokes are new (add) or erased (delete).
    pub sketch: PathBuf,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Which of the two.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Red strokes are new.
    Add,
    /// Red strokes are erased.
    Delete,
}

/// Runs `meshpad add` or `meshpad delete`.
pub fn run(args: Args, kind: Kind) -> anyhow::Result<()> {
    let mesh = common::read_mesh(&args.mesh)?;
    if let Some((camera, remote)) = args.run.remote()? {
        let png = super::remote::read(&args.sketch)?;
        let out = remote.split(
            kind == Kind::Add,
            &mesh,
            &camera,
            png,
            &args.run.gen.options(),
        )?;
        return args.run.finish(&out);
    }
    let (camera, pipeline) = args.run.prepare()?;
    let strokes = common::read_sketch(&args.sketch, SketchKind::Drawing, pipeline.image_size())?;
    let cancel = CancelToken::new();
    let options = args.run.gen.options();
    let out = match kind {
        Kind::Add => pipeline.add(&mesh, camera, &strokes, &options, &cancel, &mut |_| {})?,
        Kind::Delete => pipeline.delete(&mesh, camera, &strokes, &options, &cancel)?,
    };
    args.run.finish(&out)
}

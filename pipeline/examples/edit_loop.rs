//! The edit loop in pictures, for the README: a mesh, its sketch, an erase edit and a draw
//! edit with the shipped models, each with the sketch regenerated for the next edit.
//!
//! ```sh
//! cargo run --release -p meshpad-pipeline --example edit_loop -- docs/edit-loop.png
//! ```
//!
//! Rows: erase (old sketch, edited sketch, mesh before, mesh after, regenerated sketch), then
//! draw (the same five). Prints each edit's stats and per-stage timings.

use std::sync::Arc;

use image::{Rgb, RgbImage};
use meshpad_engine::{CancelToken, CpuBackend};
use meshpad_mesh::{Mesh, Vec3};
use meshpad_pipeline::local::{default_models_dir, load_addition, load_deletion, load_library};
use meshpad_pipeline::render::mesh_sketch;
use meshpad_pipeline::{EditOutcome, LocalAdder, LocalDeleter, Options, Pipeline};
use meshpad_sketch::{edge_map, shapes, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet, View};

const TILE: u32 = 256;

fn shaded(mesh: &Mesh, cam: &Camera) -> RgbImage {
    meshpad_pipeline::render::shaded(mesh, cam, TILE)
}

fn sketch_tile(b: &Bitmap) -> RgbImage {
    let small = StrokeSet::keep_only(b.clone()).to_rgb();
    image::imageops::resize(&small, TILE, TILE, image::imageops::FilterType::Nearest)
}

fn report(what: &str, out: &EditOutcome) {
    println!(
        "{what}: {} faces in, {} removed, {} added; {}",
        out.stats.faces_in,
        out.stats.faces_removed,
        out.stats.faces_added,
        out.timings.summary()
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "edit-loop.png".to_owned());
    let models = default_models_dir();
    let be = Arc::new(CpuBackend::new(0));
    let p = Pipeline::new(
        Arc::new(LocalDeleter::new(load_deletion(&models, be.clone())?)),
        Arc::new(LocalAdder::new(load_addition(&models, be)?, 32)),
    )?
    .with_library(load_library(&models, None)?);
    let (v, f) = shapes::chair();
    let mesh = Mesh::new(v, f)?;
    let cam = Camera::view(View::TopFrontLeft);
    let cancel = CancelToken::new();
    let size = p.image_size();

    // Erase the backrest's strokes (the top of the drawing).
    let old = mesh_sketch(&mesh, &cam, size)?;
    let mut erased = old.clone();
    for y in 0..50 {
        for x in 0..size {
            erased.set(i64::from(x), i64::from(y), false);
        }
    }
    let e1 = p.edit(
        &mesh,
        cam,
        &old,
        &erased,
        &Options::default(),
        &cancel,
        &mut |_| {},
    )?;
    report("erase", &e1);

    // Draw an armrest on the regenerated sketch.
    let mut arm = (Vec::new(), Vec::new());
    shapes::push_box(
        &mut arm,
        Vec3::new(0.25, 0.05, -0.3),
        Vec3::new(0.3, 0.25, 0.3),
    );
    let drawn = e1
        .sketch
        .or(&edge_map(&CpuRenderer.render(&arm.0, &arm.1, &cam, size)?))?;
    let options = Options {
        seed: 1,
        ..Options::default()
    };
    let e2 = p.edit(
        &e1.mesh,
        cam,
        &e1.sketch,
        &drawn,
        &options,
        &cancel,
        &mut |_| {},
    )?;
    report("draw", &e2);

    let rows = [
        [
            sketch_tile(&old),
            sketch_tile(&erased),
            shaded(&mesh, &cam),
            shaded(&e1.mesh, &cam),
            sketch_tile(&e1.sketch),
        ],
        [
            sketch_tile(&e1.sketch),
            sketch_tile(&drawn),
            shaded(&e1.mesh, &cam),
            shaded(&e2.mesh, &cam),
            sketch_tile(&e2.sketch),
        ],
    ];
    let gap = 8;
    let mut strip = RgbImage::from_pixel(5 * TILE + 4 * gap, 2 * TILE + gap, Rgb([200, 200, 200]));
    for (r, row) in rows.iter().enumerate() {
        for (c, tile) in row.iter().enumerate() {
            image::imageops::replace(
                &mut strip,
                tile,
                i64::from(c as u32 * (TILE + gap)),
                i64::from(r as u32 * (TILE + gap)),
            );
        }
    }
    strip.save(&path)?;
    println!("wrote {path}");
    Ok(())
}

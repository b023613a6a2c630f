//! Writes sample shapes of every category as OBJ files, prints a face-count summary per
//! category and renders a contact sheet (shaded view above the edge sketch, one column per
//! seed, one row per category) to look at.
//!
//! ```text
//! cargo run -p meshpad-data --example dump_shapes -- [OUT_DIR] [PER_CATEGORY] [SPLIT]
//! ```
//!
//! Defaults: `target/shapes`, 8 shapes per category, `train`. The summary statistics use 200
//! seeds per category regardless of `PER_CATEGORY`.

use std::error::Error;
use std::path::PathBuf;
use std::time::Instant;

use image::{Rgb, RgbImage};
use meshpad_data::shapes::{generate_shape, seed_range, Category, Split};
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::{edge_map, Camera, CpuRenderer, Renderer, StrokeSet};

const TILE: u32 = 160;
const STATS_SEEDS: u64 = 200;

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "target/shapes".into()));
    let per: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(8);
    let split: Split = args
        .next()
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(Split::Train);
    std::fs::create_dir_all(&out)?;
    let start = seed_range(split).start;

    println!(
        "{:<10} {:>5} {:>5} {:>6} {:>5} {:>5} {:>8} {:>9}",
        "category", "min", "p10", "median", "p90", "max", "q/raw", "variants"
    );
    let mut all = Vec::new();
    let t0 = Instant::now();
    let mut generated = 0u64;
    for &c in Category::ALL {
        let mut faces = Vec::new();
        let mut kept = 0.0f64;
        let mut variants = std::collections::BTreeSet::new();
        for seed in start..start + STATS_SEEDS {
            let shape = generate_shape(c, seed, split)?;
            generated += 1;
            let n = shape.mesh.faces().len();
            let q = QuantizedMesh::from_mesh(&shape.mesh);
            kept += q.faces().len() as f64 / n as f64;
            faces.push(n);
            variants.insert(shape.tags.join("+"));
        }
        faces.sort_unstable();
        let pct = |p: usize| faces[(faces.len() - 1) * p / 100];
        println!(
            "{:<10} {:>5} {:>5} {:>6} {:>5} {:>5} {:>8.3} {:>9}",
            c.name(),
            faces[0],
            pct(10),
            pct(50),
            pct(90),
            faces[faces.len() - 1],
            kept / STATS_SEEDS as f64,
            variants.len()
        );
        all.extend(faces);
    }
    let elapsed = t0.elapsed();
    all.sort_unstable();
    println!(
        "all: {} shapes, median {} faces, {} under 40, {} over 400, max {}; {:.1} us per shape (incl. quantization)",
        all.len(),
        all[all.len() / 2],
        all.iter().filter(|&&f| f < 40).count(),
        all.iter().filter(|&&f| f > 400).count(),
        all[all.len() - 1],
        elapsed.as_secs_f64() * 1e6 / generated as f64
    );

    // OBJ files and the contact sheet.
    let camera = Camera::new(35.0, 25.0)?;
    let rows = Category::ALL.len() as u32;
    let mut sheet = RgbImage::from_pixel(TILE * per as u32, 2 * TILE * rows, Rgb([255, 255, 255]));
    for (row, &c) in Category::ALL.iter().enumerate() {
        for k in 0..per {
            let seed = start + k;
            let shape = generate_shape(c, seed, split)?;
            let path = out.join(format!("{}_{}_{}.obj", c.name(), split.name(), k));
            meshpad_mesh::io::export_path(&shape.mesh, &path)?;
            let norm = shape.mesh.normalized();
            let buffers = CpuRenderer.render(norm.vertices(), norm.faces(), &camera, TILE)?;
            let light = glam::Vec3::new(0.4, 0.8, 0.6).normalize();
            let (x0, y0) = (k as u32 * TILE, row as u32 * 2 * TILE);
            for (i, (n, id)) in buffers.normal().iter().zip(buffers.face_id()).enumerate() {
                if id.is_some() {
                    let shade = (60.0 + 180.0 * n.dot(light).abs()) as u8;
                    sheet.put_pixel(
                        x0 + i as u32 % TILE,
                        y0 + i as u32 / TILE,
                        Rgb([shade, shade, (shade as f32 * 0.9) as u8]),
                    );
                }
            }
            let sketch = StrokeSet::keep_only(edge_map(&buffers)).to_rgb();
            for (x, y, p) in sketch.enumerate_pixels() {
                sheet.put_pixel(x0 + x, y0 + TILE + y, *p);
            }
        }
    }
    let sheet_path = out.join(format!("contact_sheet_{}.png", split.name()));
    sheet.save(&sheet_path)?;
    println!(
        "wrote {} OBJ files and {}",
        per * rows as u64,
        sheet_path.display()
    );
    Ok(())
}

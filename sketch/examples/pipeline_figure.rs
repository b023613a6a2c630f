//! Writes the pipeline figure (`docs/sketch-pipeline.png` by default): for three hand-built
//! meshes, one row each of depth, normals, edge map and the red/black stroke split.
//!
//! `cargo run -p meshpad-sketch --example pipeline_figure -- [OUT.png]`

use image::{Rgb, RgbImage};
use meshpad_sketch::camera::CAMERA_DISTANCE;
use meshpad_sketch::{edge_map, shapes, split_strokes, Camera, CpuRenderer, Renderer, View};

const SIZE: u32 = 256;
const GAP: u32 = 6;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "docs/sketch-pipeline.png".into());
    let chair = shapes::chair();
    let table = shapes::table();
    let house = shapes::house();
    // (mesh, view, edited faces M_r): the chair's backrest, the table's top, the house's roof
    // and chimney.
    let rows = [
        (
            &chair,
            Camera::view(View::TopFrontLeft),
            (60..72).collect::<Vec<usize>>(),
        ),
        (&table, Camera::view(View::TopFrontRight), (0..12).collect()),
        (&house, Camera::new(30.0, 20.0)?, (12..32).collect()),
    ];
    let w = 4 * SIZE + 5 * GAP;
    let h = rows.len() as u32 * SIZE + (rows.len() as u32 + 1) * GAP;
    let mut fig = RgbImage::from_pixel(w, h, Rgb([200, 200, 200]));
    for (r, ((v, f), view, edited)) in rows.iter().enumerate() {
        let buffers = CpuRenderer.render(v, f, view, SIZE)?;
        let edges = edge_map(&buffers);
        let mask: Vec<bool> = (0..f.len()).map(|i| edited.contains(&i)).collect();
        let split = split_strokes(&edges, &buffers, &mask);
        let depth = RgbImage::from_fn(SIZE, SIZE, |x, y| {
            let d = buffers.depth()[(y * SIZE + x) as usize];
            if d.is_finite() {
                // Near is bright; the unit cube spans CAMERA_DISTANCE +- 0.87.
                let t = ((CAMERA_DISTANCE + 0.87 - d) / 1.74).clamp(0.0, 1.0);
                let g = (40.0 + 215.0 * t) as u8;
                Rgb([g, g, g])
            } else {
                Rgb([255, 255, 255])
            }
        });
        let normal = RgbImage::from_fn(SIZE, SIZE, |x, y| {
            let n = buffers.normal()[(y * SIZE + x) as usize];
            if n == glam::Vec3::ZERO {
                Rgb([255, 255, 255])
            } else {
                let c = (n * 0.5 + 0.5) * 255.0;
                Rgb([c.x as u8, c.y as u8, c.z as u8])
            }
        });
        let edge_img = meshpad_sketch::StrokeSet::keep_only(edges.clone()).to_rgb();
        let split_img = split.to_rgb();
        for (c, tile) in [depth, normal, edge_img, split_img].iter().enumerate() {
            let (ox, oy) = (GAP + c as u32 * (SIZE + GAP), GAP + r as u32 * (SIZE + GAP));
            image::imageops::replace(&mut fig, tile, i64::from(ox), i64::from(oy));
        }
    }
    fig.save(&out)?;
    println!("wrote {out}");
    Ok(())
}

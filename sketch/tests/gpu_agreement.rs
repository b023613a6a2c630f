//! The wgpu renderer against the CPU reference: for the same meshes and views, at least 95%
//! of each edge map's pixels lie within one pixel of the other's.
//!
//! Needs a wgpu adapter; CI has lavapipe (mesa-vulkan-drivers). Without one the test says
//! that it skips and why, and passes.

use meshpad_sketch::{edge_map, shapes, Camera, CpuRenderer, Renderer, View, WgpuRenderer};

#[test]
fn wgpu_edge_maps_agree_with_cpu() {
    let gpu = match WgpuRenderer::new() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("skipping wgpu_edge_maps_agree_with_cpu: {e} (install mesa-vulkan-drivers for lavapipe)");
            return;
        }
    };
    eprintln!("wgpu adapter: {}", gpu.adapter());
    let meshes = [
        ("chair", shapes::chair()),
        ("table", shapes::table()),
        ("house", shapes::house()),
        ("bench", shapes::bench_mesh()),
    ];
    let mut cameras: Vec<Camera> = View::ALL.iter().map(|&v| Camera::view(v)).collect();
    cameras.push(Camera::new(-70.0, 5.0).unwrap());
    cameras.push(Camera::new(20.0, 60.0).unwrap());
    let mut worst = 1.0f64;
    for (name, (v, f)) in &meshes {
        for cam in &cameras {
            for size in [128, 256] {
                let c = CpuRenderer.render(v, f, cam, size).unwrap();
                let g = gpu.render(v, f, cam, size).unwrap();
                // Face coverage first: the rasterisers should agree nearly pixel for pixel.
                let same = c
                    .face_id()
                    .iter()
                    .zip(g.face_id())
                    .filter(|(a, b)| a == b)
                    .count();
                let n = (size * size) as f64;
                assert!(
                    same as f64 >= 0.99 * n,
                    "{name} {cam:?} {size}: face ids agree on {same}"
                );
                let (ec, eg) = (edge_map(&c), edge_map(&g));
                let cg = ec.fraction_near(&eg, 1).unwrap();
                let gc = eg.fraction_near(&ec, 1).unwrap();
                worst = worst.min(cg).min(gc);
                assert!(
                    cg >= 0.95 && gc >= 0.95,
                    "{name} az {} el {} size {size}: cpu->gpu {cg:.3}, gpu->cpu {gc:.3}",
                    cam.azimuth_deg(),
                    cam.elevation_deg()
                );
            }
        }
    }
    eprintln!("worst edge agreement within 1 px: {worst:.4}");
}

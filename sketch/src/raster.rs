//! The CPU rasteriser: the reference renderer, deterministic and driver-free.
//!
//! Triangles are snapped to a fixed-point grid ([`SUBPIXEL_BITS`] fractional bits) and
//! rasterised with integer edge functions and the top-left fill rule, so triangles that share
//! an edge cover every pixel centre on it exactly once: no cracks that would show as false
//! silhouettes in the edge map, and bit-identical output on every machine. Depth is tested on
//! `1 / depth`, which is linear in screen space (perspective-correct).

use glam::Vec3;

use crate::buffers::{check_mesh, check_size, view_face_normals};
use crate::camera::NEAR;
use crate::{Camera, RenderBuffers, Renderer, SketchError};

/// Fractional bits of the fixed-point screen coordinates (1/256 pixel, as GPUs snap).
const SUBPIXEL_BITS: u32 = 8;
const ONE: i64 = 1 << SUBPIXEL_BITS;
const HALF: i64 = ONE / 2;

/// The reference CPU renderer (see the module docs).
#[derive(Debug, Clone, Copy, Default)]
pub struct CpuRenderer;

impl Renderer for CpuRenderer {
    fn render(
        &self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        camera: &Camera,
        size: u32,
    ) -> Result<RenderBuffers, SketchError> {
        check_size(size)?;
        check_mesh(vertices, faces)?;
        let view_matrix = camera.view_matrix();
        let view: Vec<Vec3> = vertices
            .iter()
            .map(|&v| view_matrix.transform_point3(v))
            .collect();
        let screen: Vec<Option<ScreenVertex>> =
            view.iter().map(|&v| ScreenVertex::new(v, size)).collect();
        let mut target = Target::new(size);
        for (id, f) in faces.iter().enumerate() {
            let (Some(a), Some(b), Some(c)) = (
                screen[f[0] as usize],
                screen[f[1] as usize],
                screen[f[2] as usize],
            ) else {
                continue;
            };
            // Face ids are stored as u32; a mesh with more faces cannot be addressed.
            let Ok(id) = u32::try_from(id) else { break };
            target.triangle(id, [a, b, c]);
        }
        let normals = view_face_normals(&view, faces);
        Ok(target.finish(&normals))
    }
}

/// A vertex projected to fixed-point pixel coordinates.
#[derive(Debug, Clone, Copy)]
struct ScreenVertex {
    x: i64,
    y: i64,
    inv_depth: f32,
}

impl ScreenVertex {
    fn new(v: Vec3, size: u32) -> Option<ScreenVertex> {
        let depth = -v.z;
        if depth.is_nan() || depth < NEAR {
            return None;
        }
        let s = size as f32;
        let k = 0.5 * s / (Camera::tan_half_fov() * depth);
        let (x, y) = (0.5 * s + v.x * k, 0.5 * s - v.y * k);
        // Far outside the image the fixed-point products could overflow; such triangles
        // (impossible for normalised meshes) are dropped.
        let limit = 4.0 * s + 64.0;
        if !(x.abs() < limit && y.abs() < limit) {
            return None;
        }
        Some(ScreenVertex {
            x: (x * ONE as f32).round() as i64,
            y: (y * ONE as f32).round() as i64,
            inv_depth: 1.0 / depth,
        })
    }
}

/// An edge function `w(p) = a * p.x + b * p.y + c` in fixed point, with the fill-rule bias
/// folded in so that "covered" is `w >= 0`.
#[derive(Debug, Clone, Copy)]
struct Edge {
    a: i64,
    b: i64,
}

impl Edge {
    /// The edge from `p` to `q`, oriented so the triangle interior is on the positive side.
    fn new(p: ScreenVertex, q: ScreenVertex) -> Edge {
        Edge {
            a: p.y - q.y,
            b: q.x - p.x,
        }
    }

    fn eval(&self, p: ScreenVertex, x: i64, y: i64) -> i64 {
        self.a * (x - p.x) + self.b * (y - p.y)
    }

    /// Top-left rule: pixel centres exactly on the edge belong to the triangle whose edge
    /// function has a positive `a` (or zero `a` and positive `b`). The neighbour across the
    /// shared edge has the exact negation, so exactly one of them owns the pixel.
    fn bias(&self) -> i64 {
        if self.a > 0 || (self.a == 0 && self.b > 0) {
            0
        } else {
            -1
        }
    }
}

/// The buffers being rasterised into.
struct Target {
    size: u32,
    /// `1 / depth`, 0 on background (so larger is nearer).
    inv_depth: Vec<f32>,
    face: Vec<u32>,
}

const NO_FACE: u32 = u32::MAX;

impl Target {
    fn new(size: u32) -> Target {
        let n = size as usize * size as usize;
        Target {
            size,
            inv_depth: vec![0.0; n],
            face: vec![NO_FACE; n],
        }
    }

    fn triangle(&mut self, id: u32, [v0, mut v1, mut v2]: [ScreenVertex; 3]) {
        let mut area = Edge::new(v1, v2).eval(v1, v0.x, v0.y);
        if area == 0 {
            return;
        }
        if area < 0 {
            std::mem::swap(&mut v1, &mut v2);
            area = -area;
        }
        // Pixel bounding box (pixel centres at i + 0.5), clipped to the image.
        let size = i64::from(self.size);
        let min_x = v0.x.min(v1.x).min(v2.x);
        let max_x = v0.x.max(v1.x).max(v2.x);
        let min_y = v0.y.min(v1.y).min(v2.y);
        let max_y = v0.y.max(v1.y).max(v2.y);
        let x0 = ((min_x - HALF + ONE - 1) >> SUBPIXEL_BITS).max(0);
        let x1 = ((max_x - HALF) >> SUBPIXEL_BITS).min(size - 1);
        let y0 = ((min_y - HALF + ONE - 1) >> SUBPIXEL_BITS).max(0);
        let y1 = ((max_y - HALF) >> SUBPIXEL_BITS).min(size - 1);
        if x0 > x1 || y0 > y1 {
            return;
        }
        // w0 is opposite v0 (edge v1 -> v2), and so on; w0 + w1 + w2 = area.
        let e0 = Edge::new(v1, v2);
        let e1 = Edge::new(v2, v0);
        let e2 = Edge::new(v0, v1);
        let (b0, b1, b2) = (e0.bias(), e1.bias(), e2.bias());
        let inv_area = 1.0 / area as f64;
        // Per-vertex 1/depth scaled by 1/area, so depth = sum(w_i * k_i).
        let k0 = (f64::from(v0.inv_depth) * inv_area) as f32;
        let k1 = (f64::from(v1.inv_depth) * inv_area) as f32;
        let k2 = (f64::from(v2.inv_depth) * inv_area) as f32;
        let (step0, step1, step2) = (e0.a * ONE, e1.a * ONE, e2.a * ONE);
        let stride = self.size as usize;
        for py in y0..=y1 {
            let cy = (py << SUBPIXEL_BITS) + HALF;
            let cx = (x0 << SUBPIXEL_BITS) + HALF;
            let mut w0 = e0.eval(v1, cx, cy) + b0;
            let mut w1 = e1.eval(v2, cx, cy) + b1;
            let mut w2 = e2.eval(v0, cx, cy) + b2;
            let row = py as usize * stride;
            for px in x0..=x1 {
                if (w0 | w1 | w2) >= 0 {
                    // The bias is at most 1 unit out of `area`: negligible for depth.
                    let iz = w0 as f32 * k0 + w1 as f32 * k1 + w2 as f32 * k2;
                    let i = row + px as usize;
                    if iz > self.inv_depth[i] {
                        self.inv_depth[i] = iz;
                        self.face[i] = id;
                    }
                }
                w0 += step0;
                w1 += step1;
                w2 += step2;
            }
        }
    }

    fn finish(self, normals: &[Vec3]) -> RenderBuffers {
        let depth = self
            .inv_depth
            .iter()
            .zip(&self.face)
            .map(|(&iz, &f)| {
                if f == NO_FACE || iz <= 0.0 {
                    f32::INFINITY
                } else {
                    1.0 / iz
                }
            })
            .collect();
        let face = self
            .face
            .iter()
            .map(|&f| (f != NO_FACE).then_some(f))
            .collect();
        RenderBuffers::from_faces(self.size, depth, face, normals)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CAMERA_DISTANCE;
    use crate::shapes;

    fn quad(z: f32, half: f32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        (
            vec![
                Vec3::new(-half, -half, z),
                Vec3::new(half, -half, z),
                Vec3::new(half, half, z),
                Vec3::new(-half, half, z),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn shared_edges_are_watertight() {
        // A quad split along its diagonal: every pixel inside is covered exactly once and the
        // diagonal leaves no hole.
        let (v, f) = quad(0.0, 0.4);
        let b = CpuRenderer.render(&v, &f, &Camera::FRONT, 64).unwrap();
        let ids = b.face_id();
        let covered = ids.iter().filter(|f| f.is_some()).count();
        // Count pixels per row: a convex quad gives one contiguous run per row.
        for y in 0..64 {
            let row = &ids[y * 64..(y + 1) * 64];
            let first = row.iter().position(Option::is_some);
            let last = row.iter().rposition(Option::is_some);
            if let (Some(a), Some(z)) = (first, last) {
                assert!(row[a..=z].iter().all(Option::is_some), "hole in row {y}");
            }
        }
        assert!(covered > 0);
        // Both faces are visible.
        assert!(ids.contains(&Some(0)) && ids.contains(&Some(1)));
    }

    #[test]
    fn depth_normal_and_background() {
        let (v, f) = quad(0.2, 0.3);
        let b = CpuRenderer.render(&v, &f, &Camera::FRONT, 32).unwrap();
        let centre = 16 * 32 + 16;
        assert!((b.depth()[centre] - (CAMERA_DISTANCE - 0.2)).abs() < 1e-4);
        assert!(b.normal()[centre].abs_diff_eq(Vec3::Z, 1e-5));
        assert_eq!(b.depth()[0], f32::INFINITY);
        assert_eq!(b.normal()[0], Vec3::ZERO);
        assert_eq!(b.face_id()[0], None);
    }

    #[test]
    fn nearer_face_wins_regardless_of_order() {
        let (mut v, mut f) = quad(-0.3, 0.3);
        let (v2, f2) = quad(0.3, 0.2);
        let base = v.len() as u32;
        v.extend(v2);
        f.extend(f2.iter().map(|t| t.map(|i| i + base)));
        let centre = 16 * 32 + 16;
        let front = CpuRenderer.render(&v, &f, &Camera::FRONT, 32).unwrap();
        assert!(matches!(front.face_id()[centre], Some(2 | 3)));
        f.reverse();
        let reversed = CpuRenderer.render(&v, &f, &Camera::FRONT, 32).unwrap();
        assert!(matches!(reversed.face_id()[centre], Some(0 | 1)));
        assert_eq!(front.depth(), reversed.depth());
    }

    #[test]
    fn winding_does_not_matter_and_normals_face_camera() {
        let (v, f) = quad(0.0, 0.3);
        let flipped: Vec<[u32; 3]> = f.iter().map(|&[a, b, c]| [a, c, b]).collect();
        let cam = Camera::new(30.0, 20.0).unwrap();
        let x = CpuRenderer.render(&v, &f, &cam, 48).unwrap();
        let y = CpuRenderer.render(&v, &flipped, &cam, 48).unwrap();
        assert_eq!(x, y);
        assert!(x.normal().iter().all(|n| *n == Vec3::ZERO || n.z > 0.0));
    }

    #[test]
    fn deterministic_and_sized() {
        let (v, f) = shapes::chair();
        let cam = Camera::view(crate::View::TopFrontLeft);
        let a = CpuRenderer.render(&v, &f, &cam, 77).unwrap();
        let b = CpuRenderer.render(&v, &f, &cam, 77).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.depth().len(), 77 * 77);
        assert!(a.coverage() > 500);
    }

    #[test]
    fn wild_geometry_does_not_panic() {
        // Vertices far outside the unit cube, behind and right at the camera: no panic, and
        // whatever is drawn has finite depth.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let v: Vec<Vec3> = (0..300)
            .map(|i| Vec3::new(next(), next(), next()) * if i % 3 == 0 { 1e4 } else { 3.0 })
            .collect();
        let f: Vec<[u32; 3]> = (0..100).map(|i| [i * 3, i * 3 + 1, i * 3 + 2]).collect();
        for cam in [Camera::FRONT, Camera::new(-80.0, 55.0).unwrap()] {
            let b = CpuRenderer.render(&v, &f, &cam, 64).unwrap();
            for (d, id) in b.depth().iter().zip(b.face_id()) {
                assert_eq!(d.is_finite(), id.is_some());
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let (v, f) = quad(0.0, 0.3);
        let cam = Camera::FRONT;
        assert!(matches!(
            CpuRenderer.render(&v, &f, &cam, 0),
            Err(SketchError::InvalidSize { .. })
        ));
        assert!(matches!(
            CpuRenderer.render(&v, &[[0, 1, 9]], &cam, 8),
            Err(SketchError::FaceOutOfRange {
                face: 0,
                index: 9,
                ..
            })
        ));
        let mut bad = v.clone();
        bad[2].x = f32::NAN;
        assert!(matches!(
            CpuRenderer.render(&bad, &f, &cam, 8),
            Err(SketchError::NonFiniteVertex { vertex: 2 })
        ));
        // Geometry behind the camera or degenerate is skipped, not an error.
        let behind = vec![
            Vec3::new(0.0, 0.0, 5.0),
            Vec3::new(1.0, 0.0, 5.0),
            Vec3::new(0.0, 1.0, 5.0),
        ];
        let b = CpuRenderer
            .render(&behind, &[[0, 1, 2], [0, 0, 0]], &cam, 8)
            .unwrap();
        assert_eq!(b.coverage(), 0);
    }
}

//! Edge extraction: Canny on the depth and normal renders, merged, thinned to 1 px.
//!
//! The paper runs Canny separately on the depth and the normal image and merges the two maps.
//! Here the two are merged one step earlier, which gives the same strokes without the doubled
//! lines an OR of two maps leaves where a crease and an occlusion lie one pixel apart: the
//! four channels (depth, normal x/y/z) are each differentiated and weighted by their own
//! threshold, and their gradients combined into one (Di Zenzo's multi-channel gradient, the
//! largest eigenvalue of the summed structure tensor). Then the usual Canny steps follow on
//! that one magnitude: non-maximum suppression along the gradient, hysteresis between a low
//! and a high threshold (8-connected), and a final Zhang-Suen thinning so every stroke is
//! one pixel wide.
//!
//! The images are exact renders, so no Gaussian pre-blur is applied (it would only round
//! corners), and the derivative is a 2x2 difference rather than Sobel's 3x3 (see
//! `gradient_accumulate`); NMS breaks remaining exact ties toward one side.
//! This module is a hot path (training data renders three views per sample) and is written
//! by hand over flat `f32` planes; `imageproc`'s Canny serves photographs ([`crate::photo`]).

use crate::camera::BACKGROUND_DEPTH;
use crate::{Bitmap, RenderBuffers};

/// Thresholds of the edge extractor.
///
/// Gradients are scaled so a step of height `h` between two pixels reads `h`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeParams {
    /// Depth step (unit-cube units) that makes a strong edge on its own: occlusions and
    /// silhouettes.
    pub depth_step: f32,
    /// Crease angle in degrees that makes a strong edge on its own.
    pub crease_deg: f32,
    /// Weak-edge threshold as a fraction of the strong one (Canny's low/high ratio).
    pub low_ratio: f32,
}

impl Default for EdgeParams {
    /// A 0.1 depth step (a tenth of the unit cube), a 35 deg crease, low/high 0.7: low-poly
    /// parts keep their creases, smooth tessellation (22.5 deg facets and finer) stays clean.
    fn default() -> Self {
        EdgeParams {
            depth_step: 0.1,
            crease_deg: 35.0,
            low_ratio: 0.7,
        }
    }
}

/// The edge map (sketch) of a render with the default [`EdgeParams`].
pub fn edge_map(buffers: &RenderBuffers) -> Bitmap {
    edge_map_with(buffers, &EdgeParams::default())
}

/// The edge map of a render with explicit thresholds.
pub fn edge_map_with(buffers: &RenderBuffers, params: &EdgeParams) -> Bitmap {
    let n = buffers.size() as usize;
    let strength = gradient(buffers, params);
    let low = params.low_ratio.clamp(0.0, 1.0);
    let (high2, low2) = (1.0, low * low);
    let candidates = suppress(&strength, n, low2);
    let mut edges = hysteresis(&candidates, &strength.magnitude2, n, high2);
    thin(&mut edges, n);
    let size = buffers.size();
    // The plane has exactly size * size entries by construction.
    Bitmap::from_pixels(size, size, edges).unwrap_or_else(|_| Bitmap::new(size, size))
}

/// Combined gradient per pixel: squared magnitude (1.0 = strong threshold) and the
/// quantised direction for non-maximum suppression.
struct Gradient {
    magnitude2: Vec<f32>,
    direction: Vec<u8>,
}

/// Direction bins: the neighbour pair NMS compares against.
const DIR_X: u8 = 0;
const DIR_Y: u8 = 1;
const DIR_DIAG: u8 = 2; // gradient along (+1, +1)
const DIR_ANTI: u8 = 3; // gradient along (+1, -1)

fn gradient(buffers: &RenderBuffers, params: &EdgeParams) -> Gradient {
    let n = buffers.size() as usize;
    let len = n * n;
    // Channel weights: a threshold-sized response maps to 1.0. A step h reads h, and a
    // crease of angle t changes the unit normal by 2 sin(t / 2).
    let depth_w = 1.0 / params.depth_step.max(1e-6);
    let crease = 2.0 * (params.crease_deg.clamp(0.1, 180.0).to_radians() * 0.5).sin();
    let normal_w = 1.0 / crease;
    let mut plane = vec![0.0f32; len];
    let (mut gxx, mut gxy, mut gyy) = (vec![0.0f32; len], vec![0.0f32; len], vec![0.0f32; len]);
    for (p, &d) in plane.iter_mut().zip(buffers.depth()) {
        *p = if d.is_finite() {
            d.min(BACKGROUND_DEPTH)
        } else {
            BACKGROUND_DEPTH
        };
    }
    gradient_accumulate(&plane, n, depth_w, &mut gxx, &mut gxy, &mut gyy);
    for axis in 0..3 {
        for (p, nrm) in plane.iter_mut().zip(buffers.normal()) {
            *p = nrm[axis];
        }
        gradient_accumulate(&plane, n, normal_w, &mut gxx, &mut gxy, &mut gyy);
    }
    let mut magnitude2 = vec![0.0f32; len];
    let mut direction = vec![0u8; len];
    for i in 0..len {
        let (a, b, c) = (gxx[i], gxy[i], gyy[i]);
        // Largest eigenvalue of [[a, b], [b, c]]; its eigenvector lies at half the angle of
        // (a - c, 2b), which bins the direction without trigonometry.
        let (u, v) = (a - c, 2.0 * b);
        let root = (0.25 * u * u + b * b).sqrt();
        magnitude2[i] = 0.5 * (a + c) + root;
        direction[i] = if u.abs() >= v.abs() {
            if u >= 0.0 {
                DIR_X
            } else {
                DIR_Y
            }
        } else if v > 0.0 {
            DIR_DIAG
        } else {
            DIR_ANTI
        };
    }
    Gradient {
        magnitude2,
        direction,
    }
}

/// Adds the weighted structure tensor (`gx^2`, `gx gy`, `gy^2`) of one channel. The gradient
/// of pixel `(x, y)` is taken at its lower-right corner from the 2x2 block it starts (the
/// border replicated): a step between two pixels then responds in exactly one of them, and
/// strokes of features two pixels apart stay apart, where Sobel's 3x3 support would merge
/// them into a wobbly line (renders are exact images: no smoothing is needed).
fn gradient_accumulate(
    plane: &[f32],
    n: usize,
    weight: f32,
    gxx: &mut [f32],
    gxy: &mut [f32],
    gyy: &mut [f32],
) {
    let k = 0.5 * weight;
    for y in 0..n {
        let top = &plane[y * n..][..n];
        let bot = &plane[(y + 1).min(n - 1) * n..][..n];
        let row = y * n;
        let gxx = &mut gxx[row..row + n];
        let gxy = &mut gxy[row..row + n];
        let gyy = &mut gyy[row..row + n];
        for x in 0..n {
            let r = (x + 1).min(n - 1);
            let gx = (top[r] - top[x]) + (bot[r] - bot[x]);
            let gy = (bot[x] - top[x]) + (bot[r] - top[r]);
            let (gx, gy) = (gx * k, gy * k);
            gxx[x] += gx * gx;
            gxy[x] += gx * gy;
            gyy[x] += gy * gy;
        }
    }
}

/// Non-maximum suppression: pixels at or above the weak threshold that are a maximum along
/// their gradient. Exact ties (both sides of a rendered step) go to the pixel on the negative
/// side, so a step yields one pixel, not two.
fn suppress(g: &Gradient, n: usize, low2: f32) -> Vec<bool> {
    let m = &g.magnitude2;
    let mut keep = vec![false; n * n];
    let at = |x: isize, y: isize| -> f32 {
        if x < 0 || y < 0 || x >= n as isize || y >= n as isize {
            0.0
        } else {
            m[y as usize * n + x as usize]
        }
    };
    for y in 0..n {
        for x in 0..n {
            let i = y * n + x;
            let v = m[i];
            if v < low2 {
                continue;
            }
            let (dx, dy): (isize, isize) = match g.direction[i] {
                DIR_X => (1, 0),
                DIR_Y => (0, 1),
                DIR_DIAG => (1, 1),
                _ => (1, -1),
            };
            let (xi, yi) = (x as isize, y as isize);
            let prev = at(xi - dx, yi - dy);
            let next = at(xi + dx, yi + dy);
            keep[i] = v > prev && v >= next;
        }
    }
    keep
}

/// Hysteresis: keeps candidate pixels 8-connected (through candidates) to a strong one.
fn hysteresis(candidates: &[bool], m: &[f32], n: usize, high2: f32) -> Vec<bool> {
    let mut out = vec![false; n * n];
    let mut stack = Vec::new();
    for i in 0..n * n {
        if candidates[i] && m[i] >= high2 && !out[i] {
            out[i] = true;
            stack.push(i);
            while let Some(j) = stack.pop() {
                let (x, y) = (j % n, j / n);
                for ny in y.saturating_sub(1)..=(y + 1).min(n - 1) {
                    for nx in x.saturating_sub(1)..=(x + 1).min(n - 1) {
                        let k = ny * n + nx;
                        if candidates[k] && !out[k] {
                            out[k] = true;
                            stack.push(k);
                        }
                    }
                }
            }
        }
    }
    out
}

/// Zhang-Suen thinning, in place: removes pixels that thicken a stroke beyond one pixel
/// (L-shaped staircase corners, two-pixel-wide runs) without breaking or shortening strokes.
/// NMS output is already nearly thin, so this converges in one or two sweeps.
pub(crate) fn thin(img: &mut [bool], n: usize) {
    let get = |img: &[bool], x: usize, y: usize, dx: isize, dy: isize| -> bool {
        let (xx, yy) = (x as isize + dx, y as isize + dy);
        xx >= 0
            && yy >= 0
            && (xx as usize) < n
            && (yy as usize) < n
            && img[yy as usize * n + xx as usize]
    };
    let mut removal = Vec::new();
    // A stroke pixel is removed in at most one sweep per step; the bound is only a guard.
    for _ in 0..n.max(1) {
        let mut changed = false;
        for step in 0..2 {
            removal.clear();
            for y in 0..n {
                for x in 0..n {
                    if !img[y * n + x] {
                        continue;
                    }
                    // Neighbours p2..p9 clockwise from north.
                    let p = [
                        get(img, x, y, 0, -1),
                        get(img, x, y, 1, -1),
                        get(img, x, y, 1, 0),
                        get(img, x, y, 1, 1),
                        get(img, x, y, 0, 1),
                        get(img, x, y, -1, 1),
                        get(img, x, y, -1, 0),
                        get(img, x, y, -1, -1),
                    ];
                    let b = p.iter().filter(|&&q| q).count();
                    if !(2..=6).contains(&b) {
                        continue;
                    }
                    let a = (0..8).filter(|&k| !p[k] && p[(k + 1) % 8]).count();
                    if a != 1 {
                        continue;
                    }
                    let (n2, e4, s6, w8) = (p[0], p[2], p[4], p[6]);
                    let ok = if step == 0 {
                        // p2 p4 p6 = 0 and p4 p6 p8 = 0
                        !(e4 && s6 && (n2 || w8))
                    } else {
                        // p2 p4 p8 = 0 and p2 p6 p8 = 0
                        !(n2 && w8 && (e4 || s6))
                    };
                    if ok {
                        removal.push(y * n + x);
                    }
                }
            }
            for &i in &removal {
                img[i] = false;
            }
            changed |= !removal.is_empty();
        }
        if !changed {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{shapes, Camera, CpuRenderer, Renderer, View};
    use glam::Vec3;

    #[test]
    fn box_front_view_is_a_square_outline() {
        // A box seen straight on: one outline, no inner strokes, 1 px wide.
        let mut s = (Vec::new(), Vec::new());
        shapes::push_box(&mut s, Vec3::splat(-0.3), Vec3::splat(0.3));
        let b = CpuRenderer.render(&s.0, &s.1, &Camera::FRONT, 128).unwrap();
        let e = edge_map(&b);
        // The front face is a square; its perimeter is about 4 * side pixels.
        let side = (0..128)
            .filter(|&x| b.face_id()[64 * 128 + x].is_some())
            .count();
        let count = e.count();
        assert!(
            count >= 4 * side - 8 && count <= 4 * side + 8,
            "{count} vs side {side}"
        );
        // No stroke in the interior (the triangulation diagonal is not a crease).
        for y in 50..78 {
            for x in 50..78 {
                assert!(!e.get(x, y));
            }
        }
    }

    #[test]
    fn creases_show_from_an_oblique_view() {
        let mut s = (Vec::new(), Vec::new());
        shapes::push_box(&mut s, Vec3::splat(-0.3), Vec3::splat(0.3));
        let cam = Camera::view(View::TopFrontRight);
        let b = CpuRenderer.render(&s.0, &s.1, &cam, 128).unwrap();
        let e = edge_map(&b);
        // Pixels where the visible face changes between horizontal neighbours inside the
        // box (creases, not the silhouette) must be near an edge pixel.
        let ids = b.face_id();
        let mut crease_px = 0;
        let mut hit = 0;
        for y in 1..127i64 {
            for x in 1..127i64 {
                let i = (y * 128 + x) as usize;
                if let (Some(a), Some(c)) = (ids[i], ids[i + 1]) {
                    // Faces 2k and 2k+1 are one side of the box.
                    if a / 2 != c / 2 {
                        crease_px += 1;
                        let near = (-1..=2).any(|dx| (-1..=1).any(|dy| e.get(x + dx, y + dy)));
                        hit += usize::from(near);
                    }
                }
            }
        }
        assert!(crease_px > 20);
        assert!(hit as f64 >= 0.95 * crease_px as f64, "{hit}/{crease_px}");
    }

    #[test]
    fn strokes_are_thin() {
        let (v, f) = shapes::chair();
        for view in View::ALL {
            let b = CpuRenderer
                .render(&v, &f, &Camera::view(view), 128)
                .unwrap();
            let e = edge_map(&b);
            assert!(e.count() > 100);
            // No 2x2 block of stroke pixels anywhere.
            for y in 0..127 {
                for x in 0..127 {
                    let block =
                        e.get(x, y) && e.get(x + 1, y) && e.get(x, y + 1) && e.get(x + 1, y + 1);
                    assert!(!block, "2x2 block at {x},{y} in {view}");
                }
            }
        }
    }

    #[test]
    fn empty_render_has_no_edges() {
        let b = CpuRenderer.render(&[], &[], &Camera::FRONT, 32).unwrap();
        assert!(edge_map(&b).is_empty());
    }

    #[test]
    fn thinning_keeps_lines_connected() {
        let n = 10;
        let mut img = vec![false; n * n];
        // A two-pixel-wide horizontal bar.
        for x in 1..9 {
            img[4 * n + x] = true;
            img[5 * n + x] = true;
        }
        thin(&mut img, n);
        let count = img.iter().filter(|&&p| p).count();
        assert!((6..=9).contains(&count), "{count}");
        // Still one stroke: every column 2..8 has a pixel.
        for x in 2..8 {
            assert!(img[4 * n + x] || img[5 * n + x]);
        }
    }
}

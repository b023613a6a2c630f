//! Vertex features of the deletion model: what the sketch and the mesh's own render say at each
//! vertex's projection.
//!
//! The deletion network labels vertices of `M` for removal, and the evidence for a label is in
//! the sketch *at the vertex*: a vertex of `M_r` sits on or next to edit strokes (`I_r`), a kept
//! vertex next to kept strokes (`I_k`). Attention from tokens to sketch patches has to learn
//! where each vertex lands in the image before it can use that evidence; handing every token
//! the local evidence directly makes it a linear read-out. This module is the definition
//! (engine/MODEL_SPEC.md section 2.3; the PyTorch side is `VERTEX_FEATURE_DIVISORS` and
//! `vertex_feature_values` in training/meshpad_model.py); training shards store its output
//! (`del_features`, data/SHARDS.md) and the deletion service computes the same at inference, so
//! every rule below is part of the model's input contract.
//!
//! Per vertex, with `(px, py)` its projection ([`Camera::project`] on the sketch's side),
//! `depth` its view depth and pixel `(x, y) = (floor(px), floor(py))` (pixel `(i, j)` covers
//! `[i, i + 1) x [j, j + 1)`, the camera's pixel-centre convention), nine values:
//!
//! - **Window counts** (0-5): for every radius `r` of [`VERTEX_FEATURE_RADII`] and channel
//!   (keep, edit), the number of set pixels in the square `[x - r, x + r] x [y - r, y + r]`
//!   intersected with the image, clipped to `2r + 1`. Several radii, because strokes do not
//!   pass exactly through the projected vertex: Canny puts them up to a pixel off the true
//!   outline, and the training augmentation moves them by several more; the clip, because one
//!   stroke straight through the window already covers about `2r + 1` pixels, and more is
//!   clutter rather than extra evidence.
//! - **Stroke distances** (6-7): per channel (keep, edit), the Chebyshev distance in pixels from
//!   pixel `(x, y)` to the nearest set pixel, clipped to [`STROKE_DISTANCE_MAX`] (also the value
//!   for an empty channel or a pixel outside the image). A vertex on a smooth patch has no
//!   stroke in any window, yet whether the nearest stroke ten pixels away was erased or kept is
//!   still evidence; the windows alone cannot tell it.
//! - **Hidden** (8): 1 when the mesh's own render in the same view (the [`RenderBuffers`] of `M`
//!   the strokes come from) shows a surface nearer than the vertex by more than
//!   [`HIDDEN_DEPTH_TOLERANCE`] at every pixel of the 3x3 block around `(x, y)`, else 0
//!   (background counts as not nearer). The strokes at a hidden vertex's projection belong to
//!   whatever is in front of it, so its window counts and distances say nothing about it; this
//!   flag lets the model know when to discount them and lean on the vertex's neighbours in
//!   the sequence instead. The 3x3 block, so that a vertex on a silhouette or a grazing face
//!   (its own pixel showing something nearer within the pixel) stays visible.
//!
//! With the sketch camera's framing every grid vertex projects inside the image and in front of
//! the near plane; a vertex behind the near plane gets zero counts, distances of
//! [`STROKE_DISTANCE_MAX`] and hidden 0, and `&` all zeros, only to keep the definition total.
//! Every value is a `u8`; the model input is `value / divisor` ([`VERTEX_FEATURE_DIVISORS`]),
//! all in `[0, 1]`.

use glam::Vec3;
use meshpad_mesh::dequantize;
use meshpad_mesh::tokenizer::{is_coordinate, COORD_OFFSET, SPLIT};
use meshpad_mesh::QuantizedMesh;

use crate::{Bitmap, Camera, CpuRenderer, RenderBuffers, Renderer, SketchError, StrokeSet};

/// Window radii in pixels, in feature order.
pub const VERTEX_FEATURE_RADII: [u32; 3] = [1, 3, 6];
/// Features per token: (keep, edit) x radii, (keep, edit) distances, hidden.
pub const VERTEX_FEATURES: usize = 9;
/// Largest stroke distance, in pixels: "no stroke this close".
pub const STROKE_DISTANCE_MAX: u8 = 31;
/// How much nearer than a vertex (view depth, unit-cube units; a grid step is 1/128) a surface
/// must be to hide it: about three grid steps, so that the faces around a vertex, rasterised
/// at pixel centres a little off the vertex, never hide it.
pub const HIDDEN_DEPTH_TOLERANCE: f32 = 0.02;
/// Per feature, its largest value and the divisor that maps it to `[0, 1]`.
pub const VERTEX_FEATURE_DIVISORS: [u8; VERTEX_FEATURES] = [
    3,
    3,
    7,
    7,
    13,
    13,
    STROKE_DISTANCE_MAX,
    STROKE_DISTANCE_MAX,
    1,
];

const _: () = assert!(VERTEX_FEATURES == 2 * VERTEX_FEATURE_RADII.len() + 3);

/// For every token of an AMT body (coordinate ids 3..=130 and `&` = 131, no bos/eos/pad), the
/// nine vertex features of the module docs.
///
/// Order per token: `[keep r1, edit r1, keep r3, edit r3, keep r6, edit r6, keep distance,
/// edit distance, hidden]`. The three tokens of a vertex get the same values; `&` gets zeros.
/// The body is parsed as the tokenizer writes it: consecutive coordinate tokens are `x, y, z`
/// of one vertex (bin = id - 3), positioned where the renderers put that grid vertex
/// ([`meshpad_mesh::dequantize`], what `QuantizedMesh::vertex_position` uses), so projections,
/// strokes and `render` line up. `render` is `M`'s render in `camera` at the sketch's size
/// (what the strokes were extracted from, or the same render redone).
///
/// Errors: [`SketchError::InvalidBodyToken`] for an id that is neither a coordinate nor `&`,
/// [`SketchError::TruncatedBodyVertex`] for a vertex cut short by `&` or by the end, and
/// [`SketchError::SizeMismatch`] for a sketch that is not square, whose channels differ in
/// size, or whose render has another size. Cost: `O(pixels + tokens)` (one summed-area table
/// and one distance transform per channel).
pub fn vertex_features(
    strokes: &StrokeSet,
    camera: &Camera,
    tokens: &[u16],
    render: &RenderBuffers,
) -> Result<Vec<[u8; VERTEX_FEATURES]>, SketchError> {
    let (size, height) = strokes.dimensions();
    if height != size {
        return Err(SketchError::SizeMismatch {
            what: "sketch height (the sketch must be square)",
            expected: size as usize,
            actual: height as usize,
        });
    }
    if (strokes.edit.width(), strokes.edit.height()) != (size, size) {
        return Err(SketchError::SizeMismatch {
            what: "edit channel pixels",
            expected: strokes.keep.pixels().len(),
            actual: strokes.edit.pixels().len(),
        });
    }
    if render.size() != size {
        return Err(SketchError::SizeMismatch {
            what: "render size (the render must match the sketch)",
            expected: size as usize,
            actual: render.size() as usize,
        });
    }
    let tables = [
        SummedArea::new(&strokes.keep),
        SummedArea::new(&strokes.edit),
    ];
    let distances = [
        DistanceMap::new(&strokes.keep),
        DistanceMap::new(&strokes.edit),
    ];
    let features = |q: [u8; 3]| -> [u8; VERTEX_FEATURES] {
        let mut out = [0u8; VERTEX_FEATURES];
        let Some((p, depth)) = camera.project(dequantize(q), size) else {
            out[6] = STROKE_DISTANCE_MAX;
            out[7] = STROKE_DISTANCE_MAX;
            return out;
        };
        // Float-to-int casts saturate; the window arithmetic below saturates too.
        let (x, y) = (p.x.floor() as i64, p.y.floor() as i64);
        for (k, &r) in VERTEX_FEATURE_RADII.iter().enumerate() {
            for (c, table) in tables.iter().enumerate() {
                let count = table.window(x, y, i64::from(r)).min(2 * r + 1);
                // Clipped to 2r + 1 <= 13 above.
                out[2 * k + c] = count as u8;
            }
        }
        out[6] = distances[0].at(x, y);
        out[7] = distances[1].at(x, y);
        out[8] = u8::from(hidden(render, x, y, depth));
        out
    };
    let mut out = Vec::with_capacity(tokens.len());
    let mut vertex = [0u8; 3];
    let mut filled = 0usize;
    for (index, &token) in tokens.iter().enumerate() {
        if token == SPLIT {
            if filled != 0 {
                return Err(SketchError::TruncatedBodyVertex {
                    index: index - filled,
                });
            }
            out.push([0; VERTEX_FEATURES]);
        } else if is_coordinate(token) {
            // Coordinate ids are 3..=130, so the bin fits u8.
            vertex[filled] = (token - COORD_OFFSET) as u8;
            filled += 1;
            if filled == 3 {
                let f = features(vertex);
                out.extend([f; 3]);
                filled = 0;
            }
        } else {
            return Err(SketchError::InvalidBodyToken { index, token });
        }
    }
    if filled != 0 {
        return Err(SketchError::TruncatedBodyVertex {
            index: tokens.len() - filled,
        });
    }
    Ok(out)
}

/// [`vertex_features`] with `M`'s render done here: `mesh` rendered by [`CpuRenderer`] (the
/// deterministic reference renderer the corpus uses) in `camera` at the sketch's size. What
/// callers holding a mesh and its tokens (`tokenize(mesh)`) but no render use.
///
/// ```
/// use meshpad_mesh::{tokenizer::tokenize, Mesh, QuantizedMesh};
/// use meshpad_sketch::{mesh_vertex_features, shapes, Bitmap, Camera, StrokeSet, View};
///
/// let (vertices, faces) = shapes::chair();
/// let mesh = QuantizedMesh::from_mesh(&Mesh::new(vertices, faces)?);
/// let tokens = tokenize(&mesh).tokens;
/// let strokes = StrokeSet::keep_only(Bitmap::new(128, 128));
/// let f = mesh_vertex_features(&strokes, &Camera::view(View::TopFront), &mesh, &tokens)?;
/// assert_eq!(f.len(), tokens.len());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn mesh_vertex_features(
    strokes: &StrokeSet,
    camera: &Camera,
    mesh: &QuantizedMesh,
    tokens: &[u16],
) -> Result<Vec<[u8; VERTEX_FEATURES]>, SketchError> {
    let positions: Vec<Vec3> = (0..mesh.vertices().len() as u32)
        .map(|i| mesh.vertex_position(i))
        .collect();
    let (size, _) = strokes.dimensions();
    let render = CpuRenderer.render(&positions, mesh.faces(), camera, size)?;
    vertex_features(strokes, camera, tokens, &render)
}

/// Whether every pixel of the 3x3 block around `(x, y)` inside the image shows a surface nearer
/// than `depth - HIDDEN_DEPTH_TOLERANCE` (a block entirely outside the image hides nothing).
fn hidden(render: &RenderBuffers, x: i64, y: i64, depth: f32) -> bool {
    let size = i64::from(render.size());
    let buffer = render.depth();
    let mut any = false;
    for py in y.saturating_sub(1)..=y.saturating_add(1) {
        for px in x.saturating_sub(1)..=x.saturating_add(1) {
            if !(0..size).contains(&px) || !(0..size).contains(&py) {
                continue;
            }
            // In range by the check above; background is +inf, never nearer.
            let d = buffer[(py * size + px) as usize];
            if d + HIDDEN_DEPTH_TOLERANCE >= depth {
                return false;
            }
            any = true;
        }
    }
    any
}

/// Chebyshev distance to the nearest set pixel, clipped to [`STROKE_DISTANCE_MAX`]: the exact
/// two-pass chessboard transform (each pass propagates from the four neighbours already
/// visited).
struct DistanceMap {
    size: i64,
    dist: Vec<u8>,
}

impl DistanceMap {
    fn new(bitmap: &Bitmap) -> DistanceMap {
        let (w, h) = (bitmap.width() as usize, bitmap.height() as usize);
        let mut dist: Vec<u8> = bitmap
            .pixels()
            .iter()
            .map(|&p| if p { 0 } else { STROKE_DISTANCE_MAX })
            .collect();
        let relax = |dist: &mut Vec<u8>, i: usize, j: usize| {
            let v = dist[j].saturating_add(1).min(STROKE_DISTANCE_MAX);
            if v < dist[i] {
                dist[i] = v;
            }
        };
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if x > 0 {
                    relax(&mut dist, i, i - 1);
                }
                if y > 0 {
                    relax(&mut dist, i, i - w);
                    if x > 0 {
                        relax(&mut dist, i, i - w - 1);
                    }
                    if x + 1 < w {
                        relax(&mut dist, i, i - w + 1);
                    }
                }
            }
        }
        for y in (0..h).rev() {
            for x in (0..w).rev() {
                let i = y * w + x;
                if x + 1 < w {
                    relax(&mut dist, i, i + 1);
                }
                if y + 1 < h {
                    relax(&mut dist, i, i + w);
                    if x + 1 < w {
                        relax(&mut dist, i, i + w + 1);
                    }
                    if x > 0 {
                        relax(&mut dist, i, i + w - 1);
                    }
                }
            }
        }
        // The callers only build square maps (checked in `vertex_features`).
        DistanceMap {
            size: w as i64,
            dist,
        }
    }

    /// The clipped distance at pixel `(x, y)`; [`STROKE_DISTANCE_MAX`] outside the image.
    fn at(&self, x: i64, y: i64) -> u8 {
        if (0..self.size).contains(&x) && (0..self.size).contains(&y) {
            self.dist[(y * self.size + x) as usize]
        } else {
            STROKE_DISTANCE_MAX
        }
    }
}

/// 2-D prefix sums of a bitmap: any window's count in four lookups.
struct SummedArea {
    width: i64,
    height: i64,
    /// `(width + 1) * (height + 1)`: entry `(x, y)` counts the set pixels in `[0, x) x [0, y)`.
    sums: Vec<u32>,
}

impl SummedArea {
    fn new(bitmap: &Bitmap) -> SummedArea {
        let (w, h) = (bitmap.width() as usize, bitmap.height() as usize);
        let mut sums = vec![0u32; (w + 1) * (h + 1)];
        for (y, row) in bitmap.pixels().chunks_exact(w.max(1)).take(h).enumerate() {
            let mut run = 0u32;
            for (x, &p) in row.iter().enumerate() {
                run += u32::from(p);
                sums[(y + 1) * (w + 1) + x + 1] = sums[y * (w + 1) + x + 1] + run;
            }
        }
        SummedArea {
            width: w as i64,
            height: h as i64,
            sums,
        }
    }

    /// Set pixels in `[x - r, x + r] x [y - r, y + r]`, the parts outside the image counting 0.
    fn window(&self, x: i64, y: i64, r: i64) -> u32 {
        let x0 = x.saturating_sub(r).clamp(0, self.width);
        let x1 = x.saturating_add(r + 1).clamp(0, self.width);
        let y0 = y.saturating_sub(r).clamp(0, self.height);
        let y1 = y.saturating_add(r + 1).clamp(0, self.height);
        if x0 >= x1 || y0 >= y1 {
            return 0;
        }
        // All four corners are in [0, width] x [0, height] after the clamps.
        let at = |x: i64, y: i64| self.sums[(y * (self.width + 1) + x) as usize];
        at(x1, y1) + at(x0, y0) - at(x0, y1) - at(x1, y0)
    }
}

#[cfg(test)]
mod tests {
    use meshpad_mesh::tokenizer::{tokenize, BOS, EOS};
    use meshpad_mesh::Mesh;

    use super::*;
    use crate::{edge_map, shapes, split_strokes, View};

    /// Token id of grid bin `b`.
    fn c(b: u16) -> u16 {
        COORD_OFFSET + b
    }

    /// The grid vertex at the origin: `dequantize([64; 3]) = (0, 0, 0)`, which the front camera
    /// projects exactly onto the image centre.
    const CENTRE: [u16; 3] = [64 + 3; 3];

    /// A render with nothing in view: no vertex is hidden.
    fn blank(size: u32) -> RenderBuffers {
        let n = (size * size) as usize;
        RenderBuffers::new(
            size,
            vec![f32::INFINITY; n],
            vec![Vec3::ZERO; n],
            vec![None; n],
        )
        .unwrap()
    }

    #[test]
    fn distances_match_brute_force_and_clip() {
        let size = 48u32;
        // A deterministic scatter of pixels, sparse enough for distances past the clip.
        let mut pixels = Vec::new();
        let mut state = 12345u64;
        for _ in 0..6 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            pixels.push(((state >> 33) as i64 % 20, (state >> 13) as i64 % 48));
        }
        let b = bitmap(size, &pixels);
        let map = DistanceMap::new(&b);
        for y in 0..size as i64 {
            for x in 0..size as i64 {
                let brute = pixels
                    .iter()
                    .map(|&(px, py)| (px - x).abs().max((py - y).abs()))
                    .min()
                    .unwrap()
                    .min(i64::from(STROKE_DISTANCE_MAX));
                assert_eq!(i64::from(map.at(x, y)), brute, "pixel ({x}, {y})");
            }
        }
        assert_eq!(map.at(-1, 3), STROKE_DISTANCE_MAX);
        assert_eq!(map.at(3, size as i64), STROKE_DISTANCE_MAX);
        let empty = DistanceMap::new(&Bitmap::new(8, 8));
        assert_eq!(empty.at(4, 4), STROKE_DISTANCE_MAX);
    }

    #[test]
    fn hidden_needs_a_nearer_surface_around_the_whole_block() {
        let size = 8u32;
        let n = (size * size) as usize;
        let mut depth = vec![1.0f32; n];
        let r =
            RenderBuffers::new(size, depth.clone(), vec![Vec3::Z; n], vec![Some(0); n]).unwrap();
        assert!(hidden(&r, 4, 4, 1.5));
        assert!(!hidden(&r, 4, 4, 1.0 + HIDDEN_DEPTH_TOLERANCE / 2.0));
        // One pixel of the block further away (the vertex's own face at a grazing angle).
        depth[5 * 8 + 5] = 1.49;
        let r = RenderBuffers::new(size, depth, vec![Vec3::Z; n], vec![Some(0); n]).unwrap();
        assert!(!hidden(&r, 4, 4, 1.5));
        assert!(hidden(&r, 1, 1, 1.5));
        // Background and pixels outside the image hide nothing.
        assert!(!hidden(&blank(size), 4, 4, 1.5));
        assert!(!hidden(&r, 20, 20, 1.5));
    }

    fn bitmap(size: u32, pixels: &[(i64, i64)]) -> Bitmap {
        let mut b = Bitmap::new(size, size);
        for &(x, y) in pixels {
            b.set(x, y, true);
        }
        b
    }

    #[test]
    fn hand_computed_counts_and_clipping() {
        // 16 px: the centre vertex lands on pixel (8, 8).
        let keep = bitmap(
            16,
            &[
                (8, 8),  // r1, r3, r6
                (9, 7),  // r1, r3, r6
                (6, 10), // Chebyshev 2: r3, r6
                (14, 8), // 6: r6 only
                (8, 15), // 7: none
                (1, 1),  // 7: none
            ],
        );
        // A filled 5x5 block around the centre: 9, 25, 25 pixels, clipped to 3, 7, 13.
        let block: Vec<(i64, i64)> = (6..=10)
            .flat_map(|y| (6..=10).map(move |x| (x, y)))
            .collect();
        let edit = bitmap(16, &block);
        let strokes = StrokeSet { keep, edit };
        let f = vertex_features(&strokes, &Camera::FRONT, &CENTRE, &blank(16)).unwrap();
        // Both channels have a pixel on (8, 8): distances 0; nothing rendered: not hidden.
        assert_eq!(f, vec![[2, 3, 3, 7, 4, 13, 0, 0, 0]; 3]);
        // The whole image set: every window is full and clipped.
        let full = StrokeSet::keep_only(bitmap(
            16,
            &(0..16)
                .flat_map(|y| (0..16).map(move |x| (x, y)))
                .collect::<Vec<_>>(),
        ));
        let f = vertex_features(&full, &Camera::FRONT, &CENTRE, &blank(16)).unwrap();
        assert_eq!(f[0], [3, 0, 7, 0, 13, 0, 0, STROKE_DISTANCE_MAX, 0]);
    }

    #[test]
    fn windows_are_cut_at_the_image_border() {
        let all = bitmap(
            10,
            &(0..10)
                .flat_map(|y| (0..10).map(move |x| (x, y)))
                .collect::<Vec<_>>(),
        );
        let t = SummedArea::new(&all);
        assert_eq!(t.window(5, 5, 1), 9);
        assert_eq!(t.window(0, 0, 1), 4);
        assert_eq!(t.window(-1, -1, 1), 1);
        assert_eq!(t.window(-2, 5, 1), 0);
        assert_eq!(t.window(9, 12, 3), 4); // columns 6..=9 of row 9
        assert_eq!(t.window(10, 10, 1), 1);
        assert_eq!(t.window(11, 3, 1), 0);
        assert_eq!(t.window(5, 5, 6), 100);
        assert_eq!(t.window(i64::MAX, i64::MIN, 6), 0);
        assert_eq!(SummedArea::new(&Bitmap::new(0, 0)).window(0, 0, 3), 0);
    }

    #[test]
    fn split_tokens_are_zero_and_vertices_share_their_counts() {
        let size = 32;
        let full = StrokeSet::keep_only(bitmap(
            size,
            &(0..size as i64)
                .flat_map(|y| (0..size as i64).map(move |x| (x, y)))
                .collect::<Vec<_>>(),
        ));
        let mut tokens = vec![
            c(10),
            c(20),
            c(30),
            c(64),
            c(64),
            c(64),
            c(90),
            c(40),
            c(70),
        ];
        tokens.push(SPLIT);
        tokens.extend([c(1), c(2), c(3), c(4), c(5), c(6), c(7), c(8), c(9)]);
        let f =
            vertex_features(&full, &Camera::view(View::TopFront), &tokens, &blank(size)).unwrap();
        assert_eq!(f.len(), tokens.len());
        assert_eq!(f[9], [0; VERTEX_FEATURES]);
        for (i, v) in f.iter().enumerate().filter(|&(i, _)| i != 9) {
            assert_eq!(
                *v,
                [3, 0, 7, 0, 13, 0, 0, STROKE_DISTANCE_MAX, 0],
                "token {i}"
            );
        }
        assert!(vertex_features(&full, &Camera::FRONT, &[], &blank(size))
            .unwrap()
            .is_empty());
    }

    #[test]
    fn malformed_bodies_are_typed_errors() {
        let s = StrokeSet::keep_only(Bitmap::new(8, 8));
        let cam = Camera::FRONT;
        let bad = |tokens: &[u16]| vertex_features(&s, &cam, tokens, &blank(8)).unwrap_err();
        assert!(matches!(
            bad(&[BOS, c(1), c(2), c(3)]),
            SketchError::InvalidBodyToken { index: 0, token: 0 }
        ));
        assert!(matches!(
            bad(&[c(1), c(2), c(3), EOS]),
            SketchError::InvalidBodyToken { index: 3, token: 1 }
        ));
        assert!(matches!(
            bad(&[c(1), c(2), c(3), 2]),
            SketchError::InvalidBodyToken { index: 3, token: 2 }
        ));
        assert!(matches!(
            bad(&[c(1), c(2), c(3), 132]),
            SketchError::InvalidBodyToken {
                index: 3,
                token: 132
            }
        ));
        assert!(matches!(
            bad(&[c(1), c(2), c(3), c(4), c(5)]),
            SketchError::TruncatedBodyVertex { index: 3 }
        ));
        assert!(matches!(
            bad(&[c(1), c(2), SPLIT, c(1), c(2), c(3)]),
            SketchError::TruncatedBodyVertex { index: 0 }
        ));
        let wide = StrokeSet::keep_only(Bitmap::new(8, 4));
        assert!(matches!(
            vertex_features(&wide, &cam, &CENTRE, &blank(8)),
            Err(SketchError::SizeMismatch { .. })
        ));
        let mixed = StrokeSet {
            keep: Bitmap::new(8, 8),
            edit: Bitmap::new(4, 4),
        };
        assert!(matches!(
            vertex_features(&mixed, &cam, &CENTRE, &blank(8)),
            Err(SketchError::SizeMismatch { .. })
        ));
        assert!(matches!(
            vertex_features(&s, &cam, &CENTRE, &blank(16)),
            Err(SketchError::SizeMismatch { .. })
        ));
    }

    /// A box normalised and quantized like the corpus, its sketch from the crate's own render,
    /// edge map and stroke split with nothing edited.
    fn box_sketch(camera: &Camera) -> (Vec<u16>, StrokeSet, RenderBuffers) {
        let mut shape = (Vec::new(), Vec::new());
        shapes::push_box(&mut shape, Vec3::splat(-0.4), Vec3::new(0.4, 0.3, 0.35));
        let q = QuantizedMesh::from_mesh(&Mesh::new(shape.0, shape.1).unwrap());
        let positions: Vec<Vec3> = (0..q.vertices().len() as u32)
            .map(|i| q.vertex_position(i))
            .collect();
        let buffers = CpuRenderer
            .render(&positions, q.faces(), camera, 128)
            .unwrap();
        let strokes = split_strokes(&edge_map(&buffers), &buffers, &[]);
        (tokenize(&q).tokens, strokes, buffers)
    }

    #[test]
    fn box_corners_sit_on_their_strokes() {
        for view in View::ALL {
            let camera = Camera::view(view);
            let (tokens, strokes, render) = box_sketch(&camera);
            assert!(!strokes.keep.is_empty() && strokes.edit.is_empty());
            let f = vertex_features(&strokes, &camera, &tokens, &render).unwrap();
            assert_eq!(f.len(), tokens.len());
            // Per vertex: the three tokens agree, and nothing is counted in the empty channel.
            // A corner of the box is visible when one of its three faces looks at the camera:
            // on some axis it is the box's far side toward the eye.
            let eye = camera.eye();
            let mut corners = std::collections::HashMap::new();
            let mut i = 0;
            while i < tokens.len() {
                if tokens[i] == SPLIT {
                    assert_eq!(f[i], [0; VERTEX_FEATURES]);
                    i += 1;
                    continue;
                }
                assert!(f[i] == f[i + 1] && f[i] == f[i + 2]);
                assert!(f[i][1] == 0 && f[i][3] == 0 && f[i][5] == 0);
                assert_eq!(f[i][7], STROKE_DISTANCE_MAX);
                let q = [0, 1, 2].map(|k| (tokens[i + k] - COORD_OFFSET) as u8);
                corners.insert(q, (f[i][0] > 0 || f[i][2] > 0, f[i][8]));
                i += 3;
            }
            assert_eq!(corners.len(), 8);
            let faces_camera = |q: [u8; 3]| {
                let p = dequantize(q);
                (0..3).any(|k| p[k] * (eye[k] - p[k]) > 0.0)
            };
            let visible: Vec<bool> = corners
                .iter()
                .filter(|(&q, _)| faces_camera(q))
                .map(|(_, &(on, _))| on)
                .collect();
            // The corner whose three faces all look away is behind the box; every other one
            // is on a face the render shows.
            for (&q, &(_, hidden)) in &corners {
                assert_eq!(hidden, u8::from(!faces_camera(q)), "{view}: corner {q:?}");
            }
            let on_strokes = visible.iter().filter(|&&on| on).count();
            assert!(
                visible.len() >= 6,
                "{view}: {} visible corners",
                visible.len()
            );
            assert!(
                on_strokes + 1 >= visible.len(),
                "{view}: {on_strokes} of {} visible corners on strokes",
                visible.len()
            );
            // Swapping the channels swaps the features.
            let swapped = StrokeSet {
                keep: strokes.edit.clone(),
                edit: strokes.keep.clone(),
            };
            let g = vertex_features(&swapped, &camera, &tokens, &render).unwrap();
            for (a, b) in f.iter().zip(&g) {
                assert_eq!([a[1], a[0], a[3], a[2], a[5], a[4], a[7], a[6], a[8]], *b);
            }
        }
    }
}

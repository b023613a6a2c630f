//! Vertex features of the deletion model: stroke-pixel counts around each vertex's projection.
//!
//! The deletion network labels vertices of `M` for removal, and the evidence for a label is in
//! the sketch *at the vertex*: a vertex of `M_r` sits on or next to edit strokes (`I_r`), a kept
//! vertex next to kept strokes (`I_k`). Attention from tokens to sketch patches has to learn
//! where each vertex lands in the image before it can use that evidence; handing every token
//! the local stroke counts directly makes it a linear read-out. This module is the definition
//! (engine/MODEL_SPEC.md section 2.3; the PyTorch side is `VERTEX_FEATURE_RADII` and
//! `vertex_feature_values` in training/meshpad_model.py); training shards store its output
//! (`del_features`, data/SHARDS.md) and the deletion service computes the same at inference, so
//! every rule below is part of the model's input contract.
//!
//! Per vertex, with `(px, py)` its projection ([`Camera::project`] on the sketch's side) and
//! pixel `(floor(px), floor(py))` (pixel `(i, j)` covers `[i, i + 1) x [j, j + 1)`, the camera's
//! pixel-centre convention): for every radius `r` of [`VERTEX_FEATURE_RADII`] and channel (keep,
//! edit), the number of set pixels in the square `[x - r, x + r] x [y - r, y + r]` intersected
//! with the image, clipped to `2r + 1`. Several radii, because strokes do not pass exactly
//! through the projected vertex: Canny puts them up to a pixel off the true outline, and the
//! training augmentation (affine, elastic, jitter) moves them by several more; the clip, because
//! one stroke straight through the window already covers about `2r + 1` pixels, and more than
//! that is clutter rather than extra evidence (it also keeps counts in `u8` and the normalised
//! feature `count / (2r + 1)` in `[0, 1]`).
//!
//! With the sketch camera's framing every grid vertex projects inside the image and in front of
//! the near plane; the cut at the border and the zeros behind the near plane only keep the
//! definition total.

use meshpad_mesh::dequantize;
use meshpad_mesh::tokenizer::{is_coordinate, COORD_OFFSET, SPLIT};

use crate::{Bitmap, Camera, SketchError, StrokeSet};

/// Window radii in pixels, in feature order.
pub const VERTEX_FEATURE_RADII: [u32; 3] = [1, 3, 6];
/// Features per token: (keep, edit) x radii.
pub const VERTEX_FEATURES: usize = 6;

const _: () = assert!(VERTEX_FEATURES == 2 * VERTEX_FEATURE_RADII.len());

/// For every token of an AMT body (coordinate ids 3..=130 and `&` = 131, no bos/eos/pad), the
/// clipped stroke-pixel counts around its vertex's projection.
///
/// Order per token: `[keep r1, edit r1, keep r3, edit r3, keep r6, edit r6]`. The three tokens
/// of a vertex get the same counts; `&` and vertices behind the near plane get zeros. The body
/// is parsed as the tokenizer writes it: consecutive coordinate tokens are `x, y, z` of one
/// vertex (bin = id - 3), positioned where the renderers put that grid vertex
/// ([`meshpad_mesh::dequantize`], what `QuantizedMesh::vertex_position` uses), so projections
/// and strokes line up.
///
/// Errors: [`SketchError::InvalidBodyToken`] for an id that is neither a coordinate nor `&`,
/// [`SketchError::TruncatedBodyVertex`] for a vertex cut short by `&` or by the end, and
/// [`SketchError::SizeMismatch`] for a sketch that is not square or whose channels differ in
/// size. Cost: `O(pixels + tokens)` (one summed-area table per channel).
pub fn vertex_window_counts(
    strokes: &StrokeSet,
    camera: &Camera,
    tokens: &[u16],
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
    let tables = [
        SummedArea::new(&strokes.keep),
        SummedArea::new(&strokes.edit),
    ];
    let features = |q: [u8; 3]| -> [u8; VERTEX_FEATURES] {
        let mut out = [0u8; VERTEX_FEATURES];
        let Some((p, _)) = camera.project(dequantize(q), size) else {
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
    use glam::Vec3;
    use meshpad_mesh::tokenizer::{tokenize, BOS, EOS};
    use meshpad_mesh::{Mesh, QuantizedMesh};

    use super::*;
    use crate::{edge_map, shapes, split_strokes, CpuRenderer, Renderer, View};

    /// Token id of grid bin `b`.
    fn c(b: u16) -> u16 {
        COORD_OFFSET + b
    }

    /// The grid vertex at the origin: `dequantize([64; 3]) = (0, 0, 0)`, which the front camera
    /// projects exactly onto the image centre.
    const CENTRE: [u16; 3] = [64 + 3; 3];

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
        let f = vertex_window_counts(&strokes, &Camera::FRONT, &CENTRE).unwrap();
        assert_eq!(f, vec![[2, 3, 3, 7, 4, 13]; 3]);
        // The whole image set: every window is full and clipped.
        let full = StrokeSet::keep_only(bitmap(
            16,
            &(0..16)
                .flat_map(|y| (0..16).map(move |x| (x, y)))
                .collect::<Vec<_>>(),
        ));
        let f = vertex_window_counts(&full, &Camera::FRONT, &CENTRE).unwrap();
        assert_eq!(f[0], [3, 0, 7, 0, 13, 0]);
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
        let f = vertex_window_counts(&full, &Camera::view(View::TopFront), &tokens).unwrap();
        assert_eq!(f.len(), tokens.len());
        assert_eq!(f[9], [0; VERTEX_FEATURES]);
        for (i, v) in f.iter().enumerate().filter(|&(i, _)| i != 9) {
            assert_eq!(*v, [3, 0, 7, 0, 13, 0], "token {i}");
        }
        assert!(vertex_window_counts(&full, &Camera::FRONT, &[])
            .unwrap()
            .is_empty());
    }

    #[test]
    fn malformed_bodies_are_typed_errors() {
        let s = StrokeSet::keep_only(Bitmap::new(8, 8));
        let cam = Camera::FRONT;
        let bad = |tokens: &[u16]| vertex_window_counts(&s, &cam, tokens).unwrap_err();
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
            vertex_window_counts(&wide, &cam, &CENTRE),
            Err(SketchError::SizeMismatch { .. })
        ));
        let mixed = StrokeSet {
            keep: Bitmap::new(8, 8),
            edit: Bitmap::new(4, 4),
        };
        assert!(matches!(
            vertex_window_counts(&mixed, &cam, &CENTRE),
            Err(SketchError::SizeMismatch { .. })
        ));
    }

    /// A box normalised and quantized like the corpus, its sketch from the crate's own render,
    /// edge map and stroke split with nothing edited.
    fn box_sketch(camera: &Camera) -> (Vec<u16>, StrokeSet) {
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
        (tokenize(&q).tokens, strokes)
    }

    #[test]
    fn box_corners_sit_on_their_strokes() {
        for view in View::ALL {
            let camera = Camera::view(view);
            let (tokens, strokes) = box_sketch(&camera);
            assert!(!strokes.keep.is_empty() && strokes.edit.is_empty());
            let f = vertex_window_counts(&strokes, &camera, &tokens).unwrap();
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
                let q = [0, 1, 2].map(|k| (tokens[i + k] - COORD_OFFSET) as u8);
                corners.insert(q, f[i][0] > 0 || f[i][2] > 0);
                i += 3;
            }
            assert_eq!(corners.len(), 8);
            let visible: Vec<bool> = corners
                .iter()
                .filter(|(&q, _)| {
                    let p = dequantize(q);
                    (0..3).any(|k| p[k] * (eye[k] - p[k]) > 0.0)
                })
                .map(|(_, &on)| on)
                .collect();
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
            let g = vertex_window_counts(&swapped, &camera, &tokens).unwrap();
            for (a, b) in f.iter().zip(&g) {
                assert_eq!([a[1], a[0], a[3], a[2], a[5], a[4]], *b);
            }
        }
    }
}

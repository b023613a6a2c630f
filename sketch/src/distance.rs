//! 2D sketch Chamfer distance: how far two stroke bitmaps lie from each other.
//!
//! Reranking generated candidates against the input sketch and the evaluation's sketch
//! metrics both use it, so it lives with the bitmaps it measures.

use image::{GrayImage, Luma};

use crate::Bitmap;

/// The 2D Chamfer distance when exactly one of the two sketches is empty: the image diagonal
/// (sqrt 2 in image-size units, x1e-3), the farthest any two pixels can be.
pub const EMPTY_SKETCH_CD_1E3: f64 = std::f64::consts::SQRT_2 * 1000.0;

/// Euclidean distance from every pixel to the nearest stroke pixel of a bitmap.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceField {
    width: u32,
    dist: Vec<f32>,
}

impl DistanceField {
    /// The field of `bitmap`; `None` when it has no stroke pixel (every distance infinite).
    pub fn new(bitmap: &Bitmap) -> Option<DistanceField> {
        if bitmap.is_empty() {
            return None;
        }
        let (w, h) = (bitmap.width(), bitmap.height());
        let img = GrayImage::from_fn(w, h, |x, y| {
            Luma([if bitmap.get(i64::from(x), i64::from(y)) {
                255
            } else {
                0
            }])
        });
        let sq = imageproc::distance_transform::euclidean_squared_distance_transform(&img);
        Some(DistanceField {
            width: w,
            dist: sq.pixels().map(|p| p.0[0].sqrt() as f32).collect(),
        })
    }

    /// Distance at pixel `(x, y)`; infinite outside the image.
    pub fn at(&self, x: u16, y: u16) -> f32 {
        let i = usize::from(y) * self.width as usize + usize::from(x);
        self.dist.get(i).copied().unwrap_or(f32::INFINITY)
    }
}

/// A sketch prepared for 2D Chamfer comparisons: its stroke pixels and, on demand, its
/// distance field.
///
/// The distance between sketches `A` and `B` (both `S x S`) is
/// `1000 * (mean_{a in A} d(a, B) + mean_{b in B} d(b, A)) / 2 / S`: the symmetric mean
/// nearest-stroke-pixel distance, in units of the image side, x1e-3 (so 1.0 = one pixel at
/// S = 1000, 7.8 = one pixel at S = 128). Two empty sketches are at 0, an empty and a
/// non-empty one at [`EMPTY_SKETCH_CD_1E3`].
#[derive(Debug, Clone, PartialEq)]
pub struct SketchDistance {
    size: u32,
    pixels: Vec<[u16; 2]>,
    field: Option<DistanceField>,
}

impl SketchDistance {
    /// Stroke pixels and distance field of `bitmap`.
    pub fn new(bitmap: &Bitmap) -> SketchDistance {
        let mut s = SketchDistance::pixels_only(bitmap);
        s.field = DistanceField::new(bitmap);
        s
    }

    /// Stroke pixels only; [`Self::one_sided_1e3`] towards it is unavailable until
    /// [`Self::with_field`]. Lets large collections keep only the small part in memory.
    pub fn pixels_only(bitmap: &Bitmap) -> SketchDistance {
        let w = bitmap.width() as usize;
        let pixels = bitmap
            .pixels()
            .iter()
            .enumerate()
            .filter(|(_, &p)| p)
            // Sizes are capped at MAX_SIZE (4096) by the sketch crate, so both fit in u16.
            .map(|(i, _)| [(i % w) as u16, (i / w) as u16])
            .collect();
        SketchDistance {
            size: bitmap.width().max(bitmap.height()).max(1),
            pixels,
            field: None,
        }
    }

    /// Adds the distance field (rebuilt from the pixels).
    pub fn with_field(mut self) -> SketchDistance {
        if self.field.is_none() && !self.pixels.is_empty() {
            let mut b = Bitmap::new(self.size, self.size);
            for &[x, y] in &self.pixels {
                b.set(i64::from(x), i64::from(y), true);
            }
            self.field = DistanceField::new(&b);
        }
        self
    }

    /// Number of stroke pixels.
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// True without stroke pixels.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// `1000 * mean_{p in self} d(p, other) / S`: how far this sketch's strokes lie from the
    /// other's. `None` when `other` has no field yet (see [`Self::pixels_only`]) or either
    /// side is empty.
    pub fn one_sided_1e3(&self, other: &SketchDistance) -> Option<f64> {
        let field = other.field.as_ref()?;
        if self.pixels.is_empty() {
            return None;
        }
        let sum: f64 = self
            .pixels
            .iter()
            .map(|&[x, y]| f64::from(field.at(x, y)))
            .sum();
        Some(1000.0 * sum / self.pixels.len() as f64 / f64::from(self.size))
    }

    /// The symmetric 2D Chamfer distance x1e-3 (see the type docs). Both need their fields;
    /// a missing one is computed on the fly.
    pub fn chamfer_1e3(&self, other: &SketchDistance) -> f64 {
        match (self.is_empty(), other.is_empty()) {
            (true, true) => return 0.0,
            (true, false) | (false, true) => return EMPTY_SKETCH_CD_1E3,
            _ => {}
        }
        let ab = match self.one_sided_1e3(other) {
            Some(d) => d,
            None => self
                .one_sided_1e3(&other.clone().with_field())
                .unwrap_or(EMPTY_SKETCH_CD_1E3),
        };
        let ba = match other.one_sided_1e3(self) {
            Some(d) => d,
            None => other
                .one_sided_1e3(&self.clone().with_field())
                .unwrap_or(EMPTY_SKETCH_CD_1E3),
        };
        0.5 * (ab + ba)
    }
}

/// 2D Chamfer distance x1e-3 between two bitmaps (see [`SketchDistance`]).
pub fn sketch_chamfer_1e3(a: &Bitmap, b: &Bitmap) -> f64 {
    SketchDistance::new(a).chamfer_1e3(&SketchDistance::new(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bitmap(size: u32, pts: &[(i64, i64)]) -> Bitmap {
        let mut b = Bitmap::new(size, size);
        for &(x, y) in pts {
            b.set(x, y, true);
        }
        b
    }

    #[test]
    fn sketch_chamfer_of_hand_made_bitmaps() {
        let a = bitmap(100, &[(10, 10)]);
        let b = bitmap(100, &[(13, 14)]);
        // One pixel each, 5 px apart: 5 / 100 * 1000.
        assert!((sketch_chamfer_1e3(&a, &b) - 50.0).abs() < 1e-9);
        assert_eq!(sketch_chamfer_1e3(&a, &a), 0.0);
        // A -> B: (10,10) is 1 from (10,11); B -> A: (13,14) is 5, (10,11) is 1.
        let b2 = bitmap(100, &[(13, 14), (10, 11)]);
        let d = sketch_chamfer_1e3(&a, &b2);
        assert!((d - 1000.0 * 0.5 * (1.0 + 3.0) / 100.0).abs() < 1e-9, "{d}");
        let empty = Bitmap::new(100, 100);
        assert_eq!(sketch_chamfer_1e3(&empty, &empty), 0.0);
        assert_eq!(sketch_chamfer_1e3(&a, &empty), EMPTY_SKETCH_CD_1E3);
        // A lazily built field gives the same answer.
        let lazy = SketchDistance::pixels_only(&b2);
        assert!((SketchDistance::new(&a).chamfer_1e3(&lazy) - d).abs() < 1e-9);
        assert!(SketchDistance::new(&a).one_sided_1e3(&lazy).is_none());
    }
}

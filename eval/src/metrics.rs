//! Metric functions of the evaluation: 2D sketch Chamfer, 3D Chamfer in a shared frame,
//! precision/recall/F1, kept-face preservation, and a mean accumulator.
//!
//! The unit-cube-normalised 3D Chamfer distance itself is the mesh crate's
//! [`meshpad_mesh::metrics::chamfer_1e3`]; this module adds what the evaluation needs beyond it.

use std::collections::HashSet;

use image::{GrayImage, Luma};
use meshpad_mesh::{Mesh, QuantizedMesh};
use meshpad_sketch::Bitmap;
use serde::Serialize;

/// Points sampled per surface for every 3D Chamfer distance of the evaluation.
pub const CD_SAMPLES: usize = 2048;
/// Seed of the surface sampling, fixed so every run measures the same points.
pub const CD_SEED: u64 = 0;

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

/// Counts of a binary classification, pooled over samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Confusion {
    /// Predicted and true.
    pub tp: u64,
    /// Predicted, not true.
    pub fp: u64,
    /// True, not predicted.
    pub fn_: u64,
    /// Neither.
    pub tn: u64,
}

impl Confusion {
    /// Counts `predicted` against `truth`, element by element (the shorter length wins).
    pub fn from_labels(predicted: &[bool], truth: &[bool]) -> Confusion {
        let mut c = Confusion::default();
        for (&p, &t) in predicted.iter().zip(truth) {
            c.add(p, t);
        }
        c
    }

    /// Counts one prediction.
    pub fn add(&mut self, predicted: bool, truth: bool) {
        match (predicted, truth) {
            (true, true) => self.tp += 1,
            (true, false) => self.fp += 1,
            (false, true) => self.fn_ += 1,
            (false, false) => self.tn += 1,
        }
    }

    /// Adds another sample's counts (micro-averaging).
    pub fn merge(&mut self, other: &Confusion) {
        self.tp += other.tp;
        self.fp += other.fp;
        self.fn_ += other.fn_;
        self.tn += other.tn;
    }

    /// `tp / (tp + fp)`; with nothing predicted, 1 when nothing was to be found and 0
    /// otherwise.
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp, self.fn_ == 0)
    }

    /// `tp / (tp + fn)`; with nothing to find, 1 when nothing was predicted and 0 otherwise.
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_, self.fp == 0)
    }

    /// Harmonic mean of precision and recall (0 when both are 0).
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }
}

fn ratio(num: u64, den: u64, perfect_if_empty: bool) -> f64 {
    if den == 0 {
        if perfect_if_empty {
            1.0
        } else {
            0.0
        }
    } else {
        num as f64 / den as f64
    }
}

/// How many faces of `kept` appear, with the same three grid positions, in `merged`:
/// `(preserved, kept faces)`. Faces are compared by vertex positions, not indices, because
/// merging re-indexes.
pub fn kept_faces_preserved(kept: &QuantizedMesh, merged: &QuantizedMesh) -> (usize, usize) {
    let key = |m: &QuantizedMesh, f: &[u32; 3]| {
        let mut k = f.map(|i| {
            m.vertices()
                .get(i as usize)
                .copied()
                .unwrap_or([u8::MAX; 3])
        });
        k.sort_unstable();
        k
    };
    let present: HashSet<[[u8; 3]; 3]> = merged.faces().iter().map(|f| key(merged, f)).collect();
    let preserved = kept
        .faces()
        .iter()
        .filter(|f| present.contains(&key(kept, f)))
        .count();
    (preserved, kept.faces().len())
}

/// Chamfer distance x1e-3 (mean L2 both ways, averaged, as
/// [`meshpad_mesh::metrics::chamfer_1e3`]) between two meshes given in the same frame,
/// without renormalising either.
///
/// The editing metric needs this: the added part must be in the right place relative to the
/// kept mesh, which normalising it on its own would hide. Both meshes of an editing sample
/// live in the unit cube of the complete mesh, so the scale matches the normalised CD's.
/// `None` when a mesh has no area.
pub fn chamfer_in_frame_1e3(a: &Mesh, b: &Mesh, samples: usize, seed: u64) -> Option<f64> {
    let mut rng = SplitMix64(seed);
    let pa = sample_surface(a, samples, &mut rng)?;
    let pb = sample_surface(b, samples, &mut rng)?;
    // Brute force: 2048 x 2048 distances is a few milliseconds and needs no index.
    let mean = |from: &[[f32; 3]], to: &[[f32; 3]]| {
        from.iter()
            .map(|p| {
                to.iter()
                    .map(|q| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                    .fold(f32::INFINITY, f32::min)
                    .sqrt() as f64
            })
            .sum::<f64>()
            / from.len() as f64
    };
    Some(1000.0 * 0.5 * (mean(&pa, &pb) + mean(&pb, &pa)))
}

/// SplitMix64: a tiny seeded generator, enough for surface sampling.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `n` points uniformly by area on the surface; `None` without area or with `n == 0`.
fn sample_surface(mesh: &Mesh, n: usize, rng: &mut SplitMix64) -> Option<Vec<[f32; 3]>> {
    let v = mesh.vertices();
    let tris: Vec<[meshpad_mesh::Vec3; 3]> = mesh
        .faces()
        .iter()
        .filter_map(|f| {
            Some([
                *v.get(f[0] as usize)?,
                *v.get(f[1] as usize)?,
                *v.get(f[2] as usize)?,
            ])
        })
        .collect();
    let mut cumulative = Vec::with_capacity(tris.len());
    let mut total = 0.0f64;
    for [a, b, c] in &tris {
        total += 0.5 * f64::from((*b - *a).cross(*c - *a).length());
        cumulative.push(total);
    }
    if n == 0 || !(total > 0.0 && total.is_finite()) {
        return None;
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let r = rng.next_f64() * total;
        let k = cumulative.partition_point(|&c| c <= r).min(tris.len() - 1);
        let [a, b, c] = tris[k];
        let (mut u, mut w) = (rng.next_f64() as f32, rng.next_f64() as f32);
        if u + w > 1.0 {
            (u, w) = (1.0 - u, 1.0 - w);
        }
        out.push((a + (b - a) * u + (c - a) * w).to_array());
    }
    Some(out)
}

/// A running mean that also counts what it skipped (invalid outputs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Mean {
    sum: f64,
    count: usize,
    skipped: usize,
}

impl Mean {
    /// Adds a value, or counts a skip for `None` or a non-finite value.
    pub fn push(&mut self, value: Option<f64>) {
        match value {
            Some(v) if v.is_finite() => {
                self.sum += v;
                self.count += 1;
            }
            _ => self.skipped += 1,
        }
    }

    /// The mean of the values pushed; `None` without any.
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum / self.count as f64)
    }

    /// Values averaged.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Share of pushes that had a value (1 without pushes).
    pub fn valid_fraction(&self) -> f64 {
        let n = self.count + self.skipped;
        if n == 0 {
            1.0
        } else {
            self.count as f64 / n as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_mesh::Vec3;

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

    #[test]
    fn precision_recall_f1_on_hand_made_labels() {
        let predicted = [true, true, false, false, true];
        let truth = [true, false, true, false, true];
        let c = Confusion::from_labels(&predicted, &truth);
        assert_eq!((c.tp, c.fp, c.fn_, c.tn), (2, 1, 1, 1));
        assert!((c.precision() - 2.0 / 3.0).abs() < 1e-12);
        assert!((c.recall() - 2.0 / 3.0).abs() < 1e-12);
        assert!((c.f1() - 2.0 / 3.0).abs() < 1e-12);
        let perfect = Confusion::from_labels(&truth, &truth);
        assert_eq!(perfect.f1(), 1.0);
        let none = Confusion::from_labels(&[false, false], &[true, false]);
        assert_eq!(
            (none.precision(), none.recall(), none.f1()),
            (0.0, 0.0, 0.0)
        );
        let nothing = Confusion::from_labels(&[false], &[false]);
        assert_eq!(nothing.f1(), 1.0);
        let mut pooled = c;
        pooled.merge(&none);
        assert_eq!((pooled.tp, pooled.fn_), (2, 2));
    }

    #[test]
    fn kept_faces_are_found_after_merge() {
        let kept =
            QuantizedMesh::from_grid(vec![[0, 0, 0], [10, 0, 0], [0, 10, 0]], vec![[0, 1, 2]])
                .unwrap();
        let added =
            QuantizedMesh::from_grid(vec![[10, 0, 0], [0, 10, 0], [10, 10, 5]], vec![[0, 1, 2]])
                .unwrap();
        let merged = meshpad_mesh::ops::merge(&kept, &added);
        assert_eq!(kept_faces_preserved(&kept, &merged), (1, 1));
        assert_eq!(kept_faces_preserved(&kept, &added), (0, 1));
    }

    #[test]
    fn chamfer_in_frame_sees_translation() {
        let quad = |dx: f32| {
            Mesh::new(
                vec![
                    Vec3::new(dx, 0.0, 0.0),
                    Vec3::new(dx + 0.2, 0.0, 0.0),
                    Vec3::new(dx, 0.2, 0.0),
                    Vec3::new(dx + 0.2, 0.2, 0.0),
                ],
                vec![[0, 1, 2], [1, 3, 2]],
            )
            .unwrap()
        };
        let same = chamfer_in_frame_1e3(&quad(0.0), &quad(0.0), 512, 1).unwrap();
        assert!(same < 10.0, "{same}");
        // Shifted by half its side: half of each square overlaps the other (distance 0), the
        // other half lies 0 to 0.1 away, 0.05 on average: about 25 x1e-3 each way.
        let moved = chamfer_in_frame_1e3(&quad(0.0), &quad(0.1), 512, 1).unwrap();
        assert!(moved > 15.0 && moved < 40.0, "{moved}");
        let mut m = Mean::default();
        m.push(Some(1.0));
        m.push(None);
        m.push(Some(3.0));
        assert_eq!(m.mean(), Some(2.0));
        assert!((m.valid_fraction() - 2.0 / 3.0).abs() < 1e-12);
    }
}

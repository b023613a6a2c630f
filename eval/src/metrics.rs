//! Metric functions of the evaluation: 3D Chamfer in a shared frame, precision/recall/F1,
//! kept-face preservation, geometry outside the sketch's silhouette, and a mean accumulator.
//!
//! The unit-cube-normalised 3D Chamfer distance itself is the mesh crate's
//! [`meshpad_mesh::metrics::chamfer_1e3`] and the 2D sketch Chamfer distance the sketch
//! crate's [`meshpad_sketch::distance`] (re-exported here); this module adds what the
//! evaluation needs beyond them.

use std::collections::HashSet;

use meshpad_mesh::{Mesh, QuantizedMesh};
use meshpad_pipeline::render::grid_render;
pub use meshpad_sketch::distance::{
    sketch_chamfer_1e3, DistanceField, SketchDistance, EMPTY_SKETCH_CD_1E3,
};
use meshpad_sketch::silhouette::{fill_silhouette, SILHOUETTE_CLOSE_PX};
use meshpad_sketch::{Bitmap, Camera};
use serde::Serialize;

/// Points sampled per surface for every 3D Chamfer distance of the evaluation.
pub const CD_SAMPLES: usize = 2048;
/// Seed of the surface sampling, fixed so every run measures the same points.
pub const CD_SEED: u64 = 0;

/// Rasterisation tolerance of [`coverage_outside_silhouette`]: coverage this many pixels
/// (Chebyshev) outside the filled strokes still counts as inside, since an edge map's strokes
/// can sit a pixel inside the surface's own border.
pub const OUTSIDE_TOLERANCE_PX: u32 = 1;

/// Share of `mesh`'s rendered coverage in `camera`'s view that lies outside the region the
/// input `strokes` enclose ([`fill_silhouette`], grown by [`OUTSIDE_TOLERANCE_PX`]): geometry
/// where the sketch has nothing. `None` for a mesh that covers no pixel.
pub fn coverage_outside_silhouette(
    mesh: &QuantizedMesh,
    strokes: &Bitmap,
    camera: &Camera,
) -> Option<f64> {
    let render = grid_render(mesh, camera, strokes.width()).ok()?;
    let covered = render.coverage.count();
    if covered == 0 {
        return None;
    }
    let region = fill_silhouette(strokes, SILHOUETTE_CLOSE_PX).dilate(OUTSIDE_TOLERANCE_PX);
    let outside = render.coverage.and_not(&region).ok()?.count();
    Some(outside as f64 / covered as f64)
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

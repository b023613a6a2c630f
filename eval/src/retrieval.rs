//! The nearest-neighbour retrieval baseline: the training shape whose sketch in the query's
//! view is closest to the query sketch.
//!
//! Honest and strong by construction: the index holds `count` complete training shapes
//! exactly as the training samples build them (`build_sample(Split::Train, seed, i)`, so with
//! the training dataset's seed they are the very shapes the model learnt from), rendered from
//! the query's own view with the same clean edge maps the test sketches use. Matching is two
//! stage: a 16x16 pooled L2 prefilter keeps the [`RERANK`] closest, then the exact symmetric
//! 2D Chamfer distance (the sketch alignment metric) picks one. Renders are cached per view
//! in memory, so the five evaluation views cost five passes over the index.

use std::collections::HashMap;

use meshpad_data::sample::{build_sample, SampleConfig};
use meshpad_data::shapes::Split;
use meshpad_data::DataError;
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::{Bitmap, Camera};
use rayon::prelude::*;

use crate::error::EvalError;
use crate::metrics::SketchDistance;
use meshpad_pipeline::render::grid_edge_sketch;

/// Cells per side of the pooled prefilter descriptor.
pub const POOL_CELLS: usize = 16;
/// Candidates of the prefilter compared exactly.
pub const RERANK: usize = 64;

/// The training shape a query retrieved.
#[derive(Debug, Clone, PartialEq)]
pub struct Retrieved {
    /// Index of the training sample.
    pub index: usize,
    /// Its complete mesh `M_c`.
    pub mesh: QuantizedMesh,
    /// 2D Chamfer x1e-3 between the query and the shape's sketch.
    pub sketch_cd_1e3: f64,
}

#[derive(Debug)]
struct Entry {
    pooled: Vec<f32>,
    strokes: SketchDistance,
}

/// Training shapes and their per-view sketches.
#[derive(Debug)]
pub struct RetrievalIndex {
    shapes: Vec<QuantizedMesh>,
    size: u32,
    views: HashMap<(u32, u32), Vec<Entry>>,
}

impl RetrievalIndex {
    /// Builds the complete meshes of training samples `0..count` of the dataset seeded
    /// `train_seed`, for sketches of `size` pixels.
    pub fn build(count: usize, train_seed: u64, size: u32) -> Result<RetrievalIndex, EvalError> {
        let config = SampleConfig {
            // Only M_c is used; a scratch sample skips the crop search.
            scratch_fraction: 1.0,
            image_size: size,
            augment: false,
            ..SampleConfig::default()
        };
        let shapes: Vec<Option<QuantizedMesh>> = (0..count as u64)
            .into_par_iter()
            .map(
                |i| match build_sample(Split::Train, train_seed, i, &config) {
                    Ok(s) => Ok(Some(s.complete)),
                    // Only possible with a short max_seq_len; such an index has no training shape.
                    Err(DataError::Exhausted { .. }) => Ok(None),
                    Err(e) => Err(e),
                },
            )
            .collect::<Result<_, _>>()?;
        let shapes = shapes.into_iter().flatten().collect();
        Ok(RetrievalIndex {
            shapes,
            size,
            views: HashMap::new(),
        })
    }

    /// Training shapes in the index.
    pub fn len(&self) -> usize {
        self.shapes.len()
    }

    /// True without shapes.
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    fn entries(&mut self, camera: &Camera) -> Result<&[Entry], EvalError> {
        let key = (
            camera.azimuth_deg().to_bits(),
            camera.elevation_deg().to_bits(),
        );
        if !self.views.contains_key(&key) {
            let size = self.size;
            let entries = self
                .shapes
                .par_iter()
                .map(|m| {
                    let edges = grid_edge_sketch(m, camera, size)?;
                    Ok(Entry {
                        pooled: pooled(&edges, POOL_CELLS),
                        strokes: SketchDistance::pixels_only(&edges),
                    })
                })
                .collect::<Result<Vec<_>, EvalError>>()?;
            self.views.insert(key, entries);
        }
        Ok(self.views.get(&key).map_or(&[], |v| v.as_slice()))
    }

    /// The training shape whose sketch from `camera` is closest to `sketch` (`None` for an
    /// empty index).
    pub fn query(
        &mut self,
        sketch: &Bitmap,
        camera: &Camera,
    ) -> Result<Option<Retrieved>, EvalError> {
        Ok(self.query_k(sketch, camera, 1)?.into_iter().next())
    }

    /// The `k` training shapes whose sketches from `camera` are closest to `sketch`, closest
    /// first (fewer when the prefilter keeps fewer).
    pub fn query_k(
        &mut self,
        sketch: &Bitmap,
        camera: &Camera,
        k: usize,
    ) -> Result<Vec<Retrieved>, EvalError> {
        let q_pooled = pooled(sketch, POOL_CELLS);
        let query = SketchDistance::new(sketch);
        let entries = self.entries(camera)?;
        let mut order: Vec<(f32, usize)> = entries
            .iter()
            .enumerate()
            .map(|(i, e)| (l2(&q_pooled, &e.pooled), i))
            .collect();
        let keep = RERANK.min(order.len());
        if keep == 0 || k == 0 {
            return Ok(Vec::new());
        }
        order.select_nth_unstable_by(keep - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut exact: Vec<(f64, usize)> = order[..keep]
            .par_iter()
            .map(|&(_, i)| (query.chamfer_1e3(&entries[i].strokes), i))
            .collect();
        exact.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        Ok(exact
            .into_iter()
            .take(k)
            .filter_map(|(d, i)| {
                self.shapes.get(i).map(|m| Retrieved {
                    index: i,
                    mesh: m.clone(),
                    sketch_cd_1e3: d,
                })
            })
            .collect())
    }
}

/// The share of stroke pixels in each of `cells x cells` blocks, row-major.
pub fn pooled(bitmap: &Bitmap, cells: usize) -> Vec<f32> {
    let (w, h) = (bitmap.width() as usize, bitmap.height() as usize);
    let cells = cells.max(1);
    let mut out = vec![0.0f32; cells * cells];
    if w == 0 || h == 0 {
        return out;
    }
    for (i, _) in bitmap.pixels().iter().enumerate().filter(|(_, &p)| p) {
        let (x, y) = (i % w, i / w);
        out[(y * cells / h) * cells + x * cells / w] += 1.0;
    }
    let per_cell = (w * h) as f32 / (cells * cells) as f32;
    out.iter_mut().for_each(|v| *v /= per_cell);
    out
}

fn l2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_sketch::View;

    #[test]
    fn pooling_counts_stroke_share_per_cell() {
        let mut b = Bitmap::new(4, 4);
        b.set(0, 0, true);
        b.set(3, 3, true);
        b.set(2, 3, true);
        let p = pooled(&b, 2);
        assert_eq!(p, vec![0.25, 0.0, 0.0, 0.5]);
    }

    #[test]
    fn a_training_shape_retrieves_itself() {
        let mut index = RetrievalIndex::build(12, 5, 64).unwrap();
        assert_eq!(index.len(), 12);
        let cam = Camera::view(View::TopFrontLeft);
        let target = index.shapes[7].clone();
        let sketch = grid_edge_sketch(&target, &cam, 64).unwrap();
        let hit = index.query(&sketch, &cam).unwrap().unwrap();
        assert_eq!(hit.sketch_cd_1e3, 0.0);
        assert_eq!(hit.mesh, target);
        let top = index.query_k(&sketch, &cam, 3).unwrap();
        assert_eq!(top.len(), 3);
        assert_eq!(top[0], hit);
        assert!(top
            .windows(2)
            .all(|w| w[0].sketch_cd_1e3 <= w[1].sketch_cd_1e3));
    }
}

//! The nearest-neighbour retrieval baseline: the training shape whose sketch in the query's
//! view is closest to the query sketch.
//!
//! Honest and strong by construction: the index holds `count` complete training shapes
//! exactly as the training samples build them (`build_sample(Split::Train, seed, i)`, so with
//! the training dataset's seed they are the very shapes the model learnt from), rendered from
//! the query's own view with the same clean edge maps the test sketches use. Matching is the
//! shape prior's ([`meshpad_pipeline::prior`]): a pooled prefilter, then the exact symmetric
//! 2D Chamfer distance (the sketch alignment metric) picks one; renders are cached per view,
//! so the five evaluation views cost five passes over the index.

use meshpad_data::sample::{build_sample, SampleConfig};
use meshpad_data::shapes::Split;
use meshpad_data::DataError;
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::prior::{Neighbour, ShapePrior};
use meshpad_sketch::{Bitmap, Camera};
use rayon::prelude::*;

use crate::error::EvalError;

/// The training shape a query retrieved.
pub type Retrieved = Neighbour;

/// Training shapes and their per-view sketches.
#[derive(Debug)]
pub struct RetrievalIndex {
    prior: ShapePrior,
}

impl RetrievalIndex {
    /// Builds the complete meshes of training samples `0..count` of the dataset seeded
    /// `train_seed`, for sketches of `size` pixels.
    pub fn build(count: usize, train_seed: u64, size: u32) -> Result<RetrievalIndex, EvalError> {
        Ok(RetrievalIndex {
            prior: ShapePrior::new(training_shapes(count, train_seed, size)?),
        })
    }

    /// Training shapes in the index.
    pub fn len(&self) -> usize {
        self.prior.len()
    }

    /// True without shapes.
    pub fn is_empty(&self) -> bool {
        self.prior.is_empty()
    }

    /// The training shape whose sketch from `camera` is closest to `sketch` (`None` for an
    /// empty index).
    pub fn query(&self, sketch: &Bitmap, camera: &Camera) -> Result<Option<Retrieved>, EvalError> {
        Ok(self.prior.nearest(sketch, camera, 1)?.into_iter().next())
    }
}

/// The complete meshes `M_c` of training samples `0..count` of the dataset seeded
/// `train_seed`, exactly as training builds them: the retrieval index's shapes and the shape
/// prior's and the shipped library's (`meshpad library corpus`).
pub fn training_shapes(
    count: usize,
    train_seed: u64,
    size: u32,
) -> Result<Vec<QuantizedMesh>, EvalError> {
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
    Ok(shapes.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_pipeline::render::grid_edge_sketch;
    use meshpad_sketch::View;

    #[test]
    fn a_training_shape_retrieves_itself() {
        let shapes = training_shapes(12, 5, 64).unwrap();
        let index = RetrievalIndex::build(12, 5, 64).unwrap();
        assert_eq!(index.len(), 12);
        let cam = Camera::view(View::TopFrontLeft);
        let target = shapes[7].clone();
        let sketch = grid_edge_sketch(&target, &cam, 64).unwrap();
        let hit = index.query(&sketch, &cam).unwrap().unwrap();
        assert_eq!(hit.sketch_cd_1e3, 0.0);
        assert_eq!(hit.mesh, target);
    }
}

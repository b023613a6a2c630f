//! The held-out test set of the evaluation, built in memory from the data crate, from either
//! test split: [`Split::Test`] (held-out proportions) or [`Split::TestNovel`] (held-out
//! structural variants, `meshpad_data::shapes::novel`).
//!
//! - Generation from scratch: test sample `i`'s complete shape `M_c`, sketched clean (no
//!   augmentation) from evaluation view `View::ALL[i % 5]` with every stroke a new stroke.
//! - Editing: the first test samples whose `M_k` is non-empty, with their own view and clean
//!   strokes; the same samples evaluate addition (generate `M_r` given `M_k`) and deletion
//!   (label the vertices of `M_r` in `M`).

use meshpad_data::sample::{build_sample, EditSample, SampleConfig};
use meshpad_data::shapes::Split;
use meshpad_data::DataError;
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::{Bitmap, Camera, StrokeSet, View};
use rayon::prelude::*;

use crate::error::EvalError;
use meshpad_pipeline::render::grid_edge_sketch;

/// One generation-from-scratch item.
#[derive(Debug, Clone, PartialEq)]
pub struct ScratchItem {
    /// Test sample index (for user meshes: mesh number x 5 + view number).
    pub index: u64,
    /// Category name (for user meshes: their folder under the directory, or `user`).
    pub category: String,
    /// The file the target came from, relative to the directory (user meshes only).
    pub file: Option<String>,
    /// The evaluation view.
    pub view: View,
    /// The ground truth `M_c`.
    pub target: QuantizedMesh,
    /// Its clean sketch in `view` (all strokes in the new-stroke channel).
    pub strokes: StrokeSet,
}

/// The sample configuration of the evaluation: training's, without augmentation.
pub fn clean_config(image_size: u32, max_seq_len: usize) -> SampleConfig {
    SampleConfig {
        image_size,
        max_seq_len,
        augment: false,
        ..SampleConfig::default()
    }
}

/// Samples `start..start + count` of `split`, built in parallel. An index for which the data crate
/// finds no sample within the configuration's limits (possible with a short `max_seq_len`)
/// is skipped, not an error: the evaluation then probes further indices.
pub fn samples(
    split: Split,
    seed: u64,
    start: u64,
    count: u64,
    config: &SampleConfig,
) -> Result<Vec<EditSample>, EvalError> {
    let built: Vec<Option<EditSample>> = (start..start + count)
        .into_par_iter()
        .map(|i| match build_sample(split, seed, i, config) {
            Ok(s) => Ok(Some(s)),
            Err(DataError::Exhausted { .. }) => Ok(None),
            Err(e) => Err(EvalError::from(e)),
        })
        .collect::<Result<_, _>>()?;
    Ok(built.into_iter().flatten().collect())
}

/// The first `limit` samples of `split` that `accept` takes, probing at most `8 * limit + 16`
/// indices in parallel chunks.
pub fn first_samples(
    split: Split,
    seed: u64,
    limit: usize,
    config: &SampleConfig,
    accept: impl Fn(&EditSample) -> bool,
) -> Result<Vec<EditSample>, EvalError> {
    let mut out = Vec::with_capacity(limit);
    let max_probe = 8 * limit as u64 + 16;
    let mut next = 0u64;
    while out.len() < limit && next < max_probe {
        let chunk = (limit - out.len()).max(4) as u64;
        for s in samples(split, seed, next, chunk, config)? {
            if accept(&s) && out.len() < limit {
                out.push(s);
            }
        }
        next += chunk;
    }
    Ok(out)
}

/// The first `limit` generation-from-scratch items (sample indices `0..`, skipping any the
/// data crate cannot build).
pub fn scratch_items(
    split: Split,
    seed: u64,
    limit: usize,
    config: &SampleConfig,
) -> Result<Vec<ScratchItem>, EvalError> {
    let size = config.image_size;
    first_samples(split, seed, limit, config, |_| true)?
        .into_par_iter()
        .map(|s| {
            let view = View::ALL[(s.index % View::ALL.len() as u64) as usize];
            let edges = grid_edge_sketch(&s.complete, &Camera::view(view), size)?;
            Ok(ScratchItem {
                index: s.index,
                category: s.category.name().to_owned(),
                file: None,
                view,
                strokes: StrokeSet {
                    keep: Bitmap::new(size, size),
                    edit: edges,
                },
                target: s.complete,
            })
        })
        .collect()
}

/// The first `limit` editing samples (`M_k` non-empty) of `split`.
pub fn editing_samples(
    split: Split,
    seed: u64,
    limit: usize,
    config: &SampleConfig,
) -> Result<Vec<EditSample>, EvalError> {
    // Asked for part edits only, a shape that cannot make one (a crop edit in its place) is
    // passed over, so the set is what it says.
    let parts_only = config.part_fraction >= 1.0;
    first_samples(split, seed, limit, config, |s| {
        !s.is_scratch() && (!parts_only || s.part_edit)
    })
}

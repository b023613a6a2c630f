//! The library: complete meshes a generation can start from, found by sketch and fitted to
//! the strokes, so that a request whose drawing resembles a shape someone already made gets
//! that shape, placed and proportioned as drawn, as one of its candidates.
//!
//! An item holds its mesh at full precision (normalised to the unit cube), its grid copy
//! (what the models and the shape prior read), its parts and its provenance (the file it came
//! from, relative to the folder the library was built from, its SHA-256 and the licence or
//! note its sidecar gives). The items' grid copies form the library's [`ShapePrior`], whose
//! matching finds the items nearest to a sketch ([`Library::fitted`]) and whose neighbours the
//! shipped reranking reads.
//!
//! The shipped library (`models/library`) holds the training split's shapes of the procedural
//! corpus; `meshpad library build DIR` makes one from any folder of mesh files
//! ([`build::build_dir`]). Libraries are files ([`file`]): read-only data a process loads
//! like weights.

pub mod build;
pub mod file;
pub mod fit;

use std::path::Path;

use meshpad_mesh::parts::Parts;
use meshpad_mesh::{Mesh, QuantizedMesh};
use meshpad_sketch::{Bitmap, Camera};
use rayon::prelude::*;
use serde::Serialize;

use crate::error::PipelineError;
use crate::prior::{Neighbours, ShapePrior};
use crate::recipe::Job;
use crate::rerank::{SketchMatch, SketchTarget};
use crate::settings::GenerationSettings;
pub use fit::{fit, FitScore, FitTarget, Fitted, Placement};

/// Items fitted to a sketch for a generation's library candidates: on the val split (100
/// samples, paired) the best fit of the 8 nearest lies 1.8 closer to the target than the
/// nearest one fitted (95% interval -3.3..-0.4) and 2.2 closer than the nearest unfitted
/// (-3.7..-0.7), for about 0.7 s of fitting a request on two cores (docs/performance.md).
pub const LIBRARY_CANDIDATES: usize = 8;

/// Where an item came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Provenance {
    /// The file's path relative to the folder the library was built from (`/`-separated).
    pub path: String,
    /// SHA-256 of the file's bytes, lower-case hex.
    pub sha256: String,
    /// The licence or note the file's sidecar gives, if any.
    pub licence: Option<String>,
}

/// One item of a library.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    /// The mesh at full precision, in the unit-cube frame its grid copy is quantized in.
    pub mesh: Mesh,
    /// The part of each face of the grid copy ([`Parts::of_faces`]).
    pub parts: Parts,
    /// Where it came from.
    pub provenance: Provenance,
}

/// A library item fitted to a sketch.
#[derive(Debug, Clone, PartialEq)]
pub struct LibraryCandidate {
    /// The item's position in the library.
    pub index: usize,
    /// Stroke Chamfer x1e-3 between the sketch and the item's own sketch (before fitting),
    /// the matching's distance.
    pub match_cd_1e3: f64,
    /// The fit.
    pub fitted: Fitted,
    /// The item placed, at full precision.
    pub mesh: Mesh,
    /// Its grid copy (the placed mesh quantized in the unit cube, not renormalised).
    pub grid: QuantizedMesh,
}

/// Complete meshes with their provenance, and the matching over their grid copies.
#[derive(Debug)]
pub struct Library {
    prior: ShapePrior,
    items: Vec<Item>,
}

impl Library {
    /// A library of `items`: each item's full-precision mesh (in the unit-cube frame) with
    /// its grid copy and provenance. Fails when a grid copy is empty or the counts differ.
    pub fn new(
        grids: Vec<QuantizedMesh>,
        items: Vec<(Mesh, Provenance)>,
    ) -> Result<Library, PipelineError> {
        let prior = ShapePrior::new(grids);
        Library::with_prior(prior, items)
    }

    /// A library over an existing prior (its pooled sketches kept).
    pub(crate) fn with_prior(
        prior: ShapePrior,
        items: Vec<(Mesh, Provenance)>,
    ) -> Result<Library, PipelineError> {
        if prior.len() != items.len() {
            return Err(PipelineError::invalid(
                "library",
                format!(
                    "{} non-empty grid copies for {} items",
                    prior.len(),
                    items.len()
                ),
            ));
        }
        let items = items
            .into_iter()
            .zip(prior.shapes())
            .map(|((mesh, provenance), grid)| Item {
                mesh,
                parts: Parts::of_faces(grid.faces()),
                provenance,
            })
            .collect();
        Ok(Library { prior, items })
    }

    /// Reads a library file ([`file::load`]).
    pub fn load(path: &Path) -> Result<Library, PipelineError> {
        file::load(path)
    }

    /// Writes the library to `path` ([`file::save`]).
    pub fn save(&self, path: &Path) -> Result<(), PipelineError> {
        file::save(self, path)
    }

    /// Items in the library.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True without items.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The items, in the library's order.
    pub fn items(&self) -> &[Item] {
        &self.items
    }

    /// The matching over the items' grid copies.
    pub fn prior(&self) -> &ShapePrior {
        &self.prior
    }

    /// Item `index`'s grid copy.
    pub fn grid(&self, index: usize) -> Option<&QuantizedMesh> {
        self.prior.shapes().get(index)
    }

    /// The `k` items nearest to `strokes` in `camera`'s view (the prior's matching), each
    /// fitted to them coarsely ([`fit::fit_coarse`]) and the best of those refined
    /// ([`fit::refine`]), best fit first.
    pub fn fitted(
        &self,
        strokes: &Bitmap,
        camera: &Camera,
        k: usize,
    ) -> Result<Vec<LibraryCandidate>, PipelineError> {
        let near = self.prior.nearest(strokes, camera, k)?;
        let target = FitTarget::new(strokes, *camera);
        let mut coarse = near
            .into_par_iter()
            .map(|n| {
                Ok((
                    n.index,
                    n.sketch_cd_1e3,
                    fit::fit_coarse(&self.items[n.index].mesh, &target)?,
                ))
            })
            .collect::<Result<Vec<_>, PipelineError>>()?;
        let order = |a: &(usize, f64, Fitted), b: &(usize, f64, Fitted)| {
            a.2.score
                .total
                .total_cmp(&b.2.score.total)
                .then(a.0.cmp(&b.0))
        };
        coarse.sort_by(order);
        if let Some(best) = coarse.first_mut() {
            best.2 = fit::refine(&self.items[best.0].mesh, &target, &best.2)?;
        }
        coarse.sort_by(order);
        coarse
            .into_iter()
            .map(|(index, match_cd_1e3, fitted)| {
                let mesh = fitted.placement.place(&self.items[index].mesh)?;
                let grid = QuantizedMesh::from_normalized(&mesh);
                Ok(LibraryCandidate {
                    index,
                    match_cd_1e3,
                    fitted,
                    mesh,
                    grid,
                })
            })
            .collect()
    }

    /// The library's candidate for a generation `job`: the best fitted of its
    /// `settings.library_candidates` nearest items, scored as the model's candidates are
    /// ([`SketchTarget::score`] of its grid copy, with the job's neighbours), so
    /// [`crate::source::library_wins`] can compare the two. `None` for an empty library.
    pub fn candidate_for(
        &self,
        job: &Job,
        size: u32,
        settings: &GenerationSettings,
    ) -> Result<Option<(SketchMatch, LibraryCandidate)>, PipelineError> {
        let strokes = job.strokes.all();
        let Some(best) = self
            .fitted(&strokes, &job.camera, settings.library_candidates)?
            .into_iter()
            .next()
        else {
            return Ok(None);
        };
        let score = SketchTarget::new(strokes).score(
            &best.grid,
            &job.camera,
            size,
            &Neighbours::new(&job.neighbours),
        )?;
        Ok(Some((score, best)))
    }
}

//! The shape prior: complete shapes of the training corpus, the ones whose sketches in a
//! request's view lie nearest to its strokes ([`ShapePrior::nearest`]), and how far a
//! candidate lies from them in 3D ([`neighbour_cd_1e3`]), which [`crate::Rerank::Neighbours`]
//! reads.
//!
//! A single view cannot say how deep an object is; the candidates of a request differ most
//! in what the view hides, and the stroke Chamfer cannot tell them apart there. Shapes whose
//! sketches look like the request's do know, so the candidate closest to them in 3D is the
//! likeliest to be right where the sketch is silent. Where no shape's sketch comes near the
//! strokes ([`PRIOR_MAX_SKETCH_CD`]), the prior says nothing and the stroke Chamfer decides.
//!
//! Matching is two stage: a 16x16 pooled L2 prefilter keeps the [`PREFILTER`] closest, then
//! the exact symmetric 2D Chamfer (the sketch alignment metric) orders them, each rendered for
//! the query. The prefilter needs every shape's sketch in the query's view: for the five named
//! views ([`View::ALL`]) at [`SHIPPED_SIZE`] they ship with the shapes; another view renders
//! them all once (about a second on two cores) and keeps them for the next request in that
//! view (an edit loop keeps its view), up to [`CACHED_VIEWS`] views.
//!
//! The shapes are a library's grid copies ([`crate::library`]): the shipped library holds the
//! training corpus's shapes exactly as the training samples build them, and the library file
//! keeps their pooled sketches in the named views.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use meshpad_mesh::metrics::{ChamferSampling, ChamferSecond};
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::distance::SketchDistance;
use meshpad_sketch::{Bitmap, Camera, View};
use rayon::prelude::*;

use crate::error::PipelineError;
use crate::render::grid_edge_sketch;

/// Cells per side of the pooled prefilter descriptor.
pub const POOL_CELLS: usize = 16;
/// Shapes of the prefilter compared exactly.
pub const PREFILTER: usize = 64;
/// Views rendered at request time whose pooled sketches are kept.
pub const CACHED_VIEWS: usize = 8;
/// The sketch size whose named views' pooled sketches ship with the shapes (the shipped
/// models').
pub const SHIPPED_SIZE: u32 = 128;
/// Nearest shapes a candidate is compared with.
pub const PRIOR_NEIGHBOURS: usize = 4;
/// The stroke Chamfer x1e-3 between a request's strokes and its nearest shape's sketch beyond
/// which the prior is not used. On the validation split the nearest shape's sketch lies at
/// most 17.1 from the strokes (median 6.6); past 30 the sketch resembles no shape the corpus
/// holds.
pub const PRIOR_MAX_SKETCH_CD: f64 = 30.0;
/// Surface samples per mesh of the 3D Chamfer between a candidate and a neighbour, and its seed.
pub const NEIGHBOUR_CD_SAMPLES: usize = 2048;
const NEIGHBOUR_CD_SEED: u64 = 0;

/// A shape of the prior near a sketch.
#[derive(Debug, Clone, PartialEq)]
pub struct Neighbour {
    /// Its position in the prior.
    pub index: usize,
    /// The complete shape, on the grid.
    pub mesh: QuantizedMesh,
    /// Stroke Chamfer x1e-3 between the sketch and the shape's sketch in the same view.
    pub sketch_cd_1e3: f64,
}

/// Every shape's pooled sketch in one view, `POOL_CELLS^2` counts of stroke pixels per shape.
/// A cell of a `size`-pixel sketch holds at most `(size / POOL_CELLS)^2` pixels, 64 at
/// [`SHIPPED_SIZE`], so the counts are exact in bytes there.
type Pooled = Vec<u16>;

/// A view's azimuth and elevation bits and the sketch size.
type ViewKey = (u32, u32, u32);

fn key(camera: &Camera, size: u32) -> ViewKey {
    (
        camera.azimuth_deg().to_bits(),
        camera.elevation_deg().to_bits(),
        size,
    )
}

/// Complete training shapes, for the nearest to a sketch.
#[derive(Debug)]
pub struct ShapePrior {
    shapes: Vec<QuantizedMesh>,
    /// The named views' pooled sketches, as shipped.
    shipped: Vec<(ViewKey, Arc<Pooled>)>,
    /// Views rendered at request time, oldest first.
    views: Mutex<VecDeque<(ViewKey, Arc<Pooled>)>>,
}

impl ShapePrior {
    /// A prior over `shapes` (empty ones are dropped).
    pub fn new(shapes: Vec<QuantizedMesh>) -> ShapePrior {
        ShapePrior {
            shapes: shapes.into_iter().filter(|s| !s.is_empty()).collect(),
            shipped: Vec::new(),
            views: Mutex::new(VecDeque::new()),
        }
    }

    /// A prior over `shapes` (none empty) with their pooled sketches in the named views at
    /// [`SHIPPED_SIZE`] as [`Self::named_pooled`] gives them (a library file keeps them).
    pub(crate) fn with_named_pooled(
        shapes: Vec<QuantizedMesh>,
        pooled: &[u8],
    ) -> Result<ShapePrior, String> {
        let n = shapes.len();
        let mut prior = ShapePrior::new(shapes);
        if prior.len() != n {
            return Err("an item's grid copy is empty".into());
        }
        let cells = POOL_CELLS * POOL_CELLS;
        if pooled.len() != View::ALL.len() * n * cells {
            return Err(format!(
                "pooled_named_views holds {} bytes, expected {} views x {n} shapes x {cells}",
                pooled.len(),
                View::ALL.len(),
            ));
        }
        if n == 0 {
            return Ok(prior);
        }
        prior.shipped = View::ALL
            .iter()
            .zip(pooled.chunks_exact(n * cells))
            .map(|(v, p)| {
                (
                    key(&Camera::view(*v), SHIPPED_SIZE),
                    Arc::new(p.iter().map(|&c| u16::from(c)).collect()),
                )
            })
            .collect();
        Ok(prior)
    }

    /// Every shape's pooled sketch in each named view at [`SHIPPED_SIZE`], view after view
    /// (one byte a cell: a cell holds at most 64 pixels there).
    pub(crate) fn named_pooled(&self) -> Result<Vec<u8>, PipelineError> {
        let mut out = Vec::new();
        for v in View::ALL {
            let p = self.pooled_view(&Camera::view(v), SHIPPED_SIZE)?;
            out.extend(p.iter().map(|&c| c.min(255) as u8));
        }
        Ok(out)
    }

    /// Shapes in the prior.
    pub fn len(&self) -> usize {
        self.shapes.len()
    }

    /// True without shapes.
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    /// The shapes, in the prior's order.
    pub fn shapes(&self) -> &[QuantizedMesh] {
        &self.shapes
    }

    /// Every shape's pooled sketch in `camera`'s view at `size`: shipped, kept, or rendered.
    fn pooled_view(&self, camera: &Camera, size: u32) -> Result<Arc<Pooled>, PipelineError> {
        let k = key(camera, size);
        if let Some((_, p)) = self.shipped.iter().find(|(s, _)| *s == k) {
            return Ok(Arc::clone(p));
        }
        let cached = self
            .views
            .lock()
            .ok()
            .and_then(|v| v.iter().find(|(s, _)| *s == k).map(|(_, p)| Arc::clone(p)));
        if let Some(p) = cached {
            return Ok(p);
        }
        let pooled = Arc::new(render_pooled(&self.shapes, camera, size)?);
        if let Ok(mut views) = self.views.lock() {
            if !views.iter().any(|(s, _)| *s == k) {
                if views.len() >= CACHED_VIEWS {
                    views.pop_front();
                }
                views.push_back((k, Arc::clone(&pooled)));
            }
        }
        Ok(pooled)
    }

    /// The `k` shapes whose sketches from `camera`, at `sketch`'s size, are closest to
    /// `sketch`, closest first (fewer when the prior holds fewer).
    pub fn nearest(
        &self,
        sketch: &Bitmap,
        camera: &Camera,
        k: usize,
    ) -> Result<Vec<Neighbour>, PipelineError> {
        if k == 0 || self.shapes.is_empty() {
            return Ok(Vec::new());
        }
        let size = sketch.width();
        let cells = POOL_CELLS * POOL_CELLS;
        let per_cell = pixels_per_cell(size);
        let q_pooled = pooled_counts(sketch, POOL_CELLS);
        let query = SketchDistance::new(sketch);
        let view = self.pooled_view(camera, size)?;
        let mut order: Vec<(f32, usize)> = view
            .chunks_exact(cells)
            .enumerate()
            .map(|(i, p)| (l2(&q_pooled, p, per_cell), i))
            .collect();
        let keep = PREFILTER.min(order.len());
        order.select_nth_unstable_by(keep - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut exact: Vec<(f64, usize)> = order[..keep]
            .par_iter()
            .map(|&(_, i)| {
                let edges = grid_edge_sketch(&self.shapes[i], camera, size)?;
                Ok((query.chamfer_1e3(&SketchDistance::pixels_only(&edges)), i))
            })
            .collect::<Result<_, PipelineError>>()?;
        exact.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        Ok(exact
            .into_iter()
            .take(k)
            .map(|(d, i)| Neighbour {
                index: i,
                mesh: self.shapes[i].clone(),
                sketch_cd_1e3: d,
            })
            .collect())
    }

    /// The shapes [`crate::Rerank::Neighbours`] compares a request's candidates with: the
    /// [`PRIOR_NEIGHBOURS`] nearest to `sketch` in `camera`'s view, or none when even the
    /// nearest lies past [`PRIOR_MAX_SKETCH_CD`].
    pub fn neighbours(
        &self,
        sketch: &Bitmap,
        camera: &Camera,
    ) -> Result<Vec<QuantizedMesh>, PipelineError> {
        let near = self.nearest(sketch, camera, PRIOR_NEIGHBOURS)?;
        if near
            .first()
            .is_none_or(|n| n.sketch_cd_1e3 > PRIOR_MAX_SKETCH_CD)
        {
            return Ok(Vec::new());
        }
        Ok(near.into_iter().map(|n| n.mesh).collect())
    }
}

const NEIGHBOUR_CD: ChamferSampling = ChamferSampling {
    samples: NEIGHBOUR_CD_SAMPLES,
    seed: NEIGHBOUR_CD_SEED,
};

/// A job's neighbours sampled once for [`neighbour_cd_1e3`], which compares every candidate
/// with them: the same numbers as sampling them again for each candidate.
#[derive(Debug)]
pub struct Neighbours(Vec<ChamferSecond>);

impl Neighbours {
    /// Samples `neighbours`; none where there are none, or where one has no surface to
    /// sample (no distance to it could be measured).
    pub fn new(neighbours: &[QuantizedMesh]) -> Neighbours {
        let sides: Option<Vec<ChamferSecond>> = neighbours
            .par_iter()
            .map(|n| NEIGHBOUR_CD.second(&n.to_mesh()).ok())
            .collect();
        Neighbours(sides.unwrap_or_default())
    }
}

/// Mean 3D Chamfer x1e-3 ([`meshpad_mesh::metrics::chamfer_1e3`], both meshes normalised) between `mesh` and each of
/// `neighbours`; `None` without neighbours or where no distance can be measured.
pub fn neighbour_cd_1e3(mesh: &QuantizedMesh, neighbours: &Neighbours) -> Option<f64> {
    if neighbours.0.is_empty() {
        return None;
    }
    let m = NEIGHBOUR_CD.first(&mesh.to_mesh()).ok()?;
    let d: Vec<f64> = neighbours
        .0
        .iter()
        .map(|n| m.chamfer_1e3(n))
        .collect::<Result<_, _>>()
        .ok()?;
    Some(d.iter().sum::<f64>() / d.len() as f64)
}

/// The pooled sketches of `shapes` in `camera`'s view at `size`, shape after shape.
fn render_pooled(
    shapes: &[QuantizedMesh],
    camera: &Camera,
    size: u32,
) -> Result<Pooled, PipelineError> {
    let per_shape = shapes
        .par_iter()
        .map(|m| {
            Ok(pooled_counts(
                &grid_edge_sketch(m, camera, size)?,
                POOL_CELLS,
            ))
        })
        .collect::<Result<Vec<_>, PipelineError>>()?;
    Ok(per_shape.into_iter().flatten().collect())
}

/// Stroke pixels in each of `cells x cells` blocks, row-major.
pub fn pooled_counts(bitmap: &Bitmap, cells: usize) -> Vec<u16> {
    let (w, h) = (bitmap.width() as usize, bitmap.height() as usize);
    let cells = cells.max(1);
    let mut out = vec![0u16; cells * cells];
    if w == 0 || h == 0 {
        return out;
    }
    for (i, _) in bitmap.pixels().iter().enumerate().filter(|(_, &p)| p) {
        let (x, y) = (i % w, i / w);
        let c = &mut out[(y * cells / h) * cells + x * cells / w];
        *c = c.saturating_add(1);
    }
    out
}

/// The pixels of a `size`-pixel sketch per pooled cell, which turns counts into shares.
fn pixels_per_cell(size: u32) -> f32 {
    (size as f32 * size as f32) / (POOL_CELLS * POOL_CELLS) as f32
}

/// Squared L2 distance between two pooled sketches as shares of their cells.
fn l2(a: &[u16], b: &[u16], per_cell: f32) -> f32 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = (f32::from(x) - f32::from(y)) / per_cell;
            d * d
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_sketch::View;

    fn cube(at: u8, side: u8) -> QuantizedMesh {
        let (a, b) = (at, at + side);
        let v = vec![
            [a, a, a],
            [b, a, a],
            [b, b, a],
            [a, b, a],
            [a, a, b],
            [b, a, b],
            [b, b, b],
            [a, b, b],
        ];
        let f = vec![
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [2, 3, 7],
            [2, 7, 6],
            [1, 2, 6],
            [1, 6, 5],
            [0, 4, 7],
            [0, 7, 3],
        ];
        QuantizedMesh::from_grid(v, f).unwrap()
    }

    fn slab() -> QuantizedMesh {
        let v = vec![[10, 60, 10], [110, 60, 10], [110, 60, 110], [10, 60, 110]];
        QuantizedMesh::from_grid(v, vec![[0, 1, 2], [0, 2, 3]]).unwrap()
    }

    #[test]
    fn pooling_counts_stroke_pixels_per_cell() {
        let mut b = Bitmap::new(4, 4);
        b.set(0, 0, true);
        b.set(3, 3, true);
        b.set(2, 3, true);
        assert_eq!(pooled_counts(&b, 2), vec![1, 0, 0, 2]);
        assert_eq!(pixels_per_cell(128), 64.0);
    }

    #[test]
    fn a_shape_is_its_own_nearest_and_kept_pooled_sketches_match_rendered_ones() {
        let shapes = vec![cube(10, 100), slab(), cube(40, 30)];
        let fresh = ShapePrior::new(shapes.clone());
        let pooled = fresh.named_pooled().unwrap();
        let prior = ShapePrior::with_named_pooled(shapes.clone(), &pooled).unwrap();
        assert!(ShapePrior::with_named_pooled(shapes.clone(), &pooled[1..]).is_err());
        assert!(ShapePrior::with_named_pooled(vec![QuantizedMesh::empty()], &[]).is_err());
        assert_eq!(prior.shapes(), &shapes[..]);
        for (view, size) in [(View::TopFrontLeft, SHIPPED_SIZE), (View::TopLeft, 64)] {
            let cam = Camera::view(view);
            let sketch = grid_edge_sketch(&shapes[1], &cam, size).unwrap();
            let near = prior.nearest(&sketch, &cam, 2).unwrap();
            assert_eq!(near.len(), 2);
            assert_eq!((near[0].index, near[0].sketch_cd_1e3), (1, 0.0));
            assert!(near[0].sketch_cd_1e3 <= near[1].sketch_cd_1e3);
            // Kept, rendered now or kept from before, the pooled sketches are the same.
            assert_eq!(fresh.nearest(&sketch, &cam, 2).unwrap(), near);
            assert_eq!(fresh.nearest(&sketch, &cam, 2).unwrap(), near);
            assert_eq!(prior.neighbours(&sketch, &cam).unwrap().len(), 3);
        }
        let kept = &prior.shipped[1].1;
        let rendered = render_pooled(&shapes, &Camera::view(View::ALL[1]), SHIPPED_SIZE).unwrap();
        assert_eq!(**kept, rendered);
    }

    #[test]
    fn a_sketch_unlike_every_shape_gets_no_neighbours() {
        let prior = ShapePrior::new(vec![cube(10, 100)]);
        let cam = Camera::view(View::TopFrontLeft);
        let mut far = Bitmap::new(64, 64);
        for i in 0..8 {
            far.set(i, 0, true);
        }
        let near = prior.nearest(&far, &cam, 1).unwrap();
        assert!(near[0].sketch_cd_1e3 > PRIOR_MAX_SKETCH_CD, "{near:?}");
        assert!(prior.neighbours(&far, &cam).unwrap().is_empty());
        assert!(ShapePrior::new(Vec::new())
            .neighbours(&far, &cam)
            .unwrap()
            .is_empty());
    }

    #[test]
    fn the_candidate_nearest_the_neighbours_scores_lowest() {
        let meshes = [cube(10, 100), slab()];
        let near = Neighbours::new(&meshes[..1]);
        let same = neighbour_cd_1e3(&cube(10, 100), &near).unwrap();
        let flat = neighbour_cd_1e3(&slab(), &near).unwrap();
        assert!(same < 1e-9, "{same}");
        assert!(flat > 10.0, "{flat}");
        assert_eq!(neighbour_cd_1e3(&slab(), &Neighbours::new(&[])), None);
        // Sampled once, the neighbours give what sampling them for each candidate gives.
        let both = Neighbours::new(&meshes);
        let cd = |a: &QuantizedMesh, b: &QuantizedMesh| {
            meshpad_mesh::metrics::chamfer_1e3(
                &a.to_mesh(),
                &b.to_mesh(),
                NEIGHBOUR_CD_SAMPLES,
                NEIGHBOUR_CD_SEED,
            )
            .unwrap()
        };
        for m in &meshes {
            let each = (cd(m, &meshes[0]) + cd(m, &meshes[1])) / 2.0;
            assert_eq!(neighbour_cd_1e3(m, &both), Some(each));
        }
    }
}

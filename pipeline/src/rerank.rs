//! Reranking: how a candidate's render matches the input sketch ([`SketchMatch`]) and the
//! rules that choose one candidate by it ([`Rerank`]).
//!
//! The shipped rule is the stroke Chamfer: among a request's candidates it orders them by 3D
//! quality better than the silhouette (the region the strokes enclose, against the render's
//! coverage), stroke precision and recall, or a blend, on the validation split
//! (docs/performance.md). The other rules stay so that every evaluation compares them on its
//! own candidates (`meshpad eval`'s `rerank` section).

use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::distance::SketchDistance;
use meshpad_sketch::silhouette::{fill_silhouette, silhouette_iou, SILHOUETTE_CLOSE_PX};
use meshpad_sketch::{Bitmap, Camera};
use serde::Serialize;

use crate::error::PipelineError;
use crate::render::grid_render;

/// How far (Chebyshev pixels at the model's image size) a stroke pixel may lie from an edge
/// of the render and still count as drawn by it, for stroke precision and recall.
pub const STROKE_TOLERANCE_PX: u32 = 2;

/// How a candidate's render in the job's view matches the input strokes (all strokes, kept
/// and new): the scores every [`Rerank`] rule reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SketchMatch {
    /// Symmetric 2D Chamfer x1e-3 between the strokes and the render's edge map.
    pub chamfer_1e3: f64,
    /// Fraction of the render's edge pixels within [`STROKE_TOLERANCE_PX`] of a stroke: how
    /// little the candidate draws that the user did not.
    pub precision: f64,
    /// Fraction of stroke pixels within [`STROKE_TOLERANCE_PX`] of a render edge: how much of
    /// the drawing the candidate explains.
    pub recall: f64,
    /// Intersection over union of the region the strokes enclose
    /// ([`fill_silhouette`]) and the render's coverage.
    pub silhouette_iou: f64,
}

impl SketchMatch {
    /// The harmonic mean of precision and recall (0 when both are 0).
    pub fn f_score(&self) -> f64 {
        let s = self.precision + self.recall;
        if s > 0.0 {
            2.0 * self.precision * self.recall / s
        } else {
            0.0
        }
    }
}

/// The input side of [`SketchMatch`], prepared once per job.
#[derive(Debug, Clone)]
pub struct SketchTarget {
    strokes: Bitmap,
    distance: SketchDistance,
    silhouette: Bitmap,
}

impl SketchTarget {
    /// Prepares `strokes` (all of a job's strokes) for scoring candidates.
    pub fn new(strokes: Bitmap) -> SketchTarget {
        SketchTarget {
            distance: SketchDistance::new(&strokes),
            silhouette: fill_silhouette(&strokes, SILHOUETTE_CLOSE_PX),
            strokes,
        }
    }

    /// Scores the render of `mesh` in `camera`'s view, `size` pixels square.
    pub fn score(
        &self,
        mesh: &QuantizedMesh,
        camera: &Camera,
        size: u32,
    ) -> Result<SketchMatch, PipelineError> {
        let render = grid_render(mesh, camera, size)?;
        let chamfer_1e3 = self
            .distance
            .chamfer_1e3(&SketchDistance::new(&render.edges));
        let precision = render
            .edges
            .fraction_near(&self.strokes, STROKE_TOLERANCE_PX)?;
        let recall = self
            .strokes
            .fraction_near(&render.edges, STROKE_TOLERANCE_PX)?;
        let silhouette_iou = silhouette_iou(&self.silhouette, &render.coverage)?;
        Ok(SketchMatch {
            chamfer_1e3,
            precision,
            recall,
            silhouette_iou,
        })
    }
}

/// How the candidates of one request are ranked against its sketch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rerank {
    /// The lowest stroke Chamfer ([`SketchMatch::chamfer_1e3`]).
    StrokeChamfer,
    /// The highest silhouette IoU, ties to the lower stroke Chamfer.
    Silhouette,
    /// The highest stroke F-score ([`SketchMatch::f_score`]), ties to the lower stroke Chamfer.
    FScore,
    /// The lowest sum of the candidate's rank by stroke Chamfer and its rank by silhouette IoU
    /// among the request's candidates, ties to the lower stroke Chamfer: both measures count,
    /// whatever their scales.
    ChamferSilhouette,
}

impl Rerank {
    /// Every rule, in the order reports list them.
    pub const ALL: [Rerank; 4] = [
        Rerank::StrokeChamfer,
        Rerank::Silhouette,
        Rerank::FScore,
        Rerank::ChamferSilhouette,
    ];

    /// The rule's name, as the CLI and reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            Rerank::StrokeChamfer => "stroke-chamfer",
            Rerank::Silhouette => "silhouette",
            Rerank::FScore => "f-score",
            Rerank::ChamferSilhouette => "chamfer-silhouette",
        }
    }

    /// The rule named `name` (see [`Self::name`]).
    pub fn from_name(name: &str) -> Option<Rerank> {
        Rerank::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The index of the best candidate among `scores` (`None` entries are invalid candidates
    /// and never chosen); `None` when no candidate is valid. Ties go to the lower index, so
    /// the choice is deterministic.
    pub fn choose(self, scores: &[Option<SketchMatch>]) -> Option<usize> {
        let valid: Vec<(usize, SketchMatch)> = scores
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.map(|s| (i, s)))
            .collect();
        let key: Vec<(f64, f64)> = match self {
            Rerank::StrokeChamfer => valid.iter().map(|(_, s)| (s.chamfer_1e3, 0.0)).collect(),
            Rerank::Silhouette => valid
                .iter()
                .map(|(_, s)| (-s.silhouette_iou, s.chamfer_1e3))
                .collect(),
            Rerank::FScore => valid
                .iter()
                .map(|(_, s)| (-s.f_score(), s.chamfer_1e3))
                .collect(),
            Rerank::ChamferSilhouette => {
                let by_cd = average_ranks(valid.iter().map(|(_, s)| s.chamfer_1e3));
                let by_iou = average_ranks(valid.iter().map(|(_, s)| -s.silhouette_iou));
                valid
                    .iter()
                    .enumerate()
                    .map(|(j, (_, s))| (by_cd[j] + by_iou[j], s.chamfer_1e3))
                    .collect()
            }
        };
        valid
            .iter()
            .zip(&key)
            .min_by(|(a, ka), (b, kb)| {
                ka.0.total_cmp(&kb.0)
                    .then(ka.1.total_cmp(&kb.1))
                    .then(a.0.cmp(&b.0))
            })
            .map(|((i, _), _)| *i)
    }
}

impl std::fmt::Display for Rerank {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Ranks (0 = smallest) of `values`, tied values sharing their mean rank.
pub fn average_ranks(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let v: Vec<f64> = values.collect();
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0;
        for &k in &order[i..=j] {
            out[k] = mean;
        }
        i = j + 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(
        chamfer_1e3: f64,
        precision: f64,
        recall: f64,
        silhouette_iou: f64,
    ) -> Option<SketchMatch> {
        Some(SketchMatch {
            chamfer_1e3,
            precision,
            recall,
            silhouette_iou,
        })
    }

    #[test]
    fn each_rule_picks_its_best_and_skips_invalid_candidates() {
        let scores = [
            None,
            m(10.0, 0.5, 0.5, 0.60),
            m(12.0, 0.9, 0.8, 0.70),
            m(11.0, 0.4, 0.4, 0.90),
        ];
        assert_eq!(Rerank::StrokeChamfer.choose(&scores), Some(1));
        assert_eq!(Rerank::Silhouette.choose(&scores), Some(3));
        assert_eq!(Rerank::FScore.choose(&scores), Some(2));
        // Ranks by CD 0,2,1 and by IoU 2,1,0: sums 2,3,1.
        assert_eq!(Rerank::ChamferSilhouette.choose(&scores), Some(3));
        assert_eq!(Rerank::Silhouette.choose(&[None, None]), None);
        assert_eq!(Rerank::StrokeChamfer.choose(&[]), None);
    }

    #[test]
    fn ties_go_to_the_lower_chamfer_then_the_lower_index() {
        let scores = [
            m(5.0, 1.0, 1.0, 0.5),
            m(4.0, 1.0, 1.0, 0.5),
            m(4.0, 1.0, 1.0, 0.5),
        ];
        for rule in Rerank::ALL {
            assert_eq!(rule.choose(&scores), Some(1), "{rule}");
        }
    }

    #[test]
    fn names_round_trip() {
        for rule in Rerank::ALL {
            assert_eq!(Rerank::from_name(rule.name()), Some(rule));
        }
        assert_eq!(Rerank::from_name("best"), None);
        assert_eq!(
            average_ranks([3.0, 1.0, 3.0, 2.0].into_iter()),
            vec![2.5, 0.0, 2.5, 1.0]
        );
    }
}

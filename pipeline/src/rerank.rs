//! Reranking: how a candidate's render matches the input sketch, with the candidate's own
//! edge counts and its 3D distance to the shape prior's neighbours ([`SketchMatch`]), and the
//! rules that choose one candidate by it ([`Rerank`]), among them a linear score fitted on
//! candidate pools ([`learned_score`]).
//!
//! The shipped rule is the neighbours' ([`Rerank::Neighbours`]): on the validation split it
//! keeps a candidate within 1 of the oracle of the same candidates, where the stroke Chamfer,
//! the best of the render-only rules and its fallback, is 20 farther (docs/performance.md). The
//! other rules stay so that every evaluation compares them on its own candidates
//! (`meshpad eval`'s `rerank` section).

use meshpad_mesh::metrics::edge_stats;
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::distance::SketchDistance;
use meshpad_sketch::silhouette::{fill_silhouette, silhouette_iou, SILHOUETTE_CLOSE_PX};
use meshpad_sketch::{Bitmap, Camera};
use serde::Serialize;

use crate::error::PipelineError;
use crate::prior::{neighbour_cd_1e3, Neighbours};
use crate::render::grid_render;

/// How far (Chebyshev pixels at the model's image size) a stroke pixel may lie from an edge
/// of the render and still count as drawn by it, for stroke precision and recall.
pub const STROKE_TOLERANCE_PX: u32 = 2;

/// How a candidate's render in the job's view matches the input strokes (all strokes, kept
/// and new), and the edge counts of the mesh scored (kept and generated faces): the scores
/// every [`Rerank`] rule reads, all known at request time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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
    /// Faces of the mesh scored.
    pub faces: usize,
    /// Fraction of its distinct edges used by one face only
    /// ([`meshpad_mesh::metrics::EdgeStats::boundary_ratio`]).
    pub boundary_edge_ratio: f64,
    /// Its edges shared by more than two faces.
    pub non_manifold_edges: usize,
    /// Mean 3D Chamfer x1e-3 to the job's neighbours, the prior's shapes nearest to the sketch
    /// ([`crate::prior::neighbour_cd_1e3`]); `None` when the job has none.
    pub neighbour_cd_1e3: Option<f64>,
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

    /// Scores the render of `mesh` in `camera`'s view, `size` pixels square, and its distance
    /// to `neighbours` in 3D.
    pub fn score(
        &self,
        mesh: &QuantizedMesh,
        camera: &Camera,
        size: u32,
        neighbours: &Neighbours,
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
        let edges = edge_stats(mesh);
        Ok(SketchMatch {
            chamfer_1e3,
            precision,
            recall,
            silhouette_iou,
            faces: mesh.faces().len(),
            boundary_edge_ratio: edges.boundary_ratio(),
            non_manifold_edges: edges.non_manifold_edges,
            neighbour_cd_1e3: neighbour_cd_1e3(mesh, neighbours),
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
    /// The highest [`learned_score`], a linear score fitted on candidate pools to prefer the
    /// candidate closest to the target in 3D; ties to the lower stroke Chamfer.
    Learned,
    /// The lowest mean 3D Chamfer to the prior's shapes nearest to the sketch
    /// ([`SketchMatch::neighbour_cd_1e3`], [`crate::prior`]); ties, and jobs without
    /// neighbours, to the lower stroke Chamfer.
    Neighbours,
}

impl Rerank {
    /// Every rule, in the order reports list them.
    pub const ALL: [Rerank; 6] = [
        Rerank::StrokeChamfer,
        Rerank::Silhouette,
        Rerank::FScore,
        Rerank::ChamferSilhouette,
        Rerank::Learned,
        Rerank::Neighbours,
    ];

    /// Whether the rule reads the jobs' neighbours (the shape prior).
    pub fn uses_prior(self) -> bool {
        self == Rerank::Neighbours
    }

    /// The rule's name, as the CLI and reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            Rerank::StrokeChamfer => "stroke-chamfer",
            Rerank::Silhouette => "silhouette",
            Rerank::FScore => "f-score",
            Rerank::ChamferSilhouette => "chamfer-silhouette",
            Rerank::Learned => "learned",
            Rerank::Neighbours => "neighbours",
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
            Rerank::Learned => valid
                .iter()
                .map(|(_, s)| (-learned_score(s), s.chamfer_1e3))
                .collect(),
            Rerank::Neighbours => valid
                .iter()
                .map(|(_, s)| (s.neighbour_cd_1e3.unwrap_or(f64::INFINITY), s.chamfer_1e3))
                .collect(),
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

/// The features [`learned_score`] reads, in the order of its constants.
pub const LEARNED_FEATURES: [&str; 9] = [
    "chamfer_1e3",
    "ln_chamfer",
    "precision",
    "recall",
    "silhouette_iou",
    "f_score",
    "ln_faces",
    "boundary_edge_ratio",
    "ln_non_manifold",
];

// Fitted by `python3 training/pool/fit_rerank.py POOL.jsonl` (defaults: generation-from-scratch
// items, the listwise expected-CD loss, the L2 penalty 0.001 chosen by 5-fold cross-validation
// over items) on the first 376 items of the shipped models' pool (`meshpad pool`, training
// seed 1, 8 candidates, shipped settings): 253 items with two or more valid candidates. Held
// out in that cross-validation the rule's choices had a mean 3D CD of 78.25 against 79.88 for
// the stroke Chamfer (paired difference -1.63, bootstrap 95% [-3.93, +0.60]).

/// What [`learned_score`] subtracts from each feature before scaling (the pool's means).
pub const LEARNED_MEAN: [f64; 9] = [
    46.5713, 3.69727, 0.48543, 0.411324, 0.343238, 0.415361, 4.71307, 0.66354, 2.49707,
];
/// What it divides each centred feature by (the pool's standard deviations).
pub const LEARNED_SCALE: [f64; 9] = [
    50.0939, 0.544542, 0.226065, 0.202377, 0.215092, 0.183323, 0.734288, 0.0502798, 0.944764,
];
/// The weight of each standardised feature.
pub const LEARNED_WEIGHTS: [f64; 9] = [
    -0.925959, -2.57747, 1.24047, 0.167696, 2.0175, 1.06789, 0.30865, -0.805848, -0.167897,
];

/// The features of [`LEARNED_FEATURES`] for one candidate.
pub fn learned_features(s: &SketchMatch) -> [f64; 9] {
    [
        s.chamfer_1e3,
        (1.0 + s.chamfer_1e3).ln(),
        s.precision,
        s.recall,
        s.silhouette_iou,
        s.f_score(),
        (1.0 + s.faces as f64).ln(),
        s.boundary_edge_ratio,
        (1.0 + s.non_manifold_edges as f64).ln(),
    ]
}

/// The learned preference for a candidate (higher is better): a weighted sum of its
/// standardised [`learned_features`]. Only differences between a request's candidates
/// matter, so the score has no offset.
pub fn learned_score(s: &SketchMatch) -> f64 {
    learned_features(s)
        .iter()
        .zip(LEARNED_MEAN.iter().zip(&LEARNED_SCALE))
        .zip(&LEARNED_WEIGHTS)
        .map(|((f, (m, sc)), w)| w * (f - m) / sc)
        .sum()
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
            faces: 20,
            boundary_edge_ratio: 0.2,
            non_manifold_edges: 0,
            neighbour_cd_1e3: None,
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
        // Without neighbours the prior's rule is the stroke Chamfer's; with them it takes the
        // candidate nearest them.
        assert_eq!(Rerank::Neighbours.choose(&scores), Some(1));
        let mut near = scores;
        near[3].as_mut().unwrap().neighbour_cd_1e3 = Some(3.0);
        near[2].as_mut().unwrap().neighbour_cd_1e3 = Some(2.0);
        assert_eq!(Rerank::Neighbours.choose(&near), Some(2));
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
    fn the_learned_rule_picks_the_highest_score_from_request_time_features() {
        let mut scores = vec![None];
        for (i, (cd, iou)) in [(40.0, 0.3), (12.0, 0.8), (25.0, 0.6), (90.0, 0.1)]
            .into_iter()
            .enumerate()
        {
            let mut s = m(cd, 0.4 + 0.1 * i as f64, 0.7 - 0.1 * i as f64, iou).unwrap();
            s.faces = 30 + 50 * i;
            s.boundary_edge_ratio = 0.1 * i as f64;
            s.non_manifold_edges = i;
            scores.push(Some(s));
        }
        let best = (1..scores.len())
            .max_by(|&a, &b| {
                learned_score(&scores[a].unwrap()).total_cmp(&learned_score(&scores[b].unwrap()))
            })
            .unwrap();
        assert_eq!(Rerank::Learned.choose(&scores), Some(best));
        // The score is the documented weighted sum of standardised features.
        let s = scores[2].unwrap();
        let f = learned_features(&s);
        let by_hand: f64 = (0..LEARNED_FEATURES.len())
            .map(|k| LEARNED_WEIGHTS[k] * (f[k] - LEARNED_MEAN[k]) / LEARNED_SCALE[k])
            .sum();
        assert!((learned_score(&s) - by_hand).abs() < 1e-12);
        assert!((f[1] - 13.0f64.ln()).abs() < 1e-12 && (f[6] - 81.0f64.ln()).abs() < 1e-12);
        assert!(LEARNED_SCALE.iter().all(|&v| v > 0.0));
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

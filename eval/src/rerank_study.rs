//! How well each reranking rule ([`Rerank`]) picks the candidate closest to the target in 3D,
//! measured on the candidates of one generation run.
//!
//! Candidate `i` of a request has the same seed whatever the candidate count
//! (`meshpad_pipeline::settings::candidate_seed`), so the first `n` candidates of a run with
//! `N >= n` are exactly what a run with `n` candidates samples: one run measures every rule at
//! every count up to `N`, and the oracle (the candidate with the lowest 3D Chamfer) bounds
//! what any rule could gain.

use meshpad_pipeline::rerank::average_ranks;
use meshpad_pipeline::{Rerank, SketchMatch};
use serde::Serialize;

use crate::metrics::Mean;

/// One candidate of one sample: what the rules read and the 3D truth they are judged by.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CandidateRecord {
    /// 3D Chamfer x1e-3 to the target; `None` for an invalid candidate.
    pub cd_1e3: Option<f64>,
    /// Faces generated (0 when invalid).
    pub faces: usize,
    /// 2D stroke Chamfer x1e-3 against the input sketch.
    pub sketch_cd_1e3: Option<f64>,
    /// Stroke precision (render edges near a stroke).
    pub stroke_precision: Option<f64>,
    /// Stroke recall (strokes near a render edge).
    pub stroke_recall: Option<f64>,
    /// Silhouette IoU of the sketch's enclosed region and the render's coverage.
    pub silhouette_iou: Option<f64>,
    /// Faces of the mesh scored against the sketch (kept and generated).
    pub scored_faces: Option<usize>,
    /// Fraction of the scored mesh's edges used by one face only.
    pub boundary_edge_ratio: Option<f64>,
    /// The scored mesh's edges shared by more than two faces.
    pub non_manifold_edges: Option<usize>,
    /// Mean 3D Chamfer x1e-3 to the shape prior's neighbours of the sample (`None` without
    /// them), what [`Rerank::Neighbours`] reads.
    pub neighbour_cd_1e3: Option<f64>,
    /// Tokens decoded (of a dropped candidate, until it was dropped).
    pub tokens: usize,
    /// Dropped unfinished: the request had enough finished candidates first (spare seeds).
    pub dropped: bool,
    /// Decode steps it took part in.
    pub steps: usize,
}

impl CandidateRecord {
    /// The record of a candidate with 3D Chamfer `cd_1e3`, `faces` faces and sketch scores
    /// `sketch` (`None`: invalid).
    pub fn new(cd_1e3: Option<f64>, faces: usize, sketch: Option<SketchMatch>) -> Self {
        CandidateRecord {
            cd_1e3,
            faces,
            sketch_cd_1e3: sketch.map(|s| s.chamfer_1e3),
            stroke_precision: sketch.map(|s| s.precision),
            stroke_recall: sketch.map(|s| s.recall),
            silhouette_iou: sketch.map(|s| s.silhouette_iou),
            scored_faces: sketch.map(|s| s.faces),
            boundary_edge_ratio: sketch.map(|s| s.boundary_edge_ratio),
            non_manifold_edges: sketch.map(|s| s.non_manifold_edges),
            neighbour_cd_1e3: sketch.and_then(|s| s.neighbour_cd_1e3),
            tokens: 0,
            dropped: false,
            steps: 0,
        }
    }

    /// The same record with what decoding it took: `tokens` in `steps`, and whether it was
    /// dropped.
    pub fn decoded(self, tokens: usize, steps: usize, dropped: bool) -> Self {
        CandidateRecord {
            tokens,
            steps,
            dropped,
            ..self
        }
    }

    fn sketch(&self) -> Option<SketchMatch> {
        Some(SketchMatch {
            chamfer_1e3: self.sketch_cd_1e3?,
            precision: self.stroke_precision?,
            recall: self.stroke_recall?,
            silhouette_iou: self.silhouette_iou?,
            faces: self.scored_faces?,
            boundary_edge_ratio: self.boundary_edge_ratio?,
            non_manifold_edges: self.non_manifold_edges?,
            neighbour_cd_1e3: self.neighbour_cd_1e3,
        })
    }
}

/// One rule at one candidate count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuleAtCount {
    /// Candidates ranked (the first `candidates` of the run).
    pub candidates: usize,
    /// Mean 3D Chamfer x1e-3 of the chosen candidates.
    pub cd_1e3: Option<f64>,
    /// Samples where the chosen candidate is worse in 3D than candidate 0.
    pub worse_than_first: usize,
    /// Samples where it is better.
    pub better_than_first: usize,
}

/// One rule at every candidate count.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuleFigures {
    /// The rule's name ([`Rerank::name`]).
    pub rule: String,
    /// Whether the shipped settings use it.
    pub shipped: bool,
    /// Mean over samples (with at least three valid candidates) of the Spearman correlation
    /// between the rule's preference and 3D quality among the sample's candidates: 1 ranks
    /// them exactly as 3D Chamfer does, 0 is chance.
    pub spearman_with_3d: Option<f64>,
    /// At 1, 2, 4, ... candidates, up to the run's count.
    pub by_count: Vec<RuleAtCount>,
}

/// The study: every rule, and the oracle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RerankStudy {
    /// Candidates per sample in the run.
    pub candidates: usize,
    /// Mean 3D Chamfer x1e-3 of the best candidate by 3D Chamfer itself, at every count (the
    /// bound on what reranking can reach).
    pub oracle: Vec<RuleAtCount>,
    /// Every rule.
    pub rules: Vec<RuleFigures>,
}

/// The counts the study reports: powers of two below `n`, then `n`.
fn counts(n: usize) -> Vec<usize> {
    let mut c: Vec<usize> = std::iter::successors(Some(1usize), |&k| Some(k * 2))
        .take_while(|&k| k < n)
        .collect();
    if n > 0 {
        c.push(n);
    }
    c
}

/// The study of `samples` (each sample's candidates in seed order), with `shipped` the rule the
/// shipped settings use.
pub fn study(samples: &[Vec<CandidateRecord>], shipped: Rerank) -> RerankStudy {
    let n = samples.iter().map(Vec::len).max().unwrap_or(0);
    let at = |k: usize, pick: &dyn Fn(&[CandidateRecord]) -> Option<usize>| {
        let mut mean = Mean::default();
        let (mut worse, mut better) = (0, 0);
        for s in samples {
            let s = &s[..k.min(s.len())];
            let chosen = pick(s).and_then(|i| s[i].cd_1e3);
            mean.push(chosen);
            if let (Some(c), Some(first)) = (chosen, s.first().and_then(|c| c.cd_1e3)) {
                worse += usize::from(c > first);
                better += usize::from(c < first);
            }
        }
        RuleAtCount {
            candidates: k,
            cd_1e3: mean.mean(),
            worse_than_first: worse,
            better_than_first: better,
        }
    };
    let oracle_pick = |s: &[CandidateRecord]| {
        s.iter()
            .enumerate()
            .filter_map(|(i, c)| c.cd_1e3.map(|d| (i, d)))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .map(|(i, _)| i)
    };
    let oracle = counts(n).into_iter().map(|k| at(k, &oracle_pick)).collect();
    let rules = Rerank::ALL
        .into_iter()
        .map(|rule| {
            let pick = |s: &[CandidateRecord]| {
                rule.choose(&s.iter().map(CandidateRecord::sketch).collect::<Vec<_>>())
            };
            RuleFigures {
                rule: rule.name().to_owned(),
                shipped: rule == shipped,
                spearman_with_3d: spearman_mean(samples, rule),
                by_count: counts(n).into_iter().map(|k| at(k, &pick)).collect(),
            }
        })
        .collect();
    RerankStudy {
        candidates: n,
        oracle,
        rules,
    }
}

/// The rule's preference order among a sample's valid candidates: position `j` of the result
/// is how many candidates the rule prefers to valid candidate `j` (0 = its choice), found by
/// repeatedly choosing and removing the best.
fn preference_ranks(rule: Rerank, scores: &[SketchMatch]) -> Vec<f64> {
    let mut left: Vec<Option<SketchMatch>> = scores.iter().copied().map(Some).collect();
    let mut rank = vec![0.0; scores.len()];
    for r in 0..scores.len() {
        let Some(i) = rule.choose(&left) else { break };
        rank[i] = r as f64;
        left[i] = None;
    }
    rank
}

fn spearman_mean(samples: &[Vec<CandidateRecord>], rule: Rerank) -> Option<f64> {
    let mut mean = Mean::default();
    for s in samples {
        let valid: Vec<(SketchMatch, f64)> = s
            .iter()
            .filter_map(|c| Some((c.sketch()?, c.cd_1e3?)))
            .collect();
        if valid.len() < 3 {
            continue;
        }
        let scores: Vec<SketchMatch> = valid.iter().map(|v| v.0).collect();
        let pref = preference_ranks(rule, &scores);
        let truth = average_ranks(valid.iter().map(|v| v.1));
        mean.push(pearson(&pref, &truth));
    }
    mean.mean()
}

/// Pearson correlation; `None` when either side is constant.
fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(cd: f64, chamfer: f64, iou: f64) -> CandidateRecord {
        CandidateRecord::new(
            Some(cd),
            10,
            Some(SketchMatch {
                chamfer_1e3: chamfer,
                precision: 0.5,
                recall: 0.5,
                silhouette_iou: iou,
                faces: 10,
                boundary_edge_ratio: 0.1,
                non_manifold_edges: 0,
                neighbour_cd_1e3: None,
            }),
        )
    }

    #[test]
    fn rules_oracle_and_counts_on_hand_made_candidates() {
        // Sample 0: the stroke Chamfer prefers candidate 1 (3D 30), the silhouette candidate 2
        // (3D 10). Sample 1: both prefer candidate 0.
        let samples = vec![
            vec![
                rec(20.0, 5.0, 0.5),
                rec(30.0, 4.0, 0.4),
                rec(10.0, 6.0, 0.9),
            ],
            vec![
                rec(8.0, 1.0, 0.9),
                rec(9.0, 2.0, 0.8),
                CandidateRecord::new(None, 0, None),
            ],
        ];
        let s = study(&samples, Rerank::StrokeChamfer);
        assert_eq!(s.candidates, 3);
        let ks: Vec<usize> = s.oracle.iter().map(|r| r.candidates).collect();
        assert_eq!(ks, vec![1, 2, 3]);
        assert_eq!(s.oracle[2].cd_1e3, Some((10.0 + 8.0) / 2.0));
        let rule = |name: &str| s.rules.iter().find(|r| r.rule == name).unwrap();
        let chamfer = rule("stroke-chamfer");
        assert!(chamfer.shipped && !rule("silhouette").shipped);
        assert_eq!(chamfer.by_count[2].cd_1e3, Some((30.0 + 8.0) / 2.0));
        assert_eq!(chamfer.by_count[2].worse_than_first, 1);
        assert_eq!(chamfer.by_count[0].cd_1e3, Some((20.0 + 8.0) / 2.0));
        let sil = rule("silhouette");
        assert_eq!(sil.by_count[2].cd_1e3, Some((10.0 + 8.0) / 2.0));
        assert_eq!(sil.by_count[2].better_than_first, 1);
        // Sample 0 alone has three valid candidates: silhouette order 2,0,1 is 3D's exactly;
        // the stroke Chamfer's 1,0,2 is its reverse.
        assert!((sil.spearman_with_3d.unwrap() - 1.0).abs() < 1e-12);
        assert!((chamfer.spearman_with_3d.unwrap() + 1.0).abs() < 1e-12);
    }

    #[test]
    fn counts_are_powers_of_two_then_the_total() {
        assert_eq!(counts(8), vec![1, 2, 4, 8]);
        assert_eq!(counts(12), vec![1, 2, 4, 8, 12]);
        assert_eq!(counts(1), vec![1]);
        assert!(counts(0).is_empty());
    }
}

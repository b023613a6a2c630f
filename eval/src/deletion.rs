//! The deletion figures: the deletion model runs once per editing sample and every rule asked
//! for ([`meshpad_engine::DeletionRule`]) decides on the same probabilities, so rules compare
//! paired, sample by sample.
//!
//! Ground truth, per sample (`M`, `M_r` and the labels of [`EditSample`]):
//! - a vertex is truly deleted when it is a vertex of an `M_r` face (the training labels);
//! - a face is truly deleted when it is an `M_r` face. The crop keeps every face with a vertex
//!   in the kept volume, so a kept face that touches `M_r` stays in the ground truth; paper
//!   eq. 1 applied to the true vertices would remove it too, and [`RuleFigures::face_eq1`]
//!   scores against that older truth for comparison with earlier reports;
//! - the *opened* edges of a deletion are the edges of the faces that remain which more than
//!   one face of `M` used and only one remaining face uses ([`opened_edges`]); the true
//!   deletion opens only the seam where `M_r` was cut off, and a deletion's *damage* is the
//!   opened edges the true deletion does not open;
//! - parts are [`Parts`] of `M` (faces joined through two-face edges: on the grid, the
//!   generators' primitives, which the data crate does not tag); a part is gone, kept or split
//!   by its faces, and part accuracy is the share of parts whose state the rule gets right.

use std::collections::HashSet;

use meshpad_data::sample::EditSample;
use meshpad_data::shard::LABEL_DELETE;
use meshpad_engine::{CancelToken, Decision, DeletionRule, RuleKind};
use meshpad_mesh::parts::{opened_edges, Parts};
use meshpad_mesh::{tokenizer, QuantizedMesh};
use meshpad_pipeline::{DeleteRequest, Deleter, LocalDeleter, PartRule};
use meshpad_sketch::Camera;
use serde::Serialize;

use crate::error::EvalError;
use crate::metrics::Confusion;

/// What the model said about one sample and what is true of it.
#[derive(Debug, Clone)]
pub struct Probed {
    /// The sample's index.
    pub index: u64,
    /// Its category's name.
    pub category: String,
    /// `M`.
    pub mesh: QuantizedMesh,
    /// Per vertex of `M`: the model's probability.
    pub vertex_prob: Vec<f32>,
    /// Per vertex of `M`: hidden in the view.
    pub vertex_hidden: Vec<bool>,
    /// Per vertex of `M`: a vertex of an `M_r` face.
    pub truth_vertex: Vec<bool>,
    /// Per face of `M`: an `M_r` face.
    pub truth_face: Vec<bool>,
    /// Per face of `M`: eq. 1 on the true vertices.
    pub truth_face_eq1: Vec<bool>,
    /// The edges the true deletion opens.
    pub truth_opened: HashSet<(u32, u32)>,
    /// The parts of `M`.
    pub parts: Parts,
}

/// A part's state under a deletion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PartState {
    Gone,
    Kept,
    Split,
}

fn part_states(parts: &Parts, face_deleted: &[bool]) -> Vec<PartState> {
    parts
        .faces_by_part()
        .iter()
        .map(|faces| {
            let gone = faces.iter().filter(|&&f| face_deleted[f]).count();
            if gone == faces.len() {
                PartState::Gone
            } else if gone == 0 {
                PartState::Kept
            } else {
                PartState::Split
            }
        })
        .collect()
}

fn face_key(mesh: &QuantizedMesh, f: &[u32; 3]) -> [[u8; 3]; 3] {
    let mut k = f.map(|v| mesh.vertices()[v as usize]);
    k.sort_unstable();
    k
}

/// Runs the deletion model on sample `s` (its own view and clean strokes) through the product's
/// deleter, and works out the ground truth.
pub fn probe(
    deleter: &LocalDeleter<meshpad_engine::CpuBackend>,
    s: &EditSample,
    cancel: &CancelToken,
) -> Result<Probed, EvalError> {
    let mesh = &s.mesh;
    let tokens = tokenizer::tokenize(mesh);
    // The sample's own camera: the model's view input and the projection of the vertex
    // features (engine/MODEL_SPEC.md sections 2.3-2.4).
    let camera = Camera::new(s.azimuth_deg, s.elevation_deg)?;
    let d = deleter
        .delete(
            &DeleteRequest {
                mesh,
                strokes: &s.strokes,
                camera,
                rule: RuleKind::Vertex,
            },
            cancel,
        )
        .map_err(meshpad_pipeline::PipelineError::Deletion)?;
    let mut truth_vertex = vec![false; mesh.vertices().len()];
    for (v, &label) in tokens.vertex_of_token.iter().zip(&s.del_labels) {
        if let Some(slot) = v.and_then(|v| truth_vertex.get_mut(v as usize)) {
            *slot |= label == LABEL_DELETE;
        }
    }
    let edited: HashSet<[[u8; 3]; 3]> = s
        .edited
        .faces()
        .iter()
        .map(|f| face_key(&s.edited, f))
        .collect();
    let truth_face: Vec<bool> = mesh
        .faces()
        .iter()
        .map(|f| edited.contains(&face_key(mesh, f)))
        .collect();
    let truth_face_eq1 = mesh
        .faces()
        .iter()
        .map(|f| f.iter().any(|&v| truth_vertex[v as usize]))
        .collect();
    let truth_opened = opened_edges(mesh.faces(), &truth_face)
        .into_iter()
        .collect();
    Ok(Probed {
        index: s.index,
        category: s.category.name().to_owned(),
        parts: Parts::of_faces(mesh.faces()),
        mesh: mesh.clone(),
        vertex_prob: d.vertex_prob,
        vertex_hidden: d.vertex_hidden,
        truth_vertex,
        truth_face,
        truth_face_eq1,
        truth_opened,
    })
}

/// One rule's figures on one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SampleScore {
    /// Deleted vertices against the true ones.
    pub vertex: Confusion,
    /// Deleted faces against the `M_r` faces.
    pub face: Confusion,
    /// Deleted faces against eq. 1 on the true vertices.
    pub face_eq1: Confusion,
    /// Edges the deletion opens in the faces that remain.
    pub opened: usize,
    /// Of those, the ones the true deletion does not open (damage).
    pub damage: usize,
    /// Parts whose state (gone, kept, split) matches the truth's.
    pub parts_correct: usize,
    /// Parts of `M`.
    pub parts: usize,
}

/// Scores `rule` on a probed sample.
pub fn score(p: &Probed, rule: &DeletionRule) -> SampleScore {
    let Decision {
        vertex_deleted,
        face_deleted,
    } = rule.decide(&p.mesh, &p.vertex_prob, &p.vertex_hidden);
    let opened = opened_edges(p.mesh.faces(), &face_deleted);
    let damage = opened
        .iter()
        .filter(|e| !p.truth_opened.contains(e))
        .count();
    let truth_parts = part_states(&p.parts, &p.truth_face);
    let parts_correct = part_states(&p.parts, &face_deleted)
        .iter()
        .zip(&truth_parts)
        .filter(|(a, b)| a == b)
        .count();
    SampleScore {
        vertex: Confusion::from_labels(&vertex_deleted, &p.truth_vertex),
        face: Confusion::from_labels(&face_deleted, &p.truth_face),
        face_eq1: Confusion::from_labels(&face_deleted, &p.truth_face_eq1),
        opened: opened.len(),
        damage,
        parts_correct,
        parts: p.parts.count,
    }
}

/// One rule's figures over a set of samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RuleFigures {
    /// The rule and its parameters.
    pub rule: DeletionRule,
    /// Samples pooled.
    pub samples: usize,
    /// Vertex precision, recall and F1 (pooled).
    pub vertex_precision: f64,
    /// See `vertex_precision`.
    pub vertex_recall: f64,
    /// See `vertex_precision`.
    pub vertex_f1: f64,
    /// Face precision, recall and F1 against the `M_r` faces (pooled).
    pub face_precision: f64,
    /// See `face_precision`.
    pub face_recall: f64,
    /// See `face_precision`.
    pub face_f1: f64,
    /// Face F1 against eq. 1 on the true vertices (the older reports' face truth).
    pub face_f1_eq1: f64,
    /// Mean per sample of the edges opened in the faces that remain.
    pub opened_edges_mean: f64,
    /// Mean per sample of the opened edges the true deletion does not open.
    pub damage_edges_mean: f64,
    /// Share of parts whose state the rule gets right (pooled over samples).
    pub part_accuracy: f64,
    /// Samples with vertex F1 below 0.5.
    pub samples_vertex_f1_below_half: usize,
}

impl RuleFigures {
    /// Pools the per-sample scores of `rule`.
    pub fn pool(rule: DeletionRule, scores: &[SampleScore]) -> RuleFigures {
        let (mut v, mut f, mut e) = (
            Confusion::default(),
            Confusion::default(),
            Confusion::default(),
        );
        let (mut opened, mut damage, mut correct, mut parts) = (0usize, 0usize, 0usize, 0usize);
        for s in scores {
            v.merge(&s.vertex);
            f.merge(&s.face);
            e.merge(&s.face_eq1);
            opened += s.opened;
            damage += s.damage;
            correct += s.parts_correct;
            parts += s.parts;
        }
        let n = scores.len().max(1) as f64;
        RuleFigures {
            rule,
            samples: scores.len(),
            vertex_precision: v.precision(),
            vertex_recall: v.recall(),
            vertex_f1: v.f1(),
            face_precision: f.precision(),
            face_recall: f.recall(),
            face_f1: f.f1(),
            face_f1_eq1: e.f1(),
            opened_edges_mean: opened as f64 / n,
            damage_edges_mean: damage as f64 / n,
            part_accuracy: if parts == 0 {
                1.0
            } else {
                correct as f64 / parts as f64
            },
            samples_vertex_f1_below_half: scores.iter().filter(|s| s.vertex.f1() < 0.5).count(),
        }
    }
}

/// One sample's figures under each rule of a [`Study`], in the study's rule order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleFigures {
    /// The sample's index.
    pub index: u64,
    /// Its category.
    pub category: String,
    /// Per rule: vertex F1.
    pub vertex_f1: Vec<f64>,
    /// Per rule: face F1 (against the `M_r` faces).
    pub face_f1: Vec<f64>,
    /// Per rule: edges opened in the faces that remain.
    pub opened_edges: Vec<usize>,
    /// Per rule: opened edges the true deletion does not open.
    pub damage_edges: Vec<usize>,
}

/// Every rule on every probed sample.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Study {
    /// Per rule, pooled.
    pub rules: Vec<RuleFigures>,
    /// Per sample.
    pub per_sample: Vec<SampleFigures>,
}

/// Scores each of `rules` on each of `probed`.
pub fn study(probed: &[Probed], rules: &[DeletionRule]) -> (Study, Vec<Vec<SampleScore>>) {
    let scores: Vec<Vec<SampleScore>> = rules
        .iter()
        .map(|r| probed.iter().map(|p| score(p, r)).collect())
        .collect();
    let figures = rules
        .iter()
        .zip(&scores)
        .map(|(r, s)| RuleFigures::pool(*r, s))
        .collect();
    let per_sample = probed
        .iter()
        .enumerate()
        .map(|(i, p)| SampleFigures {
            index: p.index,
            category: p.category.clone(),
            vertex_f1: scores.iter().map(|s| s[i].vertex.f1()).collect(),
            face_f1: scores.iter().map(|s| s[i].face.f1()).collect(),
            opened_edges: scores.iter().map(|s| s[i].opened).collect(),
            damage_edges: scores.iter().map(|s| s[i].damage).collect(),
        })
        .collect();
    (
        Study {
            rules: figures,
            per_sample,
        },
        scores,
    )
}

/// The part rules a tuning sweep tries: thresholds, hidden weights, whole-part shares and face
/// votes around the shipped ones.
pub fn sweep_rules() -> Vec<DeletionRule> {
    let mut out = Vec::new();
    for threshold in [0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6] {
        for hidden_weight in [0.0, 0.25, 0.5, 1.0] {
            for whole in [0.6, 0.7, 0.8, 0.9, 1.0] {
                for face_votes in [1, 2, 3] {
                    out.push(DeletionRule::Part(PartRule {
                        threshold,
                        hidden_weight,
                        whole,
                        face_votes,
                    }));
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two separate quads; the truth deletes the second; the vertex rule at 0.5 on probabilities
    /// that mark the second quad and one vertex of the first.
    fn probed() -> Probed {
        let mesh = QuantizedMesh::from_grid(
            vec![
                [0, 0, 0],
                [10, 0, 0],
                [0, 10, 0],
                [10, 10, 0],
                [50, 0, 0],
                [60, 0, 0],
                [50, 10, 0],
                [60, 10, 0],
            ],
            vec![[0, 1, 2], [1, 3, 2], [4, 5, 6], [5, 7, 6]],
        )
        .unwrap();
        let far = |v: &[u8; 3]| v[0] >= 50;
        let truth_vertex: Vec<bool> = mesh.vertices().iter().map(far).collect();
        let truth_face: Vec<bool> = mesh
            .faces()
            .iter()
            .map(|f| far(&mesh.vertices()[f[0] as usize]))
            .collect();
        let vertex_prob = mesh
            .vertices()
            .iter()
            .map(|v| {
                if far(v) || *v == [10, 10, 0] {
                    0.9
                } else {
                    0.1
                }
            })
            .collect();
        Probed {
            index: 0,
            category: "test".into(),
            parts: Parts::of_faces(mesh.faces()),
            truth_opened: HashSet::new(),
            truth_face_eq1: truth_face.clone(),
            vertex_hidden: vec![false; 8],
            mesh,
            vertex_prob,
            truth_vertex,
            truth_face,
        }
    }

    #[test]
    fn damage_counts_edges_the_truth_does_not_open() {
        let p = probed();
        let s = score(&p, &DeletionRule::Vertex { threshold: 0.5 });
        // The stray vertex takes one face of the first quad: its shared edge opens.
        assert_eq!((s.opened, s.damage), (1, 1));
        assert_eq!(s.face.tp, 2);
        assert_eq!(s.face.fp, 1);
        assert_eq!((s.parts_correct, s.parts), (1, 2));
        let part = DeletionRule::Part(PartRule {
            threshold: 0.5,
            hidden_weight: 0.5,
            whole: 0.7,
            face_votes: 2,
        });
        let s = score(&p, &part);
        assert_eq!((s.opened, s.damage, s.face.fp, s.face.fn_), (0, 0, 0, 0));
        let (st, _) = study(&[p], &[DeletionRule::Vertex { threshold: 0.5 }, part]);
        assert_eq!(st.rules.len(), 2);
        assert_eq!(st.per_sample[0].damage_edges, vec![1, 0]);
        assert!(st.rules[1].face_f1 > st.rules[0].face_f1);
    }
}

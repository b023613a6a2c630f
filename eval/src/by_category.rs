//! The report's figures per category, from the per-sample records: a mean over a whole test
//! set hides a category the model cannot draw behind the ones it can.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::metrics::{Confusion, Mean};
use crate::report::{EditRecord, SampleRecord};

/// The figures of one category; the keys mean what the report's headline keys of the same
/// name mean, over this category's samples only.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct CategoryFigures {
    /// Generation-from-scratch samples.
    pub samples: usize,
    /// CD x1e-3 of the shipped settings (valid outputs).
    pub cd_1e3: Option<f64>,
    /// CD x1e-3 of candidate 0.
    pub cd_1e3_single: Option<f64>,
    /// CD x1e-3 without the speculator.
    pub cd_1e3_no_spec: Option<f64>,
    /// CD x1e-3 of the retrieval baseline.
    pub retrieval_cd_1e3: Option<f64>,
    /// Share of samples with a valid output.
    pub valid_fraction: f64,
    /// Sketch alignment of the shipped outputs.
    pub sketch_cd_1e3: Option<f64>,
    /// Editing samples evaluated by addition.
    pub addition_samples: usize,
    /// CD x1e-3 of the added part against `M_r`.
    pub addition_cd_1e3: Option<f64>,
    /// Editing samples the deletion figures pool.
    pub deletion_samples: usize,
    /// Deleted-vertex F1, pooled over the category's samples.
    pub deletion_vertex_f1: Option<f64>,
    /// Deleted-face F1, pooled likewise.
    pub deletion_face_f1: Option<f64>,
    /// The structural variant the novel test split holds out for this category (that split
    /// only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_out_variant: Option<String>,
}

/// Pooled deletion counts of one category: vertices, faces, samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeletionPool {
    /// Vertex confusion.
    pub vertex: Confusion,
    /// Face confusion.
    pub face: Confusion,
    /// Samples pooled.
    pub samples: usize,
}

/// Figures per category name, from the generation and addition records and the pooled
/// deletion counts. `variant` names a category's held-out variant, where there is one.
pub fn per_category(
    generation: &[SampleRecord],
    editing: &[EditRecord],
    deletion: &BTreeMap<String, DeletionPool>,
    variant: impl Fn(&str) -> Option<String>,
) -> BTreeMap<String, CategoryFigures> {
    #[derive(Default)]
    struct Acc {
        samples: usize,
        cd: Mean,
        single: Mean,
        no_spec: Mean,
        retrieval: Mean,
        sketch: Mean,
        additions: usize,
        addition: Mean,
    }
    let mut acc: BTreeMap<&str, Acc> = BTreeMap::new();
    for r in generation {
        let a = acc.entry(&r.category).or_default();
        a.samples += 1;
        a.cd.push(r.cd_1e3);
        a.single.push(r.cd_1e3_single);
        a.no_spec.push(r.cd_1e3_no_spec);
        a.retrieval.push(r.retrieval_cd_1e3);
        a.sketch.push(r.sketch_cd_1e3);
    }
    for r in editing {
        let a = acc.entry(&r.category).or_default();
        a.additions += 1;
        a.addition.push(r.addition_cd_1e3);
    }
    for name in deletion.keys() {
        acc.entry(name).or_default();
    }
    acc.into_iter()
        .map(|(name, a)| {
            let del = deletion.get(name);
            let figures = CategoryFigures {
                samples: a.samples,
                cd_1e3: a.cd.mean(),
                cd_1e3_single: a.single.mean(),
                cd_1e3_no_spec: a.no_spec.mean(),
                retrieval_cd_1e3: a.retrieval.mean(),
                valid_fraction: a.cd.valid_fraction(),
                sketch_cd_1e3: a.sketch.mean(),
                addition_samples: a.additions,
                addition_cd_1e3: a.addition.mean(),
                deletion_samples: del.map_or(0, |d| d.samples),
                deletion_vertex_f1: del.map(|d| d.vertex.f1()),
                deletion_face_f1: del.map(|d| d.face.f1()),
                held_out_variant: variant(name),
            };
            (name.to_owned(), figures)
        })
        .collect()
}

//! The shipped generation settings: one place that every operation of the pipeline (and so
//! `meshpad generate`, the services and the `cd_1e3` metric of `meshpad eval`) reads, so what
//! is measured is what is shipped.

use meshpad_engine::{PartRule, RuleKind, SamplingParams};
use serde::Serialize;

use crate::constraint::SketchHold;
use crate::error::PipelineError;
use crate::rerank::Rerank;
use crate::source::Sources;

/// The largest face budget a request may ask for (far above what fits the models' sequence).
pub const MAX_FACE_BUDGET: usize = 4096;

/// How a mesh is generated from a sketch: sampling, candidates and reranking.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GenerationSettings {
    /// Candidates sampled per request; the one whose render matches the input sketch best
    /// (2D Chamfer of edge maps, see [`meshpad_sketch::distance::SketchDistance`]) is returned. 1
    /// disables reranking.
    pub candidates: usize,
    /// Spare seeds sampled beyond `candidates` when there are several: at most `candidates`
    /// decode at once, a spare starts where a candidate finishes, and the request ends once
    /// `candidates` have finished (the rest are dropped). 0: the `candidates` seeds run to
    /// their ends. One candidate is a single sample and takes no spares.
    pub spare_candidates: usize,
    /// Sampling temperature (0: greedy, every candidate identical).
    pub temperature: f32,
    /// Top-k filter (0: off).
    pub top_k: usize,
    /// Nucleus filter (1: off).
    pub top_p: f32,
    /// Decode with the vertex-aligned speculator (one vertex per step) or one token per step.
    pub use_speculator: bool,
    /// The face budget: most faces per generated part.
    pub max_faces: usize,
    /// How the candidates are ranked against the sketch.
    pub rerank: Rerank,
    /// How decoding is held to the region the sketch encloses.
    pub hold: SketchHold,
    /// How the deletion model's vertex probabilities become deleted faces (the part rule's
    /// parameters: [`SHIPPED_PART_RULE`]). The part rule ships: on the val split it beat eq. 1
    /// in face F1 by +0.101 (paired, 95% interval +0.083..+0.118) and halved the edges a
    /// deletion wrongly opens, at a vertex F1 as good or better (+0.014, +0.000..+0.028).
    pub deletion_rule: RuleKind,
    /// Where a generation's candidates come from: the model, the library, or both reranked
    /// together.
    pub sources: Sources,
    /// Library items fitted to the sketch per generation (the nearest by the library's
    /// matching), the library's candidates.
    pub library_candidates: usize,
}

/// The part rule's parameters shipped with the deletion model, chosen on the val split (300
/// editing samples, 420 settings; docs/performance.md, "Deletion rules"): a vertex counts as
/// deleted above 0.3, hidden vertices weigh a quarter, a part goes or stays whole at 80%
/// agreement, and a face of a split part goes when all its own vertices are deleted (on the
/// crop-made ground truth an erased face has no kept vertex). The best setting by mean F1
/// decides parts whole only at 90% agreement, within 0.01 of this one in vertex and face F1;
/// 80% is the most eager setting that close, and erasing a part leaves fewer faces of it where
/// a few of its vertices sit by kept strokes (a backrest's foot on the seat).
pub const SHIPPED_PART_RULE: PartRule = PartRule {
    threshold: 0.3,
    hidden_weight: 0.25,
    whole: 0.8,
    face_votes: 3,
};

impl GenerationSettings {
    /// The settings shipped with the models. The lead tunes these after training; everything
    /// else reads them from here.
    ///
    /// Starting point from the pilot (shared/reference/prior-art.md section 5): 8 candidates
    /// at temperature 0.8, top-k 8, reranked against the sketch, were 17% better in CD than a
    /// single sample at no loss of validity.
    pub const fn shipped_default() -> Self {
        Self {
            candidates: 8,
            // On the val split (100 samples, paired), 8 spares end a request in 21% fewer
            // decode steps but give CD +2.9 (95% interval -0.0..+5.7): the short candidates
            // finish first and the long ones sometimes win. On a CPU, whose decode step costs
            // about its rows, the request also takes 1.2x the wall time (29% more rows).
            spare_candidates: 0,
            temperature: 0.8,
            top_k: 8,
            top_p: 1.0,
            use_speculator: true,
            max_faces: 768,
            // On the val split (100 samples, 8 candidates, paired), the candidate nearest in 3D to
            // the training shapes whose sketches match the input (crate::prior) is 18.9 closer
            // to the target than the stroke Chamfer's choice (75.3 -> 56.4, 95% interval
            // -25.2..-13.1), within 1 of the oracle of the same candidates (docs/performance.md).
            rerank: Rerank::Neighbours,
            // On the val split (100 samples, paired), the vertex hold at a 2 px margin halves
            // the geometry outside the sketch (17.2% -> 8.0% of the coverage) at an unchanged
            // CD (-0.9, 95% interval -9.5..7.7) and about 1% of decode speed
            // (docs/performance.md); the face hold costs half the speed for no CD gain.
            hold: SketchHold::Silhouette {
                margin_px: crate::constraint::DEFAULT_MARGIN_PX,
            },
            deletion_rule: RuleKind::Part,
            // On the val split (100 samples, paired) the product with the library's fitted
            // items beside the model's candidates is 40.5 closer to the targets than the model
            // alone (56.4 -> 15.9, 95% interval -45.1..-36.2; docs/performance.md), but no
            // closer than the unfitted nearest shape (-0.9, -2.7..+1.0) and farther on
            // test-novel; a stream previews the model's candidate while the result may be the
            // library's. So the library is asked for (`both`, `library`), not shipped on.
            sources: Sources::Model,
            library_candidates: crate::library::LIBRARY_CANDIDATES,
        }
    }

    /// The same settings drawing candidates from `sources`.
    pub fn with_sources(self, sources: Sources) -> Self {
        Self { sources, ..self }
    }

    /// The same settings holding decoding to the sketch by `hold`.
    pub fn with_hold(self, hold: SketchHold) -> Self {
        Self { hold, ..self }
    }

    /// The same settings deleting by `rule`.
    pub fn with_deletion_rule(self, deletion_rule: RuleKind) -> Self {
        Self {
            deletion_rule,
            ..self
        }
    }

    /// The same settings with `candidates` candidates.
    pub fn with_candidates(self, candidates: usize) -> Self {
        Self { candidates, ..self }
    }

    /// The same settings ranking candidates by `rerank`.
    pub fn with_rerank(self, rerank: Rerank) -> Self {
        Self { rerank, ..self }
    }

    /// The same settings with `spare` spare seeds ([`Self::spare_candidates`]).
    pub fn with_spare_candidates(self, spare_candidates: usize) -> Self {
        Self {
            spare_candidates,
            ..self
        }
    }

    /// Seeds a request samples: `candidates`, and the spares when there are several.
    pub fn seeds(&self) -> usize {
        if self.candidates > 1 {
            self.candidates + self.spare_candidates
        } else {
            self.candidates
        }
    }

    /// The same settings with a face budget of `max_faces`.
    pub fn with_max_faces(self, max_faces: usize) -> Self {
        Self { max_faces, ..self }
    }

    /// The same settings decoded one token per step (the no-speculator ablation).
    pub fn without_speculator(self) -> Self {
        Self {
            use_speculator: false,
            ..self
        }
    }

    /// The engine's sampling parameters for candidate `index` of a request seeded `seed`.
    pub fn sampling(&self, seed: u64, index: usize) -> SamplingParams {
        SamplingParams {
            temperature: self.temperature,
            top_k: self.top_k,
            top_p: self.top_p,
            seed: candidate_seed(seed, index),
        }
    }

    /// Checks the ranges (the engine checks the sampling parameters again per request).
    pub fn validate(&self) -> Result<(), PipelineError> {
        let bad = |name, reason: &str| PipelineError::invalid(name, reason);
        if self.candidates == 0 || self.candidates > 256 {
            return Err(bad("candidates", "must lie in 1..=256"));
        }
        if self.spare_candidates > 256 {
            return Err(bad("spare_candidates", "must lie in 0..=256"));
        }
        if !(self.temperature.is_finite() && self.temperature >= 0.0) {
            return Err(bad("temperature", "must be a finite number >= 0"));
        }
        if !(self.top_p > 0.0 && self.top_p <= 1.0) {
            return Err(bad("top_p", "must lie in (0, 1]"));
        }
        if self.max_faces == 0 || self.max_faces > MAX_FACE_BUDGET {
            return Err(bad("max_faces", "must lie in 1..=4096"));
        }
        self.hold.validate()
    }
}

/// The RNG seed of candidate `index` of a request seeded `seed`: candidate 0 uses the request
/// seed itself, so a one-candidate request and the first of N candidates sample the same
/// tokens (the single-sample ablation is candidate 0 of the reranked run). Others are spread
/// by a SplitMix64 step so neighbouring request seeds do not share candidates.
pub fn candidate_seed(seed: u64, index: usize) -> u64 {
    if index == 0 {
        return seed;
    }
    let mut z = seed.wrapping_add((index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_default_is_valid_and_first_candidate_keeps_the_seed() {
        let s = GenerationSettings::shipped_default();
        s.validate().unwrap();
        SHIPPED_PART_RULE.validate().unwrap();
        assert_eq!(s.sampling(42, 0).seed, 42);
        let seeds: std::collections::HashSet<u64> =
            (0..8).map(|i| s.sampling(42, i).seed).collect();
        assert_eq!(seeds.len(), 8);
        assert!(!s.without_speculator().use_speculator);
        assert!(s.with_candidates(0).validate().is_err());
    }
}

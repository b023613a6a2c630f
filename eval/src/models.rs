//! Randomly initialised stand-ins for the shipped models, for tests; finding and loading the
//! real ones is the pipeline's ([`meshpad_pipeline::local`], re-exported here).

use std::path::Path;

use meshpad_engine::config::Config;
use meshpad_engine::random::write_random_model;
use meshpad_engine::weights::WeightDtype;
use meshpad_engine::ModelType;
pub use meshpad_pipeline::local::{
    default_library_path, default_models_dir, load_addition, load_deletion, load_library,
    models_present, ADDITION_DIR, DELETION_DIR, LIBRARY_DIR,
};
use meshpad_pipeline::PipelineError;

use crate::error::EvalError;

/// Writes seeded random addition and deletion models into `models/{addition,deletion}`.
///
/// `small` shrinks them (width 64, one block, 512 tokens) so tests that decode with them stay
/// quick; otherwise they have MODEL_SPEC.md's default size. Random weights generate noise:
/// these are for checking plumbing and report structure, never quality.
pub fn write_random_models(models: &Path, seed: u64, small: bool) -> Result<(), EvalError> {
    for (i, (sub, ty)) in [
        (ADDITION_DIR, ModelType::Addition),
        (DELETION_DIR, ModelType::Deletion),
    ]
    .into_iter()
    .enumerate()
    {
        let mut raw = Config::default_raw(ty);
        if small {
            raw.d_model = 64;
            raw.n_heads = 4;
            raw.d_ff = 128;
            raw.sketch_layers = 1;
            raw.layers = 1;
            raw.max_seq_len = 512;
        }
        let dir = models.join(sub);
        write_random_model(&dir, &raw, seed.wrapping_add(i as u64), WeightDtype::F32)
            .map_err(|source| PipelineError::Load { dir, source })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_engine::CpuBackend;
    use std::sync::Arc;

    #[test]
    fn random_models_load_and_missing_ones_are_named() {
        let dir = std::env::temp_dir().join(format!("meshpad-eval-models-{}", std::process::id()));
        let be = Arc::new(CpuBackend::new(1));
        assert!(matches!(
            load_addition(&dir, Arc::clone(&be)),
            Err(PipelineError::MissingModel { .. })
        ));
        write_random_models(&dir, 3, true).unwrap();
        assert!(models_present(&dir));
        let add = load_addition(&dir, Arc::clone(&be)).unwrap();
        assert_eq!(add.config().d_model, 64);
        load_deletion(&dir, be).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}

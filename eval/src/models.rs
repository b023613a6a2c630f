//! Finding and loading the shipped models (`models/addition`, `models/deletion`), and writing
//! randomly initialised stand-ins for tests while none are shipped.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use meshpad_engine::config::Config;
use meshpad_engine::random::write_random_model;
use meshpad_engine::weights::WeightDtype;
use meshpad_engine::{AdditionModel, CpuBackend, DeletionModel, ModelType};

use crate::error::EvalError;

/// Sub-directory of the addition model.
pub const ADDITION_DIR: &str = "addition";
/// Sub-directory of the deletion model.
pub const DELETION_DIR: &str = "deletion";

/// The models directory used when none is given: `./models` when the working directory has
/// one, else the repository's `models/` (the one this binary was built from).
pub fn default_models_dir() -> PathBuf {
    let local = PathBuf::from("models");
    if local.join(ADDITION_DIR).join("config.json").is_file() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("models")
}

/// Whether `models` holds both shipped models (a `config.json` in each sub-directory).
pub fn models_present(models: &Path) -> bool {
    [ADDITION_DIR, DELETION_DIR]
        .iter()
        .all(|d| models.join(d).join("config.json").is_file())
}

fn check_dir(dir: &Path) -> Result<(), EvalError> {
    if dir.join("config.json").is_file() {
        Ok(())
    } else {
        Err(EvalError::MissingModel {
            dir: dir.to_owned(),
        })
    }
}

/// Loads `models/addition`.
pub fn load_addition(
    models: &Path,
    backend: Arc<CpuBackend>,
) -> Result<Arc<AdditionModel<CpuBackend>>, EvalError> {
    let dir = models.join(ADDITION_DIR);
    check_dir(&dir)?;
    AdditionModel::load(&dir, backend)
        .map(Arc::new)
        .map_err(|source| EvalError::Load { dir, source })
}

/// Loads `models/deletion`.
pub fn load_deletion(
    models: &Path,
    backend: Arc<CpuBackend>,
) -> Result<DeletionModel<CpuBackend>, EvalError> {
    let dir = models.join(DELETION_DIR);
    check_dir(&dir)?;
    DeletionModel::load(&dir, backend).map_err(|source| EvalError::Load { dir, source })
}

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
            .map_err(|source| EvalError::Load { dir, source })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_models_load_and_missing_ones_are_named() {
        let dir = std::env::temp_dir().join(format!("meshpad-eval-models-{}", std::process::id()));
        let be = Arc::new(CpuBackend::new(1));
        assert!(matches!(
            load_addition(&dir, Arc::clone(&be)),
            Err(EvalError::MissingModel { .. })
        ));
        write_random_models(&dir, 3, true).unwrap();
        assert!(models_present(&dir));
        let add = load_addition(&dir, Arc::clone(&be)).unwrap();
        assert_eq!(add.config().d_model, 64);
        load_deletion(&dir, be).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}

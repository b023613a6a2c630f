//! Meshes a user brings (`meshpad eval --meshes DIR`), turned into generation-from-scratch
//! items exactly like the test split's: every file under the directory that the mesh crate
//! imports (OBJ, PLY, STL, OFF, glTF, GLB), normalised to the unit cube and quantized on the
//! 128-bin grid as the dataset does ([`QuantizedMesh::from_mesh`], without the dataset's
//! per-axis scale jitter), sketched clean in each of the five evaluation views.
//!
//! A file that does not import is listed with its error and skipped. Files are taken in
//! sorted path order, so a `limit` always picks the same meshes. A mesh in a folder under
//! the directory takes that folder's name as its category (`DIR/chair/a.obj` is a chair);
//! one directly in the directory is `user`.

use std::path::Path;

use meshpad_mesh::io::{import_path, Limits};
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::library::build::{mesh_files, relative_path as relative};
use meshpad_pipeline::render::grid_edge_sketch;
use meshpad_sketch::{Bitmap, Camera, StrokeSet, View};
use rayon::prelude::*;

use crate::error::EvalError;
use crate::report::ImportFailure;
use crate::testset::ScratchItem;

/// The category of a mesh directly in the directory.
pub const UNGROUPED: &str = "user";

/// The items of a directory of meshes.
#[derive(Debug, Clone)]
pub struct UserMeshes {
    /// Five items per imported mesh, one per evaluation view.
    pub items: Vec<ScratchItem>,
    /// Meshes imported.
    pub meshes: usize,
    /// Files that did not import, in path order.
    pub failures: Vec<ImportFailure>,
}

/// Imports the first `limit` meshes under `dir` and sketches each in the five evaluation
/// views at `size` pixels.
///
/// Fails when `dir` is not a readable directory, holds no file of an importable format, or
/// when none of its files imports; a single bad file is only listed.
pub fn load(dir: &Path, limit: usize, size: u32) -> Result<UserMeshes, EvalError> {
    if limit == 0 {
        return Err(EvalError::InvalidSetting {
            name: "limit",
            reason: "at least one mesh is needed".to_owned(),
        });
    }
    let files = mesh_files(dir).map_err(|source| EvalError::MeshesDir {
        dir: dir.to_owned(),
        source,
    })?;
    if files.is_empty() {
        return Err(EvalError::NoMeshes {
            dir: dir.to_owned(),
            reason: "no OBJ, PLY, STL, OFF, glTF or GLB file in it".to_owned(),
        });
    }
    let mut imported: Vec<(String, String, QuantizedMesh)> = Vec::new();
    let mut failures = Vec::new();
    for path in &files {
        if imported.len() >= limit {
            break;
        }
        let file = relative(dir, path);
        match import_path(path, &Limits::default()) {
            Ok(mesh) => {
                let q = QuantizedMesh::from_mesh(&mesh);
                if q.is_empty() {
                    failures.push(ImportFailure {
                        file,
                        error: "no face survives quantization to the 128-bin grid".to_owned(),
                    });
                } else {
                    imported.push((category_of(dir, path), file, q));
                }
            }
            // The mesh crate's import errors carry their causes in their message.
            Err(e) => failures.push(ImportFailure {
                file,
                error: e.to_string(),
            }),
        }
    }
    if imported.is_empty() {
        return Err(EvalError::NoMeshes {
            dir: dir.to_owned(),
            reason: match failures.first() {
                Some(f) => format!(
                    "none of its {} mesh files imports ({}: {})",
                    failures.len(),
                    f.file,
                    f.error
                ),
                None => "no mesh file imports".to_owned(),
            },
        });
    }
    let meshes = imported.len();
    let views = View::ALL.len();
    let items = (0..meshes * views)
        .into_par_iter()
        .map(|k| {
            let (category, file, target) = &imported[k / views];
            let view = View::ALL[k % views];
            let edges = grid_edge_sketch(target, &Camera::view(view), size)?;
            Ok(ScratchItem {
                index: k as u64,
                category: category.clone(),
                file: Some(file.clone()),
                view,
                target: target.clone(),
                strokes: StrokeSet {
                    keep: Bitmap::new(size, size),
                    edit: edges,
                },
            })
        })
        .collect::<Result<Vec<_>, EvalError>>()?;
    Ok(UserMeshes {
        items,
        meshes,
        failures,
    })
}

fn category_of(dir: &Path, path: &Path) -> String {
    let rel = path.strip_prefix(dir).unwrap_or(path);
    let mut parts = rel.components();
    match (parts.next(), parts.next()) {
        (Some(folder), Some(_)) => folder.as_os_str().to_string_lossy().into_owned(),
        _ => UNGROUPED.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_pipeline::library::build::mesh_format as format_of;

    #[test]
    fn a_folder_under_the_directory_names_the_category() {
        let dir = Path::new("/m");
        assert_eq!(category_of(dir, Path::new("/m/chair/a.obj")), "chair");
        assert_eq!(category_of(dir, Path::new("/m/chair/x/a.obj")), "chair");
        assert_eq!(category_of(dir, Path::new("/m/a.obj")), UNGROUPED);
        assert_eq!(relative(dir, Path::new("/m/chair/a.obj")), "chair/a.obj");
    }

    #[test]
    fn only_importable_extensions_count() {
        assert!(format_of(Path::new("a.OBJ")).is_some());
        assert!(format_of(Path::new("a.glb")).is_some());
        assert!(format_of(Path::new("a.mtl")).is_none());
        assert!(format_of(Path::new("README")).is_none());
    }
}

//! Building a library from a folder of mesh files, or from grid shapes already at hand (the
//! training corpus).
//!
//! Every file under the folder that the mesh crate imports (OBJ, PLY, STL, OFF, glTF, GLB) is
//! an item, in sorted path order; symlinked folders are not followed. A file that does not
//! import, or whose faces all collapse on the models' grid, is listed with the reason and
//! skipped. A file's licence or note comes from its sidecar: `NAME.licence` or
//! `NAME.license` beside it (`chair.obj.licence` for `chair.obj`), else a `LICENCE`,
//! `LICENSE`, `LICENCE.txt` or `LICENSE.txt` in its folder; the text is kept as written,
//! trimmed.

use std::path::{Path, PathBuf};

use meshpad_mesh::io::{import_path, Format, Limits};
use meshpad_mesh::{Mesh, QuantizedMesh};
use rayon::prelude::*;
use serde::Serialize;

use super::file::sha256_hex;
use super::{Library, Provenance};
use crate::error::PipelineError;

/// A file the build skipped, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Skipped {
    /// Its path relative to the folder.
    pub path: String,
    /// Why it is not in the library.
    pub reason: String,
}

/// What a build made.
#[derive(Debug)]
pub struct Built {
    /// The library.
    pub library: Library,
    /// Mesh files skipped, in path order.
    pub skipped: Vec<Skipped>,
}

/// Builds a library from every mesh file under `dir`.
///
/// Fails when `dir` cannot be read, or holds no importable mesh file at all; a bad file is
/// only listed in [`Built::skipped`].
pub fn build_dir(dir: &Path) -> Result<Built, PipelineError> {
    let bad = |reason: String| PipelineError::Library {
        path: dir.to_path_buf(),
        reason,
    };
    let files = mesh_files(dir).map_err(|e| bad(format!("cannot read the folder: {e}")))?;
    if files.is_empty() {
        return Err(bad("no OBJ, PLY, STL, OFF, glTF or GLB file in it".into()));
    }
    let results: Vec<Result<(QuantizedMesh, Mesh, Provenance), Skipped>> =
        files.par_iter().map(|path| item(dir, path)).collect();
    let mut grids = Vec::new();
    let mut items = Vec::new();
    let mut skipped = Vec::new();
    for r in results {
        match r {
            Ok((grid, mesh, provenance)) => {
                grids.push(grid);
                items.push((mesh, provenance));
            }
            Err(s) => skipped.push(s),
        }
    }
    if items.is_empty() {
        let first = skipped
            .first()
            .map(|s| format!(" ({}: {})", s.path, s.reason))
            .unwrap_or_default();
        return Err(bad(format!(
            "none of its {} mesh files imports{first}",
            skipped.len()
        )));
    }
    Ok(Built {
        library: Library::new(grids, items)?,
        skipped,
    })
}

/// A library of grid shapes (none empty) whose full-precision meshes are the grids' own
/// vertices (the procedural corpus is made on the grid), with their provenance.
pub fn from_grids(
    grids: Vec<QuantizedMesh>,
    provenance: Vec<Provenance>,
) -> Result<Library, PipelineError> {
    let items = grids
        .iter()
        .map(QuantizedMesh::to_mesh)
        .zip(provenance)
        .collect();
    Library::new(grids, items)
}

/// The item of one file, or why it is skipped.
fn item(dir: &Path, path: &Path) -> Result<(QuantizedMesh, Mesh, Provenance), Skipped> {
    let rel = relative_path(dir, path);
    let skip = |reason: String| Skipped {
        path: rel.clone(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(|e| skip(e.to_string()))?;
    // The mesh crate's import errors carry their causes in their message.
    let mesh = import_path(path, &Limits::default()).map_err(|e| skip(e.to_string()))?;
    let mesh = mesh.normalized();
    let grid = QuantizedMesh::from_normalized(&mesh);
    if grid.is_empty() {
        return Err(skip(
            "no face survives quantization to the 128-bin grid".into(),
        ));
    }
    Ok((
        grid,
        mesh,
        Provenance {
            path: rel,
            sha256: sha256_hex(&bytes),
            licence: licence(path),
        },
    ))
}

/// The licence or note of `path` from its sidecar (see the module docs).
fn licence(path: &Path) -> Option<String> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    let folder = path.parent()?;
    let beside = ["licence", "license"].map(|ext| folder.join(format!("{name}.{ext}")));
    let shared = ["LICENCE", "LICENSE", "LICENCE.txt", "LICENSE.txt"].map(|n| folder.join(n));
    beside
        .iter()
        .chain(shared.iter())
        .find_map(|p| std::fs::read_to_string(p).ok())
        .map(|t| t.trim().to_owned())
        .filter(|t| !t.is_empty())
}

/// Every file under `dir` of a format the mesh crate imports, in sorted path order (symlinked
/// folders are not followed).
pub fn mesh_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    walk(dir, &mut files)?;
    files.retain(|p| mesh_format(p).is_some());
    files.sort();
    Ok(files)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let path = entry.path();
        // The entry's own type: a symlinked folder is not followed, so a link loop cannot
        // recurse forever.
        if entry.file_type()?.is_dir() {
            walk(&path, out)?;
        } else {
            out.push(path);
        }
    }
    Ok(())
}

/// The importable format of `path` by its extension.
pub fn mesh_format(path: &Path) -> Option<Format> {
    Format::from_extension(path.extension()?.to_str()?)
}

/// `path` relative to `dir`, `/`-separated whatever the platform.
pub fn relative_path(dir: &Path, path: &Path) -> String {
    let rel = path.strip_prefix(dir).unwrap_or(path);
    rel.components()
        .map(|c| c.as_os_str().to_string_lossy())
        .collect::<Vec<_>>()
        .join("/")
}

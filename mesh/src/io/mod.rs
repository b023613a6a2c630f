//! File formats: import OBJ, PLY (ascii and binary), STL (ascii and binary), OFF, glTF 2.0 and
//! GLB; export GLB, glTF, OBJ, PLY and STL. The format is chosen by file extension.
//!
//! GLB and glTF carry flat (per-face) normals for the low-poly look, a default PBR material and,
//! with [`ExportOptions::uv`], texture coordinates from a chart atlas (`uvunwrap`); OBJ carries
//! the same normals and coordinates. Vertices are split per face for the normals there, and
//! positions are copied, so every face keeps its corners' positions bit for bit; reading such a
//! file back welds bit-identical positions again (as for STL).
//!
//! Every importer enforces [`Limits`] before allocating anything proportional to the input: the
//! file size is checked before it is read, declared element counts (PLY, OFF, STL, glTF
//! accessors) before storage is reserved, and running totals while parsing. Polygons are
//! triangulated (ear clipping in the polygon's best-fit plane, a fan beyond 64 corners so a
//! hostile polygon cannot make import quadratic). Files without triangles are typed errors:
//! [`ImportError::Empty`], [`ImportError::PointCloud`], [`ImportError::LinesOnly`].
//!
//! OBJ is read with `tobj` and glTF/GLB with `gltf` (whose document types also write glTF);
//! STL is written with `stl_io`. PLY, STL and
//! OFF are read here: PLY because the limits must apply between its header and its payload, STL
//! because `stl_io`'s ascii/binary detection misreads common files, OFF because no maintained
//! crate reads it.

use std::io::Read;
use std::path::Path;

use crate::{ExportError, ImportError, Mesh};

mod builder;
mod export;
mod gltf;
mod gltf_out;
mod obj;
mod off;
mod ply;
mod stl;
mod surface;

/// Size limits enforced before anything proportional to the input is allocated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest accepted file size in bytes (for glTF, including external buffers).
    pub max_bytes: u64,
    /// Largest accepted vertex count.
    pub max_vertices: usize,
    /// Largest accepted face count, after triangulation.
    pub max_faces: usize,
}

impl Default for Limits {
    /// 256 MiB, 4 Mi vertices, 4 Mi faces: far above artist meshes, small enough to fit memory.
    fn default() -> Self {
        Limits {
            max_bytes: 256 << 20,
            max_vertices: 4 << 20,
            max_faces: 4 << 20,
        }
    }
}

/// An importable file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Format {
    /// Wavefront OBJ.
    Obj,
    /// Stanford PLY, ascii or binary.
    Ply,
    /// STL, ascii or binary.
    Stl,
    /// Object File Format (ascii).
    Off,
    /// glTF 2.0, JSON (`.gltf`) or binary (`.glb`).
    Gltf,
}

impl Format {
    /// The format for a file extension (case-insensitive), if supported.
    pub fn from_extension(ext: &str) -> Option<Format> {
        match ext.to_ascii_lowercase().as_str() {
            "obj" => Some(Format::Obj),
            "ply" => Some(Format::Ply),
            "stl" => Some(Format::Stl),
            "off" => Some(Format::Off),
            "gltf" | "glb" => Some(Format::Gltf),
            _ => None,
        }
    }
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase()
}

/// Imports a mesh file, choosing the format by extension. glTF external buffers are resolved
/// relative to the file's folder (never outside it).
pub fn import_path(path: &Path, limits: &Limits) -> Result<Mesh, ImportError> {
    let ext = extension(path);
    let format =
        Format::from_extension(&ext).ok_or(ImportError::UnsupportedFormat { extension: ext })?;
    let bytes = read_limited(path, limits.max_bytes)?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    match format {
        Format::Gltf => gltf::import(&bytes, Some(base), limits),
        other => import_bytes(&bytes, other, limits),
    }
}

/// Imports a mesh from bytes already in memory. glTF files may then only use embedded (GLB or
/// `data:`) buffers.
pub fn import_bytes(bytes: &[u8], format: Format, limits: &Limits) -> Result<Mesh, ImportError> {
    if bytes.len() as u64 > limits.max_bytes {
        return Err(ImportError::FileTooLarge {
            bytes: bytes.len() as u64,
            limit: limits.max_bytes,
        });
    }
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(ImportError::Empty);
    }
    match format {
        Format::Obj => obj::import(bytes, limits),
        Format::Ply => ply::import(bytes, limits),
        Format::Stl => stl::import(bytes, limits),
        Format::Off => off::import(bytes, limits),
        Format::Gltf => gltf::import(bytes, None, limits),
    }
}

/// Reads a whole file, refusing it before reading when it is over `max_bytes`.
pub(crate) fn read_limited(path: &Path, max_bytes: u64) -> Result<Vec<u8>, ImportError> {
    let io_err = |source| ImportError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io_err)?;
    let len = file.metadata().map_err(io_err)?.len();
    if len > max_bytes {
        return Err(ImportError::FileTooLarge {
            bytes: len,
            limit: max_bytes,
        });
    }
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    // `take` guards against a file that grows between the check and the read.
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io_err)?;
    if bytes.len() as u64 > max_bytes {
        return Err(ImportError::FileTooLarge {
            bytes: bytes.len() as u64,
            limit: max_bytes,
        });
    }
    Ok(bytes)
}

/// What an export carries beyond positions and faces.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExportOptions {
    /// Texture coordinates from a chart atlas (glTF `TEXCOORD_0`, OBJ `vt`), for lightmaps and
    /// textures. PLY and STL carry none.
    pub uv: bool,
}

/// The export formats, by extension.
pub const EXPORT_EXTENSIONS: [&str; 5] = ["glb", "gltf", "obj", "ply", "stl"];

/// Exports a mesh, choosing the format by extension (glb, gltf, obj, ply, stl).
pub fn export_path(mesh: &Mesh, path: &Path) -> Result<(), ExportError> {
    export_path_with(mesh, path, &ExportOptions::default())
}

/// [`export_path`] with [`ExportOptions`].
pub fn export_path_with(
    mesh: &Mesh,
    path: &Path,
    options: &ExportOptions,
) -> Result<(), ExportError> {
    let bytes = export_bytes_with(mesh, &extension(path), options)?;
    std::fs::write(path, bytes).map_err(|source| ExportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Encodes a mesh in memory in an export format (`"glb"`, `"gltf"`, `"obj"`, `"ply"` or
/// `"stl"`).
pub fn export_bytes(mesh: &Mesh, extension: &str) -> Result<Vec<u8>, ExportError> {
    export_bytes_with(mesh, extension, &ExportOptions::default())
}

/// [`export_bytes`] with [`ExportOptions`].
pub fn export_bytes_with(
    mesh: &Mesh,
    extension: &str,
    options: &ExportOptions,
) -> Result<Vec<u8>, ExportError> {
    match extension {
        "glb" => gltf_out::glb(mesh, options.uv),
        "gltf" => gltf_out::gltf(mesh, options.uv),
        "obj" => export::obj(mesh, options.uv),
        "ply" => Ok(export::ply(mesh)),
        "stl" => export::stl(mesh),
        other => Err(ExportError::UnsupportedFormat {
            extension: other.to_string(),
        }),
    }
}

//! The library file: one safetensors file.
//!
//! Tensors: the grid copies (`vertices` u8 `[n, 3]`, `faces` u32 `[m, 3]`, `vertex_offsets`
//! and `face_offsets` u64 `[items + 1]`), the full-precision meshes (`full_positions` f32,
//! `full_faces` u32, `full_vertex_offsets`, `full_face_offsets`) and the grid copies' pooled
//! sketches in the five named views at the shipped size (`pooled_named_views` u8
//! `[5, items, 256]`). Metadata: `format` (`meshpad-library`), `format_version`
//! ([`FORMAT_VERSION`]), `items` (the provenance of each item, a JSON array) and
//! `content_sha256`, the SHA-256 of every tensor's bytes in the order above, so a file
//! damaged after it was written is refused rather than read as other shapes. Parts are not
//! stored: they follow from the grid copies ([`meshpad_mesh::parts::Parts::of_faces`]).

use std::collections::HashMap;
use std::path::Path;

use meshpad_mesh::{Mesh, QuantizedMesh, Vec3};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use sha2::{Digest, Sha256};

use super::{Library, Provenance};
use crate::error::PipelineError;
use crate::prior::ShapePrior;

/// The `format` metadata of a library file.
pub const FORMAT: &str = "meshpad-library";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The shipped library's file name in its directory (`models/library`).
pub const LIBRARY_FILE: &str = "library.safetensors";

/// Tensor names in the order `content_sha256` hashes them.
const TENSORS: [&str; 9] = [
    "vertices",
    "faces",
    "vertex_offsets",
    "face_offsets",
    "full_positions",
    "full_faces",
    "full_vertex_offsets",
    "full_face_offsets",
    "pooled_named_views",
];

fn bad(path: &Path, reason: impl Into<String>) -> PipelineError {
    PipelineError::Library {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Writes `library` to `path`.
pub fn save(library: &Library, path: &Path) -> Result<(), PipelineError> {
    let grids = library.prior().shapes();
    let pooled = library.prior().named_pooled()?;
    let (mut gv, mut gf) = (Vec::<u8>::new(), Vec::<u8>::new());
    let (mut fv, mut ff) = (Vec::<u8>::new(), Vec::<u8>::new());
    let (mut gvo, mut gfo, mut fvo, mut ffo) = (vec![0u64], vec![0u64], vec![0u64], vec![0u64]);
    for (grid, item) in grids.iter().zip(library.items()) {
        gv.extend(grid.vertices().iter().flatten());
        gf.extend(grid.faces().iter().flatten().flat_map(|i| i.to_le_bytes()));
        gvo.push(gvo[gvo.len() - 1] + grid.vertices().len() as u64);
        gfo.push(gfo[gfo.len() - 1] + grid.faces().len() as u64);
        fv.extend(
            item.mesh
                .vertices()
                .iter()
                .flat_map(|p| p.to_array())
                .flat_map(f32::to_le_bytes),
        );
        ff.extend(
            item.mesh
                .faces()
                .iter()
                .flatten()
                .flat_map(|i| i.to_le_bytes()),
        );
        fvo.push(fvo[fvo.len() - 1] + item.mesh.vertices().len() as u64);
        ffo.push(ffo[ffo.len() - 1] + item.mesh.faces().len() as u64);
    }
    let le = |v: &[u64]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let (gvo, gfo, fvo, ffo) = (le(&gvo), le(&gfo), le(&fvo), le(&ffo));
    let n = library.len();
    let cells = crate::prior::POOL_CELLS * crate::prior::POOL_CELLS;
    let tensors: [(&str, Dtype, Vec<usize>, &[u8]); 9] = [
        ("vertices", Dtype::U8, vec![gv.len() / 3, 3], &gv),
        ("faces", Dtype::U32, vec![gf.len() / 12, 3], &gf),
        ("vertex_offsets", Dtype::U64, vec![n + 1], &gvo),
        ("face_offsets", Dtype::U64, vec![n + 1], &gfo),
        ("full_positions", Dtype::F32, vec![fv.len() / 12, 3], &fv),
        ("full_faces", Dtype::U32, vec![ff.len() / 12, 3], &ff),
        ("full_vertex_offsets", Dtype::U64, vec![n + 1], &fvo),
        ("full_face_offsets", Dtype::U64, vec![n + 1], &ffo),
        (
            "pooled_named_views",
            Dtype::U8,
            vec![meshpad_sketch::View::ALL.len(), n, cells],
            &pooled,
        ),
    ];
    let mut hash = Sha256::new();
    for (_, _, _, data) in &tensors {
        hash.update(data);
    }
    let provenance: Vec<&Provenance> = library.items().iter().map(|i| &i.provenance).collect();
    let metadata = HashMap::from([
        ("format".to_owned(), FORMAT.to_owned()),
        ("format_version".to_owned(), FORMAT_VERSION.to_string()),
        (
            "items".to_owned(),
            serde_json::to_string(&provenance).map_err(|e| bad(path, e.to_string()))?,
        ),
        ("content_sha256".to_owned(), hex(&hash.finalize())),
    ]);
    let views = tensors
        .into_iter()
        .map(|(name, dtype, shape, data)| {
            TensorView::new(dtype, shape, data)
                .map(|t| (name, t))
                .map_err(|e| bad(path, e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize_to_file(views, Some(metadata), path)
        .map_err(|e| bad(path, e.to_string()))
}

/// Reads a library file; a file that is missing, truncated, corrupt, of another format or of
/// another format version is refused with the reason.
pub fn load(path: &Path) -> Result<Library, PipelineError> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, e.to_string()))?;
    let (_, header) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| bad(path, format!("not a library file, or truncated ({e})")))?;
    let meta = header.metadata().clone().unwrap_or_default();
    match meta.get("format").map(String::as_str) {
        Some(FORMAT) => {}
        Some(other) => return Err(bad(path, format!("is a {other:?} file, not a {FORMAT}"))),
        None => {
            return Err(bad(
                path,
                format!("has no format metadata: not a {FORMAT} file (a shape prior of an older release? rebuild it with `meshpad library build`)"),
            ))
        }
    }
    let version = meta.get("format_version").map(String::as_str).unwrap_or("");
    if version != FORMAT_VERSION.to_string() {
        return Err(bad(
            path,
            format!("is format version {version:?}; this build reads version {FORMAT_VERSION}"),
        ));
    }
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| bad(path, format!("truncated or corrupt ({e})")))?;
    let mut hash = Sha256::new();
    for name in TENSORS {
        let t = st
            .tensor(name)
            .map_err(|e| bad(path, format!("{name}: {e}")))?;
        hash.update(t.data());
    }
    if meta.get("content_sha256").map(String::as_str) != Some(hex(&hash.finalize()).as_str()) {
        return Err(bad(
            path,
            "corrupt: its contents do not match the checksum it was written with",
        ));
    }
    let column = |name: &str, dtype: Dtype| -> Result<&[u8], PipelineError> {
        let t = st
            .tensor(name)
            .map_err(|e| bad(path, format!("{name}: {e}")))?;
        if t.dtype() != dtype {
            return Err(bad(
                path,
                format!("{name} is {:?}, expected {dtype:?}", t.dtype()),
            ));
        }
        Ok(t.data())
    };
    let u64s = |b: &[u8]| -> Vec<u64> {
        b.chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or_default()))
            .collect()
    };
    let u32s = |b: &[u8]| -> Vec<u32> {
        b.chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap_or_default()))
            .collect()
    };
    let provenance: Vec<Provenance> = serde_json::from_str(meta.get("items").map_or("", |s| s))
        .map_err(|e| bad(path, format!("items metadata: {e}")))?;
    let n = provenance.len();
    let gv = column("vertices", Dtype::U8)?;
    let gf = u32s(column("faces", Dtype::U32)?);
    let fv: Vec<f32> = column("full_positions", Dtype::F32)?
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap_or_default()))
        .collect();
    let ff = u32s(column("full_faces", Dtype::U32)?);
    let offsets = |v: &str, f: &str| -> Result<(Vec<u64>, Vec<u64>), PipelineError> {
        let (v, f) = (u64s(column(v, Dtype::U64)?), u64s(column(f, Dtype::U64)?));
        if v.len() != n + 1 || f.len() != n + 1 || v[0] != 0 || f[0] != 0 {
            return Err(bad(
                path,
                format!(
                    "offsets for {} items, the metadata lists {n}",
                    v.len().saturating_sub(1)
                ),
            ));
        }
        Ok((v, f))
    };
    let (gvo, gfo) = offsets("vertex_offsets", "face_offsets")?;
    let (fvo, ffo) = offsets("full_vertex_offsets", "full_face_offsets")?;
    let mut grids = Vec::with_capacity(n);
    let mut items = Vec::with_capacity(n);
    for (i, provenance) in provenance.into_iter().enumerate() {
        let range = |o: &[u64], len: usize| -> Result<(usize, usize), PipelineError> {
            let (a, b) = (o[i] as usize, o[i + 1] as usize);
            if a > b || b > len {
                return Err(bad(path, format!("item {i}'s offsets are out of range")));
            }
            Ok((a, b))
        };
        let (v0, v1) = range(&gvo, gv.len() / 3)?;
        let (f0, f1) = range(&gfo, gf.len() / 3)?;
        let grid = QuantizedMesh::from_grid(
            gv[v0 * 3..v1 * 3]
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
            gf[f0 * 3..f1 * 3]
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        )
        .map_err(|e| bad(path, format!("item {i}'s grid copy: {e}")))?;
        let (v0, v1) = range(&fvo, fv.len() / 3)?;
        let (f0, f1) = range(&ffo, ff.len() / 3)?;
        let mesh = Mesh::new(
            fv[v0 * 3..v1 * 3]
                .chunks_exact(3)
                .map(|c| Vec3::new(c[0], c[1], c[2]))
                .collect(),
            ff[f0 * 3..f1 * 3]
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        )
        .map_err(|e| bad(path, format!("item {i}'s mesh: {e}")))?;
        grids.push(grid);
        items.push((mesh, provenance));
    }
    let prior = ShapePrior::with_named_pooled(grids, column("pooled_named_views", Dtype::U8)?)
        .map_err(|e| bad(path, e))?;
    Library::with_prior(prior, items)
}

/// Lower-case hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

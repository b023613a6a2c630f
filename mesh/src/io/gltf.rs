//! glTF 2.0 and GLB import via the `gltf` crate (parsing and validation); buffer bytes are read
//! here with every range checked, so a lying accessor is an error rather than a panic.
//!
//! The default scene (else the first; else every mesh once, untransformed) is flattened: each
//! node's mesh is placed with the product of its ancestors' transforms. Triangle lists, strips
//! and fans are read; point and line primitives are skipped (a file with nothing else is
//! [`ImportError::LinesOnly`]). Sparse and quantized (non-float) positions are rejected. Within
//! a primitive, vertices with bit-identical positions are welded: only positions are read, and
//! the vertices split for the attributes import drops would otherwise leave every face apart.

use std::collections::HashMap;
use std::path::{Component, Path};

use ::gltf::accessor::{DataType, Dimensions};
use ::gltf::buffer::Source;
use ::gltf::mesh::{Mode, Semantic};
use ::gltf::{Accessor, Document, Node};
use base64::Engine as _;
use glam::{Mat4, Vec3};

use crate::io::builder::Builder;
use crate::io::{read_limited, Limits};
use crate::{ImportError, MeshError};

/// Deepest node hierarchy followed (validation rejects cycles; this bounds the recursion).
const MAX_DEPTH: usize = 64;

fn malformed(message: impl Into<String>) -> ImportError {
    ImportError::Malformed {
        format: "glTF",
        message: message.into(),
    }
}

pub(crate) fn import(
    bytes: &[u8],
    base: Option<&Path>,
    limits: &Limits,
) -> Result<crate::Mesh, ImportError> {
    precheck(bytes)?;
    let gltf = ::gltf::Gltf::from_slice(bytes).map_err(|e| {
        if is_gltf1(bytes) {
            malformed("glTF 1.0 is not supported (only glTF 2.0)")
        } else {
            malformed(e.to_string())
        }
    })?;
    let buffers = load_buffers(
        &gltf.document,
        gltf.blob.as_deref(),
        base,
        limits,
        bytes.len(),
    )?;
    let mut b = Builder::for_input(
        limits,
        bytes.len() + buffers.iter().map(Vec::len).sum::<usize>(),
    );
    let doc = &gltf.document;
    match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(scene) => {
            for node in scene.nodes() {
                visit(&node, Mat4::IDENTITY, 0, &buffers, &mut b)?;
            }
        }
        None => {
            for mesh in doc.meshes() {
                add_mesh(&mesh, Mat4::IDENTITY, &buffers, &mut b)?;
            }
        }
    }
    b.finish()
}

/// Checks what the `gltf` crate (1.4) would otherwise panic on, both found by fuzzing: a GLB
/// length under its header size, and (in validation) a POSITION accessor index out of range.
fn precheck(bytes: &[u8]) -> Result<(), ImportError> {
    use ::gltf::json::mesh::Semantic as JsonSemantic;
    use ::gltf::json::validation::Checked;
    // gltf 1.4 subtracts the 12-byte header from the GLB's declared length unchecked.
    if let Some(len) = bytes.strip_prefix(b"glTF").and_then(|rest| rest.get(4..8)) {
        if u32::from_le_bytes([len[0], len[1], len[2], len[3]]) < 12 {
            return Err(malformed("GLB header declares a length under 12 bytes"));
        }
    }
    let Ok(raw) = ::gltf::Gltf::from_slice_without_validation(bytes) else {
        // Unparseable: the validating parse below reports the error.
        return Ok(());
    };
    let root = raw.document.as_json();
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if let Some(index) = prim
                .attributes
                .get(&Checked::Valid(JsonSemantic::Positions))
            {
                if index.value() >= accessors {
                    return Err(malformed(format!(
                        "meshes[{m}].primitives[{p}] POSITION refers to missing accessor {}",
                        index.value()
                    )));
                }
            }
        }
    }
    Ok(())
}

/// True for a glTF 1.0 asset (GLB container version 1, or JSON `asset.version` "1.x").
fn is_gltf1(bytes: &[u8]) -> bool {
    if bytes.starts_with(b"glTF") {
        return bytes.get(4..8) == Some(&1u32.to_le_bytes()[..]);
    }
    serde_json::from_slice::<serde_json::Value>(bytes)
        .ok()
        .and_then(|v| {
            v.pointer("/asset/version")?
                .as_str()
                .map(|s| s.starts_with('1'))
        })
        .unwrap_or(false)
}

/// Resolves every buffer: the GLB blob, a `data:` URI, or a file beside the asset.
fn load_buffers(
    doc: &Document,
    blob: Option<&[u8]>,
    base: Option<&Path>,
    limits: &Limits,
    used: usize,
) -> Result<Vec<Vec<u8>>, ImportError> {
    let mut budget = limits.max_bytes.saturating_sub(used as u64);
    let mut out = Vec::new();
    for buffer in doc.buffers() {
        let data = match buffer.source() {
            Source::Bin => blob
                .ok_or_else(|| malformed("buffer refers to a missing GLB BIN chunk"))?
                .to_vec(),
            Source::Uri(uri) if uri.starts_with("data:") => {
                let (_, payload) = uri
                    .split_once(";base64,")
                    .ok_or_else(|| malformed("data URI is not base64"))?;
                if payload.len() as u64 / 4 * 3 > budget {
                    return Err(ImportError::FileTooLarge {
                        bytes: limits.max_bytes.saturating_add(1),
                        limit: limits.max_bytes,
                    });
                }
                base64::engine::general_purpose::STANDARD
                    .decode(payload)
                    .map_err(|e| malformed(format!("bad base64 buffer: {e}")))?
            }
            Source::Uri(uri) => {
                let base =
                    base.ok_or_else(|| malformed("external buffer without a base folder"))?;
                let rel = percent_decode(uri);
                let rel = Path::new(&rel);
                // Only plain relative paths below the asset's folder: an imported file must not
                // read arbitrary files.
                if uri.contains(':')
                    || rel
                        .components()
                        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
                {
                    return Err(malformed(format!("refusing buffer URI {uri:?}")));
                }
                let data = read_limited(&base.join(rel), budget)?;
                budget = budget.saturating_sub(data.len() as u64);
                data
            }
        };
        if data.len() < buffer.length() {
            return Err(malformed(format!(
                "buffer {} holds {} bytes, declares {}",
                buffer.index(),
                data.len(),
                buffer.length()
            )));
        }
        out.push(data);
    }
    Ok(out)
}

fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut k = 0;
    while k < bytes.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if bytes[k] == b'%' {
            if let (Some(h), Some(l)) = (
                bytes.get(k + 1).and_then(|&c| hex(c)),
                bytes.get(k + 2).and_then(|&c| hex(c)),
            ) {
                out.push((h * 16 + l) as u8);
                k += 3;
                continue;
            }
        }
        out.push(bytes[k]);
        k += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn visit(
    node: &Node,
    parent: Mat4,
    depth: usize,
    buffers: &[Vec<u8>],
    b: &mut Builder,
) -> Result<(), ImportError> {
    if depth > MAX_DEPTH {
        return Err(malformed("node hierarchy deeper than 64"));
    }
    let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
    if let Some(mesh) = node.mesh() {
        add_mesh(&mesh, world, buffers, b)?;
    }
    for child in node.children() {
        visit(&child, world, depth + 1, buffers, b)?;
    }
    Ok(())
}

fn add_mesh(
    mesh: &::gltf::Mesh,
    world: Mat4,
    buffers: &[Vec<u8>],
    b: &mut Builder,
) -> Result<(), ImportError> {
    for prim in mesh.primitives() {
        let mode = prim.mode();
        if matches!(
            mode,
            Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip
        ) {
            b.saw_lines = true;
            continue;
        }
        let Some(pos) = prim.get(&Semantic::Positions) else {
            continue;
        };
        if pos.data_type() != DataType::F32 || pos.dimensions() != Dimensions::Vec3 {
            return Err(malformed("POSITION must be float VEC3"));
        }
        let count = pos.count();
        b.reserve_vertices(count as u64)?;
        let base = b.vertices.len() as u32;
        // Vertices split only for attributes that import drops (normals, texture coordinates:
        // meshpad's own flat-shaded files split every face) are welded where their positions
        // are bit-identical, so the mesh comes back connected.
        let mut weld: HashMap<[u32; 3], u32> = HashMap::new();
        let mut slot = Vec::new();
        let mut err = None;
        for_each_element(&pos, buffers, |raw| {
            let c = |k: usize| {
                f32::from_le_bytes([raw[4 * k], raw[4 * k + 1], raw[4 * k + 2], raw[4 * k + 3]])
            };
            let p = world.transform_point3(Vec3::new(c(0), c(1), c(2)));
            let next = base + weld.len() as u32;
            let at = *weld.entry(p.to_array().map(f32::to_bits)).or_insert(next);
            if at == next {
                if let Err(e) = b.push_vertex(p) {
                    err.get_or_insert(e);
                }
            }
            slot.push(at);
        })?;
        if let Some(e) = err {
            return Err(e);
        }
        let indices: Vec<u32> = match prim.indices() {
            Some(acc) => {
                if acc.dimensions() != Dimensions::Scalar {
                    return Err(malformed("indices must be SCALAR"));
                }
                let dt = acc.data_type();
                if !matches!(dt, DataType::U8 | DataType::U16 | DataType::U32) {
                    return Err(malformed("indices must be unsigned integers"));
                }
                // Grows as elements pass the range check, so a lying count allocates nothing.
                let mut out = Vec::new();
                for_each_element(&acc, buffers, |raw| {
                    out.push(match dt {
                        DataType::U8 => u32::from(raw[0]),
                        DataType::U16 => u32::from(u16::from_le_bytes([raw[0], raw[1]])),
                        _ => u32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]),
                    })
                })?;
                out
            }
            None => (0..count as u32).collect(),
        };
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= count) {
            return Err(MeshError::FaceIndexOutOfRange {
                face: b.faces.len(),
                index: base.saturating_add(bad),
                vertex_count: b.vertices.len(),
            }
            .into());
        }
        let tri = |i: usize| -> [u32; 3] { [0, 1, 2].map(|k| slot[indices[i + k] as usize]) };
        match mode {
            Mode::Triangles => {
                b.reserve_faces(indices.len() as u64 / 3)?;
                for k in (0..indices.len() / 3).map(|t| 3 * t) {
                    b.push_face(tri(k))?;
                }
            }
            Mode::TriangleStrip => {
                for k in 0..indices.len().saturating_sub(2) {
                    let [p, q, r] = tri(k);
                    // Every other strip triangle is wound the other way.
                    b.push_face(if k % 2 == 0 { [p, q, r] } else { [q, p, r] })?;
                }
            }
            Mode::TriangleFan => {
                for k in 1..indices.len().saturating_sub(1) {
                    let at = |i: usize| slot[indices[i] as usize];
                    b.push_face([at(0), at(k), at(k + 1)])?;
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// Calls `f` with the raw bytes of each element of a non-sparse accessor, after checking that
/// every element lies inside its buffer view and the view inside its buffer.
fn for_each_element(
    acc: &Accessor,
    buffers: &[Vec<u8>],
    mut f: impl FnMut(&[u8]),
) -> Result<(), ImportError> {
    if acc.sparse().is_some() {
        return Err(malformed("sparse accessors are not supported"));
    }
    let view = acc
        .view()
        .ok_or_else(|| malformed("accessor without a buffer view"))?;
    let data = buffers
        .get(view.buffer().index())
        .ok_or_else(|| malformed("buffer view refers to a missing buffer"))?;
    let size = acc.size();
    let stride = view.stride().unwrap_or(size);
    let view_end = view.offset().checked_add(view.length());
    let Some(view_bytes) = view_end.and_then(|end| data.get(view.offset()..end)) else {
        return Err(malformed("buffer view outside its buffer"));
    };
    let count = acc.count();
    if count == 0 {
        return Ok(());
    }
    let last_end = (count - 1)
        .checked_mul(stride)
        .and_then(|x| x.checked_add(acc.offset()))
        .and_then(|x| x.checked_add(size));
    if stride < size || last_end.is_none_or(|e| e > view_bytes.len()) {
        return Err(malformed("accessor outside its buffer view"));
    }
    for i in 0..count {
        let start = acc.offset() + i * stride;
        f(&view_bytes[start..start + size]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A glTF with one triangle mesh instanced by two nodes, the second translated by +2 in x.
    fn two_instances() -> Vec<u8> {
        let mut bin = Vec::new();
        for c in [0f32, 0., 0., 1., 0., 0., 0., 1., 0.] {
            bin.extend(c.to_le_bytes());
        }
        for i in [0u16, 1, 2, 0] {
            bin.extend(i.to_le_bytes());
        }
        let b64 = base64::engine::general_purpose::STANDARD.encode(&bin);
        format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0,1]}}],
            "nodes":[{{"mesh":0}},{{"children":[2]}},{{"mesh":0,"translation":[2,0,0]}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}},
                         {{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}],
            "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
            "buffers":[{{"byteLength":44,"uri":"data:application/octet-stream;base64,{b64}"}}]}}"#
        )
        .into_bytes()
    }

    #[test]
    fn nodes_are_flattened_with_transforms() {
        let m = import(&two_instances(), None, &Limits::default()).unwrap();
        assert_eq!(m.faces(), &[[0, 1, 2], [3, 4, 5]]);
        assert_eq!(m.vertices()[4], Vec3::new(3.0, 0.0, 0.0));
    }

    #[test]
    fn lying_accessor_is_an_error() {
        let src = String::from_utf8(two_instances())
            .unwrap()
            .replace(r#""count":3,"type":"VEC3""#, r#""count":300,"type":"VEC3""#);
        assert!(matches!(
            import(src.as_bytes(), None, &Limits::default()),
            Err(ImportError::Malformed { .. })
        ));
        assert!(matches!(
            import(b"{}", None, &Limits::default()),
            Err(ImportError::Malformed { .. })
        ));
    }
}

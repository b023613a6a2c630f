//! Export to GLB (one node, one indexed triangle primitive), OBJ, binary PLY and binary STL.

use std::fmt::Write as _;

use glam::Vec3;

use crate::{ExportError, Mesh};

/// GLB chunk types.
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

pub(crate) fn glb(mesh: &Mesh) -> Result<Vec<u8>, ExportError> {
    let too_large = || ExportError::TooLarge { format: "GLB" };
    let nv = mesh.vertices().len();
    let nf = mesh.faces().len();
    let mut bin = Vec::with_capacity(nv * 12 + nf * 12);
    for v in mesh.vertices() {
        for c in v.to_array() {
            bin.extend(c.to_le_bytes());
        }
    }
    for f in mesh.faces() {
        for i in f {
            bin.extend(i.to_le_bytes());
        }
    }
    let json = if nf == 0 {
        // glTF forbids primitives without positions: an empty mesh is an empty scene.
        serde_json::json!({
            "asset": {"version": "2.0", "generator": "meshpad"},
            "scene": 0,
            "scenes": [{"nodes": []}],
        })
    } else {
        let (lo, hi) = mesh.bounds().unwrap_or((Vec3::ZERO, Vec3::ZERO));
        serde_json::json!({
            "asset": {"version": "2.0", "generator": "meshpad"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": nv, "type": "VEC3",
                 "min": lo.to_array(), "max": hi.to_array()},
                {"bufferView": 1, "componentType": 5125, "count": nf * 3, "type": "SCALAR"},
            ],
            "bufferViews": [
                {"buffer": 0, "byteOffset": 0, "byteLength": nv * 12, "target": 34962},
                {"buffer": 0, "byteOffset": nv * 12, "byteLength": nf * 12, "target": 34963},
            ],
            "buffers": [{"byteLength": bin.len()}],
        })
    };
    let mut json = json.to_string().into_bytes();
    // Chunks are 4-byte aligned: JSON padded with spaces, BIN with zeros.
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let has_bin = nf > 0;
    let total = 12 + 8 + json.len() + if has_bin { 8 + bin.len() } else { 0 };
    let total32 = u32::try_from(total).map_err(|_| too_large())?;
    let mut out = Vec::with_capacity(total);
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend(total32.to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(CHUNK_JSON.to_le_bytes());
    out.extend(&json);
    if has_bin {
        out.extend((bin.len() as u32).to_le_bytes());
        out.extend(CHUNK_BIN.to_le_bytes());
        out.extend(&bin);
    }
    Ok(out)
}

pub(crate) fn obj(mesh: &Mesh) -> Vec<u8> {
    let mut s = String::from("# meshpad\n");
    for v in mesh.vertices() {
        // `{}` on f32 prints the shortest string that parses back to the same value.
        let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
    }
    for f in mesh.faces() {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s.into_bytes()
}

pub(crate) fn ply(mesh: &Mesh) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment meshpad\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nelement face {}\n\
         property list uchar uint vertex_indices\nend_header\n",
        mesh.vertices().len(),
        mesh.faces().len()
    )
    .into_bytes();
    for v in mesh.vertices() {
        for c in v.to_array() {
            out.extend(c.to_le_bytes());
        }
    }
    for f in mesh.faces() {
        out.push(3);
        for i in f {
            out.extend(i.to_le_bytes());
        }
    }
    out
}

pub(crate) fn stl(mesh: &Mesh) -> Result<Vec<u8>, ExportError> {
    let tris: Vec<stl_io::Triangle> = mesh
        .faces()
        .iter()
        .map(|&f| {
            let [a, b, c] = mesh.triangle(f);
            let n = (b - a).cross(c - a).normalize_or_zero();
            stl_io::Triangle {
                normal: stl_io::Normal::new(n.to_array()),
                vertices: [a, b, c].map(|p| stl_io::Vertex::new(p.to_array())),
            }
        })
        .collect();
    if u32::try_from(tris.len()).is_err() {
        return Err(ExportError::TooLarge { format: "STL" });
    }
    let mut out = Vec::with_capacity(84 + 50 * tris.len());
    // Writing to a Vec cannot fail.
    stl_io::write_stl(&mut out, tris.iter())
        .map_err(|_| ExportError::TooLarge { format: "STL" })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use crate::io::{export_bytes, import_bytes, Format, Limits};
    use crate::{Mesh, Vec3};

    fn quad() -> Mesh {
        Mesh::new(
            vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(1.0, 1.0, 0.5),
                Vec3::new(0.0, 1.0, 0.25),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn every_export_format_reimports_identically() {
        let m = quad();
        for (ext, fmt) in [
            ("glb", Format::Gltf),
            ("obj", Format::Obj),
            ("ply", Format::Ply),
            ("stl", Format::Stl),
        ] {
            let bytes = export_bytes(&m, ext).unwrap();
            let back = import_bytes(&bytes, fmt, &Limits::default()).unwrap();
            assert_eq!(back, m, "{ext}");
        }
    }

    #[test]
    fn empty_mesh_exports_to_valid_glb() {
        let bytes = export_bytes(&Mesh::default(), "glb").unwrap();
        assert!(gltf::Gltf::from_slice(&bytes).is_ok());
        assert!(export_bytes(&Mesh::default(), "fbx").is_err());
    }
}

//! Export to OBJ (with flat normals, optionally texture coordinates), binary PLY and binary
//! STL. glTF is written in [`super::gltf_out`].

use std::fmt::Write as _;

use super::surface::{atlas, face_normal};
use crate::{ExportError, Mesh};

/// OBJ keeps positions and faces as they are (one `v` per vertex, in order): each face
/// refers to its own normal (`vn`, one per face) and, with `uv`, to one `vt` per corner, whose
/// `v` is flipped to OBJ's bottom-left origin.
pub(crate) fn obj(mesh: &Mesh, uv: bool) -> Result<Vec<u8>, ExportError> {
    let mut s = String::from("# meshpad\n");
    for v in mesh.vertices() {
        // `{}` on f32 prints the shortest string that parses back to the same value.
        let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
    }
    for &f in mesh.faces() {
        let n = face_normal(mesh.triangle(f));
        let _ = writeln!(s, "vn {} {} {}", n.x, n.y, n.z);
    }
    let uvs = if uv { Some(atlas(mesh)?) } else { None };
    for t in uvs.iter().flatten() {
        let _ = writeln!(s, "vt {} {}", t[0], 1.0 - t[1]);
    }
    for (i, f) in mesh.faces().iter().enumerate() {
        let n = i + 1;
        s.push('f');
        for (k, v) in f.iter().enumerate() {
            match uvs {
                Some(_) => {
                    let _ = write!(s, " {}/{}/{n}", v + 1, 3 * i + k + 1);
                }
                None => {
                    let _ = write!(s, " {}//{n}", v + 1);
                }
            }
        }
        s.push('\n');
    }
    Ok(s.into_bytes())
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
    use crate::io::{export_bytes, export_bytes_with, import_bytes, ExportOptions, Format, Limits};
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
        for uv in [false, true] {
            let options = ExportOptions { uv };
            for (ext, fmt) in [
                ("glb", Format::Gltf),
                ("gltf", Format::Gltf),
                ("obj", Format::Obj),
                ("ply", Format::Ply),
                ("stl", Format::Stl),
            ] {
                let bytes = export_bytes_with(&m, ext, &options).unwrap();
                let back = import_bytes(&bytes, fmt, &Limits::default()).unwrap();
                assert_eq!(back, m, "{ext} uv {uv}");
            }
        }
    }

    /// Per face corner: position, normal and (when present) texture coordinate.
    type Corners = (Vec<[f32; 3]>, Vec<[f32; 3]>, Option<Vec<[f32; 2]>>);

    /// The attributes of the one primitive of a GLB, read by the `gltf` crate.
    fn attributes(bytes: &[u8]) -> Corners {
        let g = gltf::Gltf::from_slice(bytes).unwrap();
        let mesh = g.document.meshes().next().unwrap();
        let prim = mesh.primitives().next().unwrap();
        assert!(prim.material().index().is_some(), "no material");
        let r = prim.reader(|_| g.blob.as_deref());
        let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
        let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
        let nrm: Vec<[f32; 3]> = r.read_normals().unwrap().collect();
        let uv = r.read_tex_coords(0).map(|t| {
            idx.iter()
                .map(|&i| t.clone().into_f32().nth(i as usize).unwrap())
                .collect()
        });
        (
            idx.iter().map(|&i| pos[i as usize]).collect(),
            idx.iter().map(|&i| nrm[i as usize]).collect(),
            uv,
        )
    }

    #[test]
    fn glb_carries_flat_normals_and_the_faces_positions_bit_for_bit() {
        let m = quad();
        for uv in [false, true] {
            let bytes = export_bytes_with(&m, "glb", &ExportOptions { uv }).unwrap();
            let (corners, normals, uvs) = attributes(&bytes);
            assert_eq!(corners.len(), 3 * m.faces().len());
            for (i, &f) in m.faces().iter().enumerate() {
                let tri = m.triangle(f);
                let n = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
                for k in 0..3 {
                    let bits = |a: [f32; 3]| a.map(f32::to_bits);
                    assert_eq!(bits(corners[3 * i + k]), bits(tri[k].to_array()));
                    // One normal per face: the corners of a face share it.
                    assert!(Vec3::from(normals[3 * i + k]).abs_diff_eq(n, 1e-6));
                }
            }
            assert_eq!(uvs.is_some(), uv);
        }
    }

    #[test]
    fn empty_mesh_exports_to_valid_glb() {
        let bytes = export_bytes(&Mesh::default(), "glb").unwrap();
        if let Err(e) = gltf::Gltf::from_slice(&bytes) {
            panic!("{e}: {}", String::from_utf8_lossy(&bytes));
        }
        assert!(export_bytes(&Mesh::default(), "fbx").is_err());
    }

    #[test]
    fn obj_faces_name_their_normals() {
        let text = String::from_utf8(export_bytes(&quad(), "obj").unwrap()).unwrap();
        assert_eq!(text.lines().filter(|l| l.starts_with("vn ")).count(), 2);
        assert!(text.contains("\nf 1//1 2//1 3//1\n"), "{text}");
        let uv = export_bytes_with(&quad(), "obj", &ExportOptions { uv: true }).unwrap();
        let uv = String::from_utf8(uv).unwrap();
        assert_eq!(uv.lines().filter(|l| l.starts_with("vt ")).count(), 6);
        assert!(uv.contains("\nf 1/4/2 3/5/2 4/6/2\n"), "{uv}");
    }
}

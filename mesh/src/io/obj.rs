//! Wavefront OBJ import via `tobj` (positions only; materials are not loaded).

use std::io::Cursor;

use glam::Vec3;

use crate::io::builder::Builder;
use crate::io::Limits;
use crate::ImportError;

pub(crate) fn import(bytes: &[u8], limits: &Limits) -> Result<crate::Mesh, ImportError> {
    // Count declarations before tobj allocates: one `v` line is one vertex, an `f` line of n
    // corners is at least n - 2 triangles.
    let mut vertex_lines = 0u64;
    let mut face_estimate = 0u64;
    let mut line_elements = false;
    for line in bytes.split(|&b| b == b'\n') {
        let mut words = line
            .split(|b| b.is_ascii_whitespace())
            .filter(|w| !w.is_empty());
        match words.next() {
            Some(b"v") => vertex_lines += 1,
            Some(b"f") => face_estimate += (words.count() as u64).saturating_sub(2),
            Some(b"l") | Some(b"p") => line_elements = true,
            _ => {}
        }
    }
    if vertex_lines > limits.max_vertices as u64 {
        return Err(ImportError::TooManyVertices {
            count: vertex_lines,
            limit: limits.max_vertices,
        });
    }
    if face_estimate > limits.max_faces as u64 {
        return Err(ImportError::TooManyFaces {
            count: face_estimate,
            limit: limits.max_faces,
        });
    }
    let options = tobj::LoadOptions {
        single_index: false,
        triangulate: false,
        ignore_points: false,
        ignore_lines: false,
    };
    let (models, _materials) = tobj::load_obj_buf(&mut Cursor::new(bytes), &options, |_| {
        // Materials are irrelevant to geometry; never touch the file system for them.
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| ImportError::Malformed {
        format: "OBJ",
        message: e.to_string(),
    })?;
    let mut b = Builder::for_input(limits, bytes.len());
    for model in &models {
        let m = &model.mesh;
        let base = b.vertices.len() as u32;
        b.reserve_vertices(m.positions.len() as u64 / 3)?;
        for p in m.positions.chunks_exact(3) {
            b.push_vertex(Vec3::new(p[0], p[1], p[2]))?;
        }
        let count = (m.positions.len() / 3) as u32;
        let mut corners = Vec::new();
        let mut push = |b: &mut Builder, idx: &[u32]| -> Result<(), ImportError> {
            corners.clear();
            for &i in idx {
                if i >= count {
                    return Err(ImportError::Malformed {
                        format: "OBJ",
                        message: format!("face index {} out of range", i as u64 + 1),
                    });
                }
                corners.push(base + i);
            }
            b.push_polygon(&corners)
        };
        if m.face_arities.is_empty() {
            // All triangles.
            for tri in m.indices.chunks(3) {
                push(&mut b, tri)?;
            }
        } else {
            let mut start = 0usize;
            for &arity in &m.face_arities {
                let end = start.saturating_add(arity as usize);
                let Some(idx) = m.indices.get(start..end) else {
                    return Err(ImportError::Malformed {
                        format: "OBJ",
                        message: "face list shorter than its arities".into(),
                    });
                };
                push(&mut b, idx)?;
                start = end;
            }
        }
    }
    // tobj drops objects without faces: report what the file held.
    b.saw_lines |= line_elements;
    if b.faces.is_empty() && !b.saw_lines && vertex_lines > 0 {
        return Err(ImportError::PointCloud {
            vertices: vertex_lines as usize,
        });
    }
    b.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quads_negative_indices_and_multiple_objects() {
        let src = b"o a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\no b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf -3 -2 -1\n";
        let m = import(src, &Limits::default()).unwrap();
        assert_eq!(m.vertices().len(), 7);
        assert_eq!(m.faces().len(), 3);
        assert!(m.faces().iter().all(|f| f.iter().all(|&i| i < 7)));
    }

    #[test]
    fn typed_errors() {
        let l = Limits::default();
        assert!(matches!(
            import(b"v 0 0 0\nv 1 0 0\n", &l),
            Err(ImportError::PointCloud { vertices: 2 })
        ));
        assert!(matches!(
            import(b"v 0 0 0\nv 1 0 0\nl 1 2\n", &l),
            Err(ImportError::LinesOnly)
        ));
        assert!(matches!(
            import(b"v 0 0 0\nf 1 2 9\n", &l),
            Err(ImportError::Malformed { .. })
        ));
        let small = Limits {
            max_vertices: 1,
            ..l
        };
        assert!(matches!(
            import(b"v 0 0 0\nv 1 0 0\n", &small),
            Err(ImportError::TooManyVertices { .. })
        ));
    }
}

//! Object File Format (ascii OFF, COFF, NOFF, STOFF and combinations) import, parsed here.

use glam::Vec3;

use crate::io::builder::Builder;
use crate::io::Limits;
use crate::ImportError;

fn malformed(message: impl Into<String>) -> ImportError {
    ImportError::Malformed {
        format: "OFF",
        message: message.into(),
    }
}

pub(crate) fn import(bytes: &[u8], limits: &Limits) -> Result<crate::Mesh, ImportError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|_| malformed("not ascii text (binary OFF is not supported)"))?;
    // Non-empty lines with comments stripped; each vertex and face is one line (vertices may
    // carry colours, faces colours after their indices).
    let mut lines = text
        .lines()
        .map(|l| l.split('#').next().unwrap_or_default().trim())
        .filter(|l| !l.is_empty());
    let first = lines.next().ok_or(ImportError::Empty)?;
    let mut words: Vec<&str> = first.split_whitespace().collect();
    if let Some(head) = words.first().copied() {
        if let Some(prefix) = head.strip_suffix("OFF") {
            if prefix.contains('4') || prefix.contains('n') {
                return Err(malformed(format!("{head} (non-3D OFF) is not supported")));
            }
            words.remove(0);
            if words.first() == Some(&"BINARY") {
                return Err(malformed("binary OFF is not supported"));
            }
            if words.is_empty() {
                words = lines
                    .next()
                    .ok_or_else(|| malformed("missing counts"))?
                    .split_whitespace()
                    .collect();
            }
        }
    }
    let count = |k: usize, what: &str| -> Result<u64, ImportError> {
        words
            .get(k)
            .and_then(|w| w.parse::<u64>().ok())
            .ok_or_else(|| malformed(format!("missing or invalid {what} count")))
    };
    let (nv, nf) = (count(0, "vertex")?, count(1, "face")?);
    let mut b = Builder::for_input(limits, bytes.len());
    b.reserve_vertices(nv)?;
    // Each face is at least one triangle; the exact count is checked as faces are added.
    b.reserve_faces(nf)?;
    for k in 0..nv {
        let line = lines
            .next()
            .ok_or_else(|| malformed(format!("expected {nv} vertices, found {k}")))?;
        let mut c = [0f32; 3];
        let mut it = line.split_whitespace();
        for x in &mut c {
            *x = it
                .next()
                .and_then(|w| w.parse().ok())
                .ok_or_else(|| malformed(format!("vertex {k} needs three numbers")))?;
        }
        b.push_vertex(Vec3::from_array(c))?;
    }
    let mut corners = Vec::new();
    for k in 0..nf {
        let line = lines
            .next()
            .ok_or_else(|| malformed(format!("expected {nf} faces, found {k}")))?;
        let mut it = line.split_whitespace();
        let n: usize = it
            .next()
            .and_then(|w| w.parse().ok())
            .ok_or_else(|| malformed(format!("face {k} has no corner count")))?;
        corners.clear();
        for _ in 0..n {
            let i: u32 = it
                .next()
                .and_then(|w| w.parse().ok())
                .ok_or_else(|| malformed(format!("face {k} has fewer than {n} valid indices")))?;
            corners.push(i);
        }
        b.push_polygon(&corners)?;
    }
    b.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_with_quads_colours_and_comments() {
        let src = "OFF # a cube\n8 6 12\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n0 0 1\n1 0 1\n0 1 1\n1 1 1 255 0 0\n\
                   4 0 1 3 2\n4 4 5 7 6\n4 0 1 5 4\n4 2 3 7 6\n4 0 2 6 4\n4 1 3 7 5 0.5 0.5 0.5\n";
        let m = import(src.as_bytes(), &Limits::default()).unwrap();
        assert_eq!((m.vertices().len(), m.faces().len()), (8, 12));
    }

    #[test]
    fn huge_declared_counts_fail_before_allocating() {
        let src = b"OFF\n353535235358 6 0\n0 0 0\n";
        assert!(matches!(
            import(src, &Limits::default()),
            Err(ImportError::TooManyVertices { .. })
        ));
        assert!(matches!(
            import(b"OFF\n3 4\n0 0 0\n", &Limits::default()),
            Err(ImportError::Malformed { .. })
        ));
        assert!(matches!(
            import(b"OFF\n2 0 0\n0 0 0\n1 1 1\n", &Limits::default()),
            Err(ImportError::PointCloud { .. })
        ));
    }
}

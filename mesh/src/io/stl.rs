//! STL import, ascii and binary, read here: `stl_io` decides between the two by a `solid `
//! prefix alone (binary exporters write it too; some ascii files have a tab), so detection is by
//! size (a binary file is exactly 84 + 50 n bytes) and both parsers are a few lines. Corners with
//! bit-identical positions are welded, since STL stores every triangle separately.

use std::collections::HashMap;

use glam::Vec3;

use crate::io::builder::Builder;
use crate::io::Limits;
use crate::ImportError;

fn malformed(message: impl Into<String>) -> ImportError {
    ImportError::Malformed {
        format: "STL",
        message: message.into(),
    }
}

/// Welds bit-identical corners while adding triangles.
struct Welder<'a> {
    b: Builder<'a>,
    index: HashMap<[u32; 3], u32>,
}

impl Welder<'_> {
    fn vertex(&mut self, p: [f32; 3]) -> Result<u32, ImportError> {
        // +0.0 and -0.0 are the same point.
        let key = p.map(|c| if c == 0.0 { 0 } else { c.to_bits() });
        if let Some(&i) = self.index.get(&key) {
            return Ok(i);
        }
        let i = self.b.vertices.len() as u32;
        self.b.push_vertex(Vec3::from_array(p))?;
        self.index.insert(key, i);
        Ok(i)
    }

    fn triangle(&mut self, t: [[f32; 3]; 3]) -> Result<(), ImportError> {
        let f = [self.vertex(t[0])?, self.vertex(t[1])?, self.vertex(t[2])?];
        self.b.push_face(f)
    }
}

fn is_binary(bytes: &[u8]) -> bool {
    let declared = bytes
        .get(80..84)
        .map(|c| u64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]])));
    let exact = declared.is_some_and(|n| 84 + 50 * n == bytes.len() as u64);
    let ascii_like = bytes.trim_ascii_start().starts_with(b"solid")
        && bytes.windows(5).take(1024).any(|w| w == b"facet");
    exact || !ascii_like
}

pub(crate) fn import(bytes: &[u8], limits: &Limits) -> Result<crate::Mesh, ImportError> {
    let mut w = Welder {
        b: Builder::for_input(limits, bytes.len()),
        index: HashMap::new(),
    };
    if is_binary(bytes) {
        let Some(c) = bytes.get(80..84) else {
            return Err(malformed("shorter than the 84-byte binary header"));
        };
        let n = u64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        w.b.reserve_faces(n)?;
        if 84 + 50 * n > bytes.len() as u64 {
            return Err(malformed(format!(
                "binary STL declares {n} triangles but holds {}",
                (bytes.len() - 84) / 50
            )));
        }
        for rec in bytes[84..].chunks_exact(50).take(n as usize) {
            let f = |k: usize| {
                let o = 12 + 4 * k;
                f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]])
            };
            w.triangle([[f(0), f(1), f(2)], [f(3), f(4), f(5)], [f(6), f(7), f(8)]])?;
        }
    } else {
        // Ascii: every `vertex x y z` is a corner, three make a triangle. Parsed here because
        // `stl_io` insists on "solid " with a space, and files with a tab exist.
        let text = std::str::from_utf8(bytes).map_err(|_| malformed("ascii STL is not UTF-8"))?;
        let mut words = text.split_ascii_whitespace();
        let mut corners = [[0f32; 3]; 3];
        let mut k = 0;
        while let Some(word) = words.next() {
            if word != "vertex" {
                continue;
            }
            for c in &mut corners[k] {
                *c = words
                    .next()
                    .and_then(|w| w.parse().ok())
                    .ok_or_else(|| malformed("vertex needs three numbers"))?;
            }
            k += 1;
            if k == 3 {
                w.triangle(corners)?;
                k = 0;
            }
        }
        if k != 0 {
            return Err(malformed("vertex count is not a multiple of 3"));
        }
    }
    w.b.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_and_binary_weld() {
        let tab = b"solid\tx\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n";
        assert_eq!(import(tab, &Limits::default()).unwrap().faces().len(), 1);
        let ascii = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\n\
                      facet normal 0 0 1\nouter loop\nvertex 1 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        let m = import(ascii, &Limits::default()).unwrap();
        assert_eq!((m.vertices().len(), m.faces().len()), (4, 2));
        // Binary with a misleading "solid" header.
        let mut bin = b"solid fake".to_vec();
        bin.resize(80, 0);
        bin.extend(1u32.to_le_bytes());
        for c in [0f32, 0., 1., 0., 0., 0., 1., 0., 0., 0., 1., 0.] {
            bin.extend(c.to_le_bytes());
        }
        bin.extend([0, 0]);
        let m = import(&bin, &Limits::default()).unwrap();
        assert_eq!(m.faces(), &[[0, 1, 2]]);
        bin.truncate(100);
        assert!(matches!(
            import(&bin, &Limits::default()),
            Err(ImportError::Malformed { .. })
        ));
    }
}

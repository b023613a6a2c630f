//! Stanford PLY import (ascii, binary little and big endian), parsed here so that the limits
//! apply between the header and the payload.
//!
//! The `vertex` element's `x`, `y`, `z` properties and the `face` element's `vertex_indices`
//! (or `vertex_index`) list are read; every other element and property is skipped.

use glam::Vec3;

use crate::io::builder::Builder;
use crate::io::Limits;
use crate::ImportError;

/// Longest list accepted in one face; larger counts are certainly corrupt.
const MAX_LIST: u64 = 1 << 16;

fn malformed(message: impl Into<String>) -> ImportError {
    ImportError::Malformed {
        format: "PLY",
        message: message.into(),
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Prop {
    Scalar(Scalar),
    List(Scalar, Scalar),
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    props: Vec<(String, Prop)>,
}

/// Reads values from the payload in the file's encoding.
struct Body<'a> {
    encoding: Encoding,
    bytes: &'a [u8],
    pos: usize,
}

impl Body<'_> {
    fn value(&mut self, s: Scalar) -> Result<f64, ImportError> {
        if self.encoding == Encoding::Ascii {
            return self.ascii_value();
        }
        let n = s.size();
        let raw = self
            .bytes
            .get(self.pos..self.pos + n)
            .ok_or_else(|| malformed("unexpected end of binary data"))?;
        self.pos += n;
        let mut buf = [0u8; 8];
        buf[..n].copy_from_slice(raw);
        if self.encoding == Encoding::Big {
            buf[..n].reverse();
        }
        // buf now holds the little-endian bytes of the value.
        let b2 = [buf[0], buf[1]];
        let b4 = [buf[0], buf[1], buf[2], buf[3]];
        Ok(match s {
            Scalar::I8 => f64::from(buf[0] as i8),
            Scalar::U8 => f64::from(buf[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes(b2)),
            Scalar::U16 => f64::from(u16::from_le_bytes(b2)),
            Scalar::I32 => f64::from(i32::from_le_bytes(b4)),
            Scalar::U32 => f64::from(u32::from_le_bytes(b4)),
            Scalar::F32 => f64::from(f32::from_le_bytes(b4)),
            Scalar::F64 => f64::from_le_bytes(buf),
        })
    }

    fn ascii_value(&mut self) -> Result<f64, ImportError> {
        let rest = &self.bytes[self.pos..];
        let start = rest
            .iter()
            .position(|b| !b.is_ascii_whitespace())
            .ok_or_else(|| malformed("unexpected end of ascii data"))?;
        let len = rest[start..]
            .iter()
            .position(|b| b.is_ascii_whitespace())
            .unwrap_or(rest.len() - start);
        let word = &rest[start..start + len];
        self.pos += start + len;
        std::str::from_utf8(word)
            .ok()
            .and_then(|w| w.parse::<f64>().ok())
            .ok_or_else(|| {
                malformed(format!(
                    "invalid number {:?}",
                    String::from_utf8_lossy(word)
                ))
            })
    }

    fn count(&mut self, s: Scalar) -> Result<u64, ImportError> {
        let v = self.value(s)?;
        if v.fract() != 0.0 || !(0.0..=MAX_LIST as f64).contains(&v) {
            return Err(malformed(format!("invalid list length {v}")));
        }
        Ok(v as u64)
    }

    fn index(&mut self, s: Scalar) -> Result<u32, ImportError> {
        let v = self.value(s)?;
        if v.fract() != 0.0 || !(0.0..=f64::from(u32::MAX)).contains(&v) {
            return Err(malformed(format!("invalid vertex index {v}")));
        }
        Ok(v as u32)
    }

    fn skip(&mut self, p: Prop) -> Result<(), ImportError> {
        match p {
            Prop::Scalar(s) => self.value(s).map(drop),
            Prop::List(c, s) => {
                let n = self.count(c)?;
                for _ in 0..n {
                    self.value(s)?;
                }
                Ok(())
            }
        }
    }
}

/// Parses the header; returns the encoding, the elements and the payload offset.
fn header(bytes: &[u8]) -> Result<(Encoding, Vec<Element>, usize), ImportError> {
    const END: &[u8] = b"end_header";
    let end = bytes
        .windows(END.len())
        .position(|w| w == END)
        .ok_or_else(|| malformed("no end_header"))?;
    let mut body = end + END.len();
    // The payload starts after the end_header line's terminator (\n or \r\n).
    if bytes.get(body) == Some(&b'\r') {
        body += 1;
    }
    if bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let text = String::from_utf8_lossy(&bytes[..end]);
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(malformed("missing `ply` magic"));
    }
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, _version] => {
                encoding = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Little,
                    "binary_big_endian" => Encoding::Big,
                    other => return Err(malformed(format!("unknown format {other}"))),
                })
            }
            ["element", name, count] => elements.push(Element {
                name: (*name).to_string(),
                count: count
                    .parse()
                    .map_err(|_| malformed(format!("invalid element count {count}")))?,
                props: Vec::new(),
            }),
            ["property", "list", c, t, name] => {
                let (Some(c), Some(t)) = (Scalar::parse(c), Scalar::parse(t)) else {
                    return Err(malformed(format!("bad list property: {line}")));
                };
                elements
                    .last_mut()
                    .ok_or_else(|| malformed("property before any element"))?
                    .props
                    .push(((*name).to_string(), Prop::List(c, t)));
            }
            ["property", t, name] => {
                let t =
                    Scalar::parse(t).ok_or_else(|| malformed(format!("bad property: {line}")))?;
                elements
                    .last_mut()
                    .ok_or_else(|| malformed("property before any element"))?
                    .props
                    .push(((*name).to_string(), Prop::Scalar(t)));
            }
            // Some exporters write free text (an unprefixed comment) into the header; anything
            // that is not a format, element or property line carries no structure.
            _ => {}
        }
    }
    let encoding = encoding.ok_or_else(|| malformed("missing format line"))?;
    Ok((encoding, elements, body))
}

pub(crate) fn import(bytes: &[u8], limits: &Limits) -> Result<crate::Mesh, ImportError> {
    let (encoding, elements, start) = header(bytes)?;
    let mut b = Builder::for_input(limits, bytes.len());
    // All limits are checked against the declared counts before any payload is read.
    for e in &elements {
        match e.name.as_str() {
            "vertex" => b.reserve_vertices(e.count)?,
            "face" => b.reserve_faces(e.count)?,
            _ => {}
        }
    }
    let mut body = Body {
        encoding,
        bytes,
        pos: start,
    };
    let mut saw_edges = false;
    let mut corners = Vec::new();
    for e in &elements {
        match e.name.as_str() {
            "vertex" => {
                let axis = |n: &str| {
                    e.props
                        .iter()
                        .position(|(p, t)| p == n && matches!(t, Prop::Scalar(_)))
                };
                let (Some(x), Some(y), Some(z)) = (axis("x"), axis("y"), axis("z")) else {
                    return Err(malformed("vertex element lacks scalar x, y, z"));
                };
                for _ in 0..e.count {
                    let mut c = [0f32; 3];
                    for (k, (_, p)) in e.props.iter().enumerate() {
                        match (*p, [x, y, z].iter().position(|&a| a == k)) {
                            (Prop::Scalar(s), Some(axis)) => c[axis] = body.value(s)? as f32,
                            (p, _) => body.skip(p)?,
                        }
                    }
                    b.push_vertex(Vec3::from_array(c))?;
                }
            }
            "face" => {
                let list = e.props.iter().position(|(p, t)| {
                    (p == "vertex_indices" || p == "vertex_index") && matches!(t, Prop::List(..))
                });
                let Some(list) = list else {
                    return Err(malformed("face element lacks a vertex_indices list"));
                };
                for _ in 0..e.count {
                    for (k, (_, p)) in e.props.iter().enumerate() {
                        match *p {
                            Prop::List(c, s) if k == list => {
                                let n = body.count(c)?;
                                corners.clear();
                                for _ in 0..n {
                                    corners.push(body.index(s)?);
                                }
                                b.push_polygon(&corners)?;
                            }
                            p => body.skip(p)?,
                        }
                    }
                }
            }
            other => {
                saw_edges |= other == "edge";
                // Bound the work of skipping: each instance reads at least one byte or word.
                if e.count > bytes.len() as u64 {
                    return Err(malformed(format!(
                        "element {other} count exceeds file size"
                    )));
                }
                for _ in 0..e.count {
                    for (_, p) in &e.props {
                        body.skip(*p)?;
                    }
                }
            }
        }
    }
    b.saw_lines |= saw_edges;
    b.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn binary(big: bool) -> Vec<u8> {
        let fmt = if big {
            "binary_big_endian"
        } else {
            "binary_little_endian"
        };
        let mut v = format!(
            "ply\nformat {fmt} 1.0\ncomment x\nelement vertex 4\nproperty float x\nproperty float y\n\
             property float z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        )
        .into_bytes();
        for p in [[0f32, 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]] {
            for c in p {
                v.extend(if big {
                    c.to_be_bytes()
                } else {
                    c.to_le_bytes()
                });
            }
            v.push(7);
        }
        v.push(4);
        for i in [0i32, 1, 2, 3] {
            v.extend(if big {
                i.to_be_bytes()
            } else {
                i.to_le_bytes()
            });
        }
        v
    }

    #[test]
    fn ascii_and_binary() {
        let src = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n\
                    element face 1\nproperty list uchar uint vertex_index\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        let m = import(src, &Limits::default()).unwrap();
        assert_eq!(m.faces(), &[[0, 1, 2]]);
        for big in [false, true] {
            let m = import(&binary(big), &Limits::default()).unwrap();
            assert_eq!(m.faces().len(), 2);
            assert_eq!(m.vertices()[2], Vec3::new(1.0, 1.0, 0.0));
        }
    }

    #[test]
    fn errors() {
        let l = Limits::default();
        let mut truncated = binary(false);
        truncated.truncate(truncated.len() - 3);
        assert!(matches!(
            import(&truncated, &l),
            Err(ImportError::Malformed { .. })
        ));
        let cloud = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n";
        assert!(matches!(
            import(cloud, &l),
            Err(ImportError::PointCloud { vertices: 1 })
        ));
        let huge =
            b"ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\nend_header\n";
        assert!(matches!(
            import(huge, &l),
            Err(ImportError::TooManyVertices { .. })
        ));
    }
}

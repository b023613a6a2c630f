//! Adjacent Mesh Tokenization (MeshAnything V2), sequence layout `amt-v1`.
//!
//! # Layout `amt-v1`
//!
//! Vocabulary of [`VOCAB_SIZE`] = 132 ids: [`BOS`] = 0, [`EOS`] = 1, [`PAD`] = 2, grid
//! coordinates `bin + 3` ([`COORD_OFFSET`]..=130), the split marker `&` = [`SPLIT`] = 131.
//!
//! [`tokenize`] serialises a [`QuantizedMesh`] (128-bin grid, cleaned, vertices sorted z-y-x,
//! faces sorted) into runs of vertices, each vertex three coordinate tokens in x, y, z order:
//!
//! 1. a run starts with the smallest unvisited face and emits its three vertices;
//! 2. then, with `(u, v)` the last two emitted vertices, the common neighbours of `u` and `v` in
//!    the vertex-adjacency graph are tried in ascending index order; the first `w` for which
//!    `{u, v, w}` is an unvisited face is emitted and that face is marked visited;
//! 3. when no neighbour closes a face, `&` is emitted and a new run starts at step 1. The
//!    sequence never ends with `&`.
//!
//! The output carries no [`BOS`]/[`EOS`]: the sequence layouts of the models (see
//! `engine/MODEL_SPEC.md`) place them. [`detokenize`] decodes: within a run, every vertex after
//! the second closes the face `(v[k-2], v[k-1], v[k])`; the result is cleaned exactly as
//! [`QuantizedMesh::from_grid`] cleans, so `detokenize(tokenize(m)) == m` for every cleaned `m`.
//!
//! Position-in-run ids ([`run_ids`], 10 entries): 0 bos, 1 eos, 2 pad, 3 `&`; the x, y, z tokens
//! of the first three vertices of a run get 4, 5, 6; every later vertex gets 7, 8, 9. A run
//! restarts after every `&` and every `bos`.
//!
//! The layout's name, [`LAYOUT_VERSION`], changes whenever any of the above does.

use crate::{QuantizedMesh, TokenError};

/// Beginning of sequence.
pub const BOS: u16 = 0;
/// End of sequence.
pub const EOS: u16 = 1;
/// Padding.
pub const PAD: u16 = 2;
/// Token id of grid bin 0; bin `b` is `b + COORD_OFFSET`.
pub const COORD_OFFSET: u16 = 3;
/// The split marker `&` that ends a run.
pub const SPLIT: u16 = 131;
/// Number of token ids.
pub const VOCAB_SIZE: usize = 132;
/// Name of the sequence layout described in this module's documentation.
pub const LAYOUT_VERSION: &str = "amt-v1";
/// Number of distinct position-in-run ids produced by [`run_ids`].
pub const RUN_VOCAB: usize = 10;

/// A tokenized mesh.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Tokens {
    /// Coordinate and `&` tokens, without bos/eos.
    pub tokens: Vec<u16>,
    /// For each token, the index in the [`QuantizedMesh`] of the vertex it encodes; `None` for
    /// `&`.
    pub vertex_of_token: Vec<Option<u32>>,
}

/// True for coordinate token ids.
pub fn is_coordinate(token: u16) -> bool {
    (COORD_OFFSET..SPLIT).contains(&token)
}

/// Serialises a quantized mesh with Adjacent Mesh Tokenization (see the module docs).
pub fn tokenize(mesh: &QuantizedMesh) -> Tokens {
    let faces = mesh.faces();
    let vertices = mesh.vertices();
    // Faces by edge: one sorted table of (edge lo, edge hi, third vertex, face). The faces on
    // an edge are a contiguous range, in ascending third vertex, so "the first common
    // neighbour in ascending order that closes an unvisited face" is the first unvisited entry.
    let mut by_edge: Vec<(u32, u32, u32, usize)> = Vec::with_capacity(faces.len() * 3);
    for (fi, &[a, b, c]) in faces.iter().enumerate() {
        by_edge.extend([(a, b, c, fi), (a, c, b, fi), (b, c, a, fi)]);
    }
    by_edge.sort_unstable();
    let mut visited = vec![false; faces.len()];
    let mut out = Tokens::default();
    let emit = |out: &mut Tokens, v: u32| {
        let q = vertices[v as usize];
        for c in q {
            out.tokens.push(u16::from(c) + COORD_OFFSET);
            out.vertex_of_token.push(Some(v));
        }
    };
    let mut next_start = 0usize;
    loop {
        while next_start < faces.len() && visited[next_start] {
            next_start += 1;
        }
        let Some(&[a, b, c]) = faces.get(next_start) else {
            break;
        };
        if !out.tokens.is_empty() {
            out.tokens.push(SPLIT);
            out.vertex_of_token.push(None);
        }
        visited[next_start] = true;
        for v in [a, b, c] {
            emit(&mut out, v);
        }
        let (mut u, mut v) = (b, c);
        loop {
            let (lo, hi) = (u.min(v), u.max(v));
            let start = by_edge.partition_point(|e| (e.0, e.1) < (lo, hi));
            let next = by_edge[start..]
                .iter()
                .take_while(|e| (e.0, e.1) == (lo, hi))
                .find(|e| !visited[e.3])
                .map(|e| (e.2, e.3));
            let Some((w, fi)) = next else {
                break;
            };
            visited[fi] = true;
            emit(&mut out, w);
            (u, v) = (v, w);
        }
    }
    out
}

/// Decodes a token sequence into a cleaned quantized mesh.
///
/// Accepts an optional leading [`BOS`] and an optional trailing [`EOS`], which may be followed
/// by [`PAD`]s. Anything malformed (ids outside the vocabulary, control tokens elsewhere, a run
/// cut inside a vertex, a run of fewer than 3 vertices, a leading, doubled or trailing `&`) is a
/// [`TokenError`]; this function never panics. The empty sequence decodes to the empty mesh.
pub fn detokenize(tokens: &[u16]) -> Result<QuantizedMesh, TokenError> {
    if let Some((position, &token)) = tokens
        .iter()
        .enumerate()
        .find(|(_, &t)| usize::from(t) >= VOCAB_SIZE)
    {
        return Err(TokenError::OutOfVocabulary { position, token });
    }
    let start = usize::from(tokens.first() == Some(&BOS));
    let mut end = tokens.len();
    // Trailing pads are only allowed after an eos.
    let mut trimmed = end;
    while trimmed > start && tokens[trimmed - 1] == PAD {
        trimmed -= 1;
    }
    if trimmed > start && tokens[trimmed - 1] == EOS {
        end = trimmed - 1;
    }
    let body = &tokens[start..end];
    if body.is_empty() {
        return Ok(QuantizedMesh::empty());
    }
    let mut vertices: Vec<[u8; 3]> = Vec::with_capacity(body.len() / 3);
    let mut faces: Vec<[u32; 3]> = Vec::with_capacity(body.len() / 3);
    let mut run: Vec<u8> = Vec::new();
    let mut finish_run = |run: &mut Vec<u8>, position: usize| -> Result<(), TokenError> {
        if !run.len().is_multiple_of(3) {
            return Err(TokenError::TruncatedVertex { position });
        }
        let count = run.len() / 3;
        if count < 3 {
            return Err(TokenError::ShortRun {
                position,
                vertices: count,
            });
        }
        // Vertex count is bounded by the token count, far below u32::MAX for any slice that
        // fits in memory on 32-bit targets only after a check.
        let first = u32::try_from(vertices.len()).map_err(|_| TokenError::ShortRun {
            position,
            vertices: count,
        })?;
        for v in run.chunks_exact(3) {
            vertices.push([v[0], v[1], v[2]]);
        }
        for k in 2..count as u32 {
            faces.push([first + k - 2, first + k - 1, first + k]);
        }
        run.clear();
        Ok(())
    };
    for (offset, &t) in body.iter().enumerate() {
        let position = start + offset;
        if t == SPLIT {
            finish_run(&mut run, position)?;
        } else if is_coordinate(t) {
            // Coordinate ids are 3..=130, so the bin fits u8.
            run.push((t - COORD_OFFSET) as u8);
        } else {
            return Err(TokenError::MisplacedControl { position, token: t });
        }
    }
    finish_run(&mut run, end)?;
    // Bins are < 128 and indices in range by construction.
    QuantizedMesh::from_grid(vertices, faces).map_err(|_| TokenError::ShortRun {
        position: end,
        vertices: 0,
    })
}

/// Position-in-run ids of a token sequence (see the module docs); one id per token.
///
/// A run restarts after every `&` and every `bos`. Ids outside the vocabulary get the pad id
/// (2), so the result is always a valid index into a 10-entry embedding.
pub fn run_ids(tokens: &[u16]) -> Vec<u8> {
    let mut in_run = 0usize;
    tokens
        .iter()
        .map(|&t| match t {
            BOS => {
                in_run = 0;
                0
            }
            EOS => 1,
            SPLIT => {
                in_run = 0;
                3
            }
            t if is_coordinate(t) => {
                let axis = (in_run % 3) as u8;
                let first_three = in_run < 9;
                in_run += 1;
                if first_three {
                    4 + axis
                } else {
                    7 + axis
                }
            }
            _ => 2,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles sharing an edge, plus one disjoint triangle.
    fn sample() -> QuantizedMesh {
        QuantizedMesh::from_grid(
            vec![
                [0, 0, 0],
                [10, 0, 0],
                [0, 10, 0],
                [10, 10, 0],
                [50, 50, 50],
                [60, 50, 50],
                [50, 60, 50],
            ],
            vec![[0, 1, 2], [1, 3, 2], [4, 5, 6]],
        )
        .unwrap()
    }

    #[test]
    fn strip_and_split() {
        let q = sample();
        let t = tokenize(&q);
        // Run 1: face [0,1,2] then vertex 3 closes [1,2,3]; "&"; run 2: the third face.
        assert_eq!(t.tokens.len(), 4 * 3 + 1 + 3 * 3);
        assert_eq!(t.tokens[12], SPLIT);
        assert_eq!(t.vertex_of_token[12], None);
        let verts: Vec<u32> = t
            .vertex_of_token
            .iter()
            .flatten()
            .step_by(3)
            .copied()
            .collect();
        assert_eq!(verts, vec![0, 1, 2, 3, 4, 5, 6]);
        assert_eq!(&t.tokens[..3], &[3, 3, 3]);
        assert_eq!(detokenize(&t.tokens).unwrap(), q);
        let mut framed = vec![BOS];
        framed.extend(&t.tokens);
        framed.extend([EOS, PAD, PAD]);
        assert_eq!(detokenize(&framed).unwrap(), q);
    }

    #[test]
    fn smallest_third_vertex_wins_on_a_shared_edge() {
        // Edge (1, 2) is shared by faces with third vertices 0, 3 and 4. The run starts at
        // [0, 1, 2], continues with 3 (smaller than 4), then splits and starts [1, 2, 4].
        // Vertices are given in z-y-x order already, so grid indices equal these indices.
        let q = QuantizedMesh::from_grid(
            vec![[0, 0, 0], [5, 0, 0], [0, 5, 0], [5, 5, 0], [2, 2, 9]],
            vec![[0, 1, 2], [1, 2, 3], [1, 2, 4]],
        )
        .unwrap();
        assert_eq!(q.faces(), &[[0, 1, 2], [1, 2, 3], [1, 2, 4]]);
        let t = tokenize(&q);
        let order: Vec<Option<u32>> = t
            .vertex_of_token
            .chunks(1)
            .map(|c| c[0])
            .collect::<Vec<_>>()
            .split(|v| v.is_none())
            .flat_map(|run| {
                let mut vs: Vec<Option<u32>> = run.iter().step_by(3).copied().collect();
                vs.push(None);
                vs
            })
            .collect();
        assert_eq!(
            order,
            vec![
                Some(0),
                Some(1),
                Some(2),
                Some(3),
                None,
                Some(1),
                Some(2),
                Some(4),
                None
            ]
        );
        assert_eq!(detokenize(&t.tokens).unwrap(), q);
    }

    #[test]
    fn run_ids_follow_layout() {
        let t = tokenize(&sample());
        let mut seq = vec![BOS];
        seq.extend(&t.tokens);
        seq.push(EOS);
        let ids = run_ids(&seq);
        assert_eq!(ids[0], 0);
        assert_eq!(&ids[1..10], &[4, 5, 6, 4, 5, 6, 4, 5, 6]);
        assert_eq!(&ids[10..13], &[7, 8, 9]);
        assert_eq!(ids[13], 3);
        assert_eq!(&ids[14..23], &[4, 5, 6, 4, 5, 6, 4, 5, 6]);
        assert_eq!(ids[23], 1);
        assert_eq!(run_ids(&[PAD, 999]), vec![2, 2]);
    }

    #[test]
    fn malformed_sequences_are_typed_errors() {
        let c = COORD_OFFSET;
        assert!(matches!(
            detokenize(&[200]),
            Err(TokenError::OutOfVocabulary {
                position: 0,
                token: 200
            })
        ));
        assert!(matches!(
            detokenize(&[c; 8]),
            Err(TokenError::TruncatedVertex { .. })
        ));
        assert!(matches!(
            detokenize(&[c; 6]),
            Err(TokenError::ShortRun { vertices: 2, .. })
        ));
        let mut trailing = vec![c; 9];
        trailing.push(SPLIT);
        assert!(matches!(
            detokenize(&trailing),
            Err(TokenError::ShortRun { vertices: 0, .. })
        ));
        assert!(matches!(
            detokenize(&[SPLIT]),
            Err(TokenError::ShortRun { .. })
        ));
        assert!(matches!(
            detokenize(&[c, BOS, c]),
            Err(TokenError::MisplacedControl { position: 1, .. })
        ));
        assert!(matches!(
            detokenize(&[c, c, c, PAD]),
            Err(TokenError::MisplacedControl { .. })
        ));
        assert_eq!(detokenize(&[]).unwrap(), QuantizedMesh::empty());
        assert_eq!(detokenize(&[BOS, EOS]).unwrap(), QuantizedMesh::empty());
    }

    #[test]
    fn degenerate_decoded_faces_are_dropped() {
        // Three equal vertices decode to a degenerate face: valid tokens, empty mesh.
        let c = COORD_OFFSET + 5;
        assert!(detokenize(&[c; 9]).unwrap().is_empty());
    }
}

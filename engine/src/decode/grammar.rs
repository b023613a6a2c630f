//! The grammar mask of MODEL_SPEC.md section 4: every generated segment decodes to triangles.
//!
//! State of the generated segment: the position inside the current vertex, the vertices of the
//! current run (two previous ones kept to forbid degenerate faces), faces so far, and the token
//! budget. At a vertex boundary:
//!
//! - right after `bos` (nothing generated): a vertex if a whole run fits (3 vertices + eos)
//!   and the face limit allows one more face; `eos` (an empty addition) always;
//! - inside a run of fewer than three vertices: only a vertex (the budget was reserved when the
//!   run started);
//! - in a run of three or more: a vertex if it fits with `eos` and the face limit allows; `&` if
//!   a whole new run fits after it; `eos`.
//!
//! Inside a vertex only coordinates; for z, a value that would repeat one of the two previous
//! vertices of the run is masked. `bos` and `pad` never. `eos` is also masked while fewer than
//! `min_new_tokens` were generated and something else is allowed (benchmarks use this to decode
//! a fixed number of tokens, as the reference does).
//!
//! A request's [`Constraint`], where it has one, is applied last: of the coordinates the rules
//! above allow, only those the constraint allows stay (it also sees the two vertices the new
//! one completes a face with, where it does). Where that would leave no coordinate at all (say the
//! two degenerate `z` values were the only allowed ones), the constraint is dropped for that
//! token: a mesh that leaves it by one vertex is better than a sequence the grammar cannot
//! continue.

use crate::decode::constraint::{Constraint, MASK_BINS};
use crate::layout::{is_coordinate, COORD_OFFSET, EOS, SPLIT, VOCAB_SIZE};

/// Why generation ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum FinishReason {
    /// The model chose `eos`.
    Eos,
    /// `eos` was forced by the request's face limit.
    FaceLimit,
    /// `eos` was forced by the model's `max_seq_len`.
    MaxLength,
    /// The model produced non-finite logits and the sequence was stopped; with the
    /// speculator the tokens end on a whole vertex, without it they may end inside one.
    NonFiniteLogits,
}

/// A face as the quantized coordinates of its three vertices, in run order.
pub type Face = [[u8; 3]; 3];

/// Grammar state of one generated segment.
#[derive(Debug, Clone)]
pub struct Grammar {
    coord: usize,
    cur: [u8; 3],
    run_vertices: usize,
    prev: [[u8; 3]; 2],
    faces: usize,
    generated: usize,
    /// Tokens after the prefix so far (kept + bos + generated).
    total: usize,
    max_total: usize,
    max_faces: usize,
    min_new: usize,
    constraint: Option<Constraint>,
}

/// Which kinds of token are allowed at a boundary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Allowed {
    vertex: bool,
    split: bool,
    eos: bool,
}

impl Grammar {
    /// State right after `bos`, with `kept` tokens before it.
    pub fn new(kept: usize, max_seq_len: usize, max_faces: usize, min_new_tokens: usize) -> Self {
        Self {
            coord: 0,
            cur: [0; 3],
            run_vertices: 0,
            prev: [[0; 3]; 2],
            faces: 0,
            generated: 0,
            total: kept + 1,
            max_total: max_seq_len,
            max_faces,
            min_new: min_new_tokens,
            constraint: None,
        }
    }

    /// The same state, with coordinates held to `constraint`'s vertices.
    pub fn with_constraint(self, constraint: Option<Constraint>) -> Self {
        Self { constraint, ..self }
    }

    /// Faces completed so far.
    pub fn faces(&self) -> usize {
        self.faces
    }

    /// Tokens generated so far (without eos).
    pub fn generated(&self) -> usize {
        self.generated
    }

    /// True at a vertex boundary (the next token is x, `&` or `eos`).
    pub fn at_boundary(&self) -> bool {
        self.coord == 0
    }

    fn allowed(&self) -> Allowed {
        let remaining = self.max_total.saturating_sub(self.total);
        let room = self.faces < self.max_faces;
        let mut a = if self.run_vertices == 0 && self.generated == 0 {
            Allowed {
                vertex: room && remaining >= 10,
                split: false,
                eos: true,
            }
        } else if self.run_vertices < 3 {
            Allowed {
                vertex: true,
                split: false,
                eos: false,
            }
        } else {
            Allowed {
                vertex: room && remaining >= 4,
                split: room && remaining >= 11,
                eos: true,
            }
        };
        if self.generated < self.min_new && (a.vertex || a.split) {
            a.eos = false;
        }
        a
    }

    /// Why `eos` would end the sequence now (call when `eos` was sampled).
    pub fn finish_reason(&self) -> FinishReason {
        let a = self.allowed();
        if a.vertex || a.split {
            FinishReason::Eos
        } else if self.faces >= self.max_faces {
            FinishReason::FaceLimit
        } else {
            FinishReason::MaxLength
        }
    }

    /// Sets every logit the grammar forbids to `-inf`. `logits` has [`VOCAB_SIZE`] entries.
    pub fn mask(&self, logits: &mut [f32]) {
        let n = logits.len().min(VOCAB_SIZE);
        let logits = &mut logits[..n];
        let coords = usize::from(COORD_OFFSET)..usize::from(SPLIT);
        for (t, l) in logits.iter_mut().enumerate() {
            let ok = if self.coord == 0 {
                let a = self.allowed();
                (coords.contains(&t) && a.vertex)
                    || (t == usize::from(SPLIT) && a.split)
                    || (t == usize::from(EOS) && a.eos)
            } else {
                coords.contains(&t)
            };
            if !ok {
                *l = f32::NEG_INFINITY;
            }
        }
        if self.coord == 2 {
            for (k, p) in self.prev.iter().enumerate() {
                // prev[1] is the last vertex; prev[0] exists once two vertices are in the run.
                let exists = if k == 1 {
                    self.run_vertices >= 1
                } else {
                    self.run_vertices >= 2
                };
                if exists && p[0] == self.cur[0] && p[1] == self.cur[1] {
                    if let Some(l) = logits.get_mut(usize::from(p[2]) + usize::from(COORD_OFFSET)) {
                        *l = f32::NEG_INFINITY;
                    }
                }
            }
        }
        if let Some(c) = &self.constraint {
            let face = (self.run_vertices >= 2).then_some(&self.prev);
            apply_constraint(c.next_bins(&self.cur[..self.coord], face), logits);
        }
    }

    /// Advances by one generated token (not `eos`); returns the face it completes, if any.
    /// The token must have been allowed by [`Self::mask`].
    pub fn push(&mut self, token: u16) -> Option<Face> {
        self.total += 1;
        self.generated += 1;
        if token == SPLIT {
            self.run_vertices = 0;
            self.coord = 0;
            return None;
        }
        if !is_coordinate(token) {
            return None;
        }
        self.cur[self.coord] = (token - COORD_OFFSET) as u8;
        self.coord += 1;
        if self.coord < 3 {
            return None;
        }
        self.coord = 0;
        let v = self.cur;
        let face = (self.run_vertices >= 2).then_some([self.prev[0], self.prev[1], v]);
        self.prev = [self.prev[1], v];
        self.run_vertices += 1;
        if face.is_some() {
            self.faces += 1;
        }
        face
    }
}

/// Masks the coordinate tokens outside `bins`, unless that would mask every coordinate the
/// grammar left (then nothing changes).
fn apply_constraint(bins: u128, logits: &mut [f32]) {
    let off = usize::from(COORD_OFFSET);
    let Some(coords) = logits.get_mut(off..off + MASK_BINS) else {
        return;
    };
    let live = |(b, &l): (usize, &f32)| bins >> b & 1 == 1 && l > f32::NEG_INFINITY;
    if !coords.iter().enumerate().any(live) {
        return;
    }
    for (b, l) in coords.iter_mut().enumerate() {
        if bins >> b & 1 == 0 {
            *l = f32::NEG_INFINITY;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::decode::constraint::CoordinateMask;

    fn allowed_set(g: &Grammar) -> Vec<usize> {
        let mut l = vec![0.0; VOCAB_SIZE];
        g.mask(&mut l);
        (0..VOCAB_SIZE).filter(|&t| l[t].is_finite()).collect()
    }

    fn c(b: u8) -> u16 {
        u16::from(b) + COORD_OFFSET
    }

    #[test]
    fn runs_need_three_vertices_and_no_end_inside_a_vertex() {
        let mut g = Grammar::new(0, 2048, 100, 0);
        let a = allowed_set(&g);
        assert!(
            a.contains(&1)
                && a.contains(&3)
                && !a.contains(&131)
                && !a.contains(&0)
                && !a.contains(&2)
        );
        g.push(c(1));
        assert_eq!(allowed_set(&g), (3..131).collect::<Vec<_>>());
        g.push(c(2));
        g.push(c(3));
        // One vertex in the run: neither eos nor split.
        let a = allowed_set(&g);
        assert!(!a.contains(&1) && !a.contains(&131));
        for v in [[4, 5, 6], [7, 8, 9]] {
            for b in v {
                g.push(c(b));
            }
        }
        assert_eq!(g.faces(), 1);
        let a = allowed_set(&g);
        assert!(a.contains(&1) && a.contains(&131) && a.contains(&3));
    }

    #[test]
    fn degenerate_vertices_are_masked() {
        let mut g = Grammar::new(0, 2048, 100, 0);
        for b in [1, 2, 3, 4, 5, 6] {
            g.push(c(b));
        }
        g.push(c(1));
        g.push(c(2));
        let a = allowed_set(&g);
        assert!(!a.contains(&usize::from(c(3))));
        assert!(a.contains(&usize::from(c(6))));
        g.push(c(9));
        g.push(c(4));
        g.push(c(5));
        let a = allowed_set(&g);
        assert!(!a.contains(&usize::from(c(6))) && a.contains(&usize::from(c(3))));
    }

    #[test]
    fn face_limit_and_length_force_eos() {
        let mut g = Grammar::new(0, 2048, 1, 0);
        for b in [1, 2, 3, 4, 5, 6, 7, 8, 9] {
            assert!(g.push(c(b)).is_none() || g.faces() == 1);
        }
        assert_eq!(allowed_set(&g), vec![1]);
        assert_eq!(g.finish_reason(), FinishReason::FaceLimit);
        let g = Grammar::new(2040, 2048, 100, 0);
        assert_eq!(allowed_set(&g), vec![1]);
        assert_eq!(
            Grammar::new(0, 2048, 0, 0).finish_reason(),
            FinishReason::FaceLimit
        );
        // With min_new_tokens, eos waits.
        let mut g = Grammar::new(0, 2048, 100, 20);
        for b in [1, 2, 3, 4, 5, 6, 7, 8, 9] {
            g.push(c(b));
        }
        assert!(!allowed_set(&g).contains(&1));
    }

    #[test]
    fn random_walks_always_decode() {
        let mut seed = 1u64;
        for trial in 0..200 {
            let max_faces = trial % 7;
            let max_total = 10 + trial % 40;
            let mut g = Grammar::new(0, max_total, max_faces, 0);
            let mut toks = Vec::new();
            loop {
                let a = allowed_set(&g);
                assert!(!a.is_empty());
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                // Coordinates in a tiny range so degenerate picks would happen without the mask.
                let pick = {
                    let small: Vec<usize> = a
                        .iter()
                        .copied()
                        .filter(|&t| !(7..131).contains(&t))
                        .collect();
                    small[(seed >> 33) as usize % small.len()]
                };
                if pick == 1 {
                    break;
                }
                toks.push(pick as u16);
                g.push(pick as u16);
            }
            assert!(toks.len() < max_total);
            let mesh = meshpad_mesh::tokenizer::detokenize(&toks).expect("valid");
            // Cleaning may merge duplicate or collinear faces, never add any.
            assert!(mesh.faces().len() <= g.faces() && g.faces() <= max_faces);
        }
    }

    #[test]
    fn constrained_walks_emit_only_allowed_vertices() {
        // Allowed: x in 10..20, y = x + 1 or x + 2, z in {5, 6, 7}; the degenerate-z rule can
        // exhaust z, where the constraint gives way rather than leave nothing.
        let mask = Arc::new(
            CoordinateMask::from_fn(|[x, y, z]| {
                (10..20).contains(&x) && (y == x + 1 || y == x + 2) && (5..8).contains(&z)
            })
            .unwrap(),
        );
        let constraint = Constraint(mask.clone());
        let mut seed = 7u64;
        let (mut vertices, mut outside) = (0, 0);
        for _ in 0..300 {
            let mut g = Grammar::new(0, 200, 20, 0).with_constraint(Some(constraint.clone()));
            loop {
                let a = allowed_set(&g);
                assert!(!a.is_empty());
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let pick = a[(seed >> 33) as usize % a.len()];
                if pick == usize::from(EOS) {
                    break;
                }
                let at = g.coord;
                g.push(pick as u16);
                if is_coordinate(pick as u16) && at == 2 {
                    vertices += 1;
                    outside += usize::from(!mask.allows(g.cur));
                }
                if at < 2 && is_coordinate(pick as u16) {
                    // x and y always stay inside: a vertex can still be completed.
                    assert!(mask.next_bins(&g.cur[..at]) >> (pick - 3) & 1 == 1);
                }
            }
        }
        assert!(vertices > 1000);
        // Only a z whose every allowed value would repeat a run neighbour leaves the mask.
        assert!(outside * 20 < vertices, "{outside} of {vertices} outside");
    }

    #[test]
    fn a_masked_bin_is_never_emitted_where_another_is_allowed() {
        let mask = CoordinateMask::from_fn(|[x, y, z]| x == 40 && y < 64 && z > 64).unwrap();
        let g = Grammar::new(0, 2048, 100, 0).with_constraint(Some(Constraint::new(mask)));
        let a = allowed_set(&g);
        assert_eq!(a, vec![1, usize::from(c(40))]);
        let mut g = g;
        g.push(c(40));
        assert_eq!(
            allowed_set(&g),
            (0..64).map(|b| usize::from(c(b))).collect::<Vec<_>>()
        );
        g.push(c(3));
        assert_eq!(
            allowed_set(&g),
            (65..128).map(|b| usize::from(c(b))).collect::<Vec<_>>()
        );
    }
}

//! Sequence layout `amt-v1` (MODEL_SPEC.md sections 1 and 2): token ids, position-in-run ids,
//! segments, and the checks on token bodies given by callers.
//!
//! A token *body* is what `meshpad_mesh::tokenizer::tokenize` writes: coordinate and `&`
//! tokens, no bos/eos. The engine places bos/eos itself.

pub use meshpad_mesh::tokenizer::{
    is_coordinate, BOS, COORD_OFFSET, EOS, LAYOUT_VERSION, PAD, SPLIT, VOCAB_SIZE,
};

use crate::error::DecodeError;

/// Position-in-run id of `bos`.
pub const RUN_BOS: u8 = 0;
/// Position-in-run id of `eos`.
pub const RUN_EOS: u8 = 1;
/// Position-in-run id of `&`.
pub const RUN_SPLIT: u8 = 3;

/// Incremental position-in-run ids: feed the tokens of one segment in order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunTracker {
    coords_in_run: usize,
}

impl RunTracker {
    /// The id of `token`, advancing the run state.
    pub fn next(&mut self, token: u16) -> u8 {
        match token {
            BOS => {
                self.coords_in_run = 0;
                RUN_BOS
            }
            EOS => RUN_EOS,
            SPLIT => {
                self.coords_in_run = 0;
                RUN_SPLIT
            }
            t if is_coordinate(t) => {
                let axis = (self.coords_in_run % 3) as u8;
                let first_three = self.coords_in_run < 9;
                self.coords_in_run += 1;
                if first_three {
                    4 + axis
                } else {
                    7 + axis
                }
            }
            _ => 2,
        }
    }
}

/// Checks a token body (coordinates and `&` only, whole vertices, runs of at least three
/// vertices, no leading, doubled or trailing `&`) and returns the body index of the first
/// token of every vertex occurrence, in order.
pub fn vertex_occurrences(body: &[u16]) -> Result<Vec<usize>, DecodeError> {
    let mut starts = Vec::with_capacity(body.len() / 3);
    let mut coords_in_run = 0usize;
    for (position, &t) in body.iter().enumerate() {
        if t == SPLIT {
            close_run(coords_in_run)?;
            coords_in_run = 0;
        } else if is_coordinate(t) {
            if coords_in_run.is_multiple_of(3) {
                starts.push(position);
            }
            coords_in_run += 1;
        } else {
            return Err(DecodeError::InvalidToken {
                position,
                token: u32::from(t),
            });
        }
    }
    if !body.is_empty() {
        close_run(coords_in_run)?;
    }
    Ok(starts)
}

fn close_run(coords_in_run: usize) -> Result<(), DecodeError> {
    if !coords_in_run.is_multiple_of(3) {
        return Err(DecodeError::MalformedSequence("a run ends inside a vertex"));
    }
    if coords_in_run < 9 {
        return Err(DecodeError::MalformedSequence(
            "a run has fewer than three vertices",
        ));
    }
    Ok(())
}

/// Embedding ids of one token: `[token, run, segment, pos]`.
pub type TokenIds = [u32; 4];

/// Embedding ids for `tokens` of one segment starting at token position `pos0`.
pub fn segment_ids(tokens: &[u16], segment: u8, pos0: usize, out: &mut Vec<TokenIds>) {
    let mut run = RunTracker::default();
    for (i, &t) in tokens.iter().enumerate() {
        out.push([
            u32::from(t),
            u32::from(run.next(t)),
            u32::from(segment),
            (pos0 + i) as u32,
        ]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: u16, y: u16, z: u16) -> [u16; 3] {
        [x + COORD_OFFSET, y + COORD_OFFSET, z + COORD_OFFSET]
    }

    fn body() -> Vec<u16> {
        let mut b = Vec::new();
        for p in [v(0, 0, 0), v(1, 0, 0), v(0, 1, 0), v(1, 1, 0)] {
            b.extend(p);
        }
        b.push(SPLIT);
        for p in [v(5, 5, 5), v(6, 5, 5), v(5, 6, 5)] {
            b.extend(p);
        }
        b
    }

    #[test]
    fn run_ids_match_the_tokenizer() {
        let mut seq = vec![BOS];
        seq.extend(body());
        seq.push(EOS);
        let mut tracker = RunTracker::default();
        let ours: Vec<u8> = seq.iter().map(|&t| tracker.next(t)).collect();
        assert_eq!(ours, meshpad_mesh::tokenizer::run_ids(&seq));
        assert_eq!(&ours[1..4], &[4, 5, 6]);
        assert_eq!(&ours[10..13], &[7, 8, 9]);
    }

    #[test]
    fn occurrences_and_malformed_bodies() {
        assert_eq!(
            vertex_occurrences(&body()).unwrap(),
            vec![0, 3, 6, 9, 13, 16, 19]
        );
        assert_eq!(vertex_occurrences(&[]).unwrap(), Vec::<usize>::new());
        let mut short = body();
        short.truncate(short.len() - 3);
        assert!(vertex_occurrences(&short).is_err());
        let mut cut = body();
        cut.pop();
        assert!(vertex_occurrences(&cut).is_err());
        let mut lead = vec![SPLIT];
        lead.extend(body());
        assert!(vertex_occurrences(&lead).is_err());
        assert!(matches!(
            vertex_occurrences(&[BOS]),
            Err(DecodeError::InvalidToken { position: 0, .. })
        ));
    }
}

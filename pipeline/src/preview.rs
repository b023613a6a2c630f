//! What a client sees of a generation while it runs: the leading candidate's faces, placed in
//! the result's frame as they are generated.
//!
//! The leading candidate is the one with the most faces so far; it changes only when another
//! has more than [`LEAD_MARGIN`] over it. The candidate still growing is the one that shows
//! the drawing taking shape (candidate 0 may end early and freeze the preview), and the
//! margin keeps candidates that decode neck and neck in one batch from trading the lead (and
//! a resend of all their faces) at every step: each change needs 5/4 of the faces of the
//! last, so there are at most a logarithmic number of them. It costs a list per candidate.
//!
//! The final result is reranking's choice once every candidate is done, which may be another
//! candidate; the preview never changes it.

use glam::Vec3;
use meshpad_mesh::Mesh;

use crate::frame::Frame;
use crate::models::FaceEvent;
use crate::ops::OutputFrame;

/// A challenger takes the lead with more than `leader * 5 / 4 + LEAD_MARGIN` faces.
pub const LEAD_MARGIN: usize = 4;

/// A face in the result's frame: its three vertices, in its winding.
pub type PreviewFace = [Vec3; 3];

/// What the preview shows next.
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewUpdate {
    /// The candidate the faces are of.
    pub candidate: usize,
    /// These faces replace every face shown before (the lead changed); else they follow them.
    pub reset: bool,
    /// The new faces.
    pub faces: Vec<PreviewFace>,
    /// Faces of `candidate` so far, these included.
    pub candidate_faces: usize,
    /// Faces generated so far over every candidate.
    pub generated: usize,
    /// Candidates that have generated a face.
    pub candidates: usize,
}

impl PreviewUpdate {
    /// Folds the update that came after this one into it, so a consumer slower than the
    /// decoder gets one message for everything that piled up.
    pub fn merge(&mut self, next: PreviewUpdate) {
        if next.reset || next.candidate != self.candidate {
            *self = next;
        } else {
            self.faces.extend(next.faces);
            self.candidate_faces = next.candidate_faces;
            self.generated = next.generated;
            self.candidates = next.candidates;
        }
    }
}

/// Follows a request's face events and says what to show.
#[derive(Debug, Clone)]
pub struct Preview {
    frame: Frame,
    output: OutputFrame,
    /// Every candidate's faces so far (the lead's are needed again when it changes).
    faces: Vec<Vec<PreviewFace>>,
    leader: Option<usize>,
    generated: usize,
}

impl Preview {
    /// A preview of an operation on `mesh` (empty for a generation) whose result is in
    /// `output`: faces are placed as [`crate::assemble`] places the result's new vertices.
    pub fn new(mesh: &Mesh, output: OutputFrame) -> Preview {
        Preview {
            frame: Frame::of(mesh),
            output,
            faces: Vec::new(),
            leader: None,
            generated: 0,
        }
    }

    /// Where a grid bin's vertex lands in the result.
    pub fn position(&self, bin: [u8; 3]) -> Vec3 {
        let client = self.frame.bin_position(bin);
        match self.output {
            OutputFrame::Client => client,
            OutputFrame::Normalized => self.frame.to_model(client),
        }
    }

    /// Takes one generated face (of request 0: operations decode one request) and returns
    /// what to show, if the lead's faces changed.
    pub fn push(&mut self, e: &FaceEvent) -> Option<PreviewUpdate> {
        let face = e.face.map(|b| self.position(b));
        let c = e.candidate;
        if self.faces.len() <= c {
            self.faces.resize_with(c + 1, Vec::new);
        }
        self.faces[c].push(face);
        self.generated += 1;
        let n = self.faces[c].len();
        let reset = match self.leader {
            Some(l) if l == c => false,
            Some(l) if n <= self.faces[l].len() * 5 / 4 + LEAD_MARGIN => return None,
            _ => true,
        };
        self.leader = Some(c);
        let faces = if reset {
            self.faces[c].clone()
        } else {
            vec![face]
        };
        Some(PreviewUpdate {
            candidate: c,
            reset,
            faces,
            candidate_faces: n,
            generated: self.generated,
            candidates: self.faces.iter().filter(|f| !f.is_empty()).count(),
        })
    }

    /// Faces generated so far over every candidate.
    pub fn generated(&self) -> usize {
        self.generated
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_mesh::dequantize;

    fn ev(candidate: usize, b: u8) -> FaceEvent {
        FaceEvent {
            request: 0,
            candidate,
            face: [[b, 0, 0], [0, b, 0], [0, 0, b]],
        }
    }

    #[test]
    fn a_generation_places_faces_at_bin_centres() {
        let mut p = Preview::new(&Mesh::default(), OutputFrame::Client);
        let u = p.push(&ev(0, 7)).unwrap();
        assert!(u.reset);
        assert_eq!(
            u.faces,
            vec![[[7, 0, 0], [0, 7, 0], [0, 0, 7]].map(dequantize)]
        );
    }

    #[test]
    fn the_lead_changes_only_past_the_margin_and_resends_its_faces() {
        let mut p = Preview::new(&Mesh::default(), OutputFrame::Client);
        assert!(p.push(&ev(0, 1)).unwrap().reset);
        for i in 0..4 {
            assert!(!p.push(&ev(0, 2 + i)).unwrap().reset);
        }
        // Candidate 0 has 5 faces: candidate 1 needs more than 5 * 5 / 4 + 4 = 10.
        for i in 0..10 {
            assert_eq!(p.push(&ev(1, i)), None);
        }
        let u = p.push(&ev(1, 10)).unwrap();
        assert!(u.reset);
        assert_eq!((u.candidate, u.faces.len(), u.candidate_faces), (1, 11, 11));
        assert_eq!((u.generated, u.candidates), (16, 2));
        assert_eq!(p.push(&ev(0, 9)), None);
    }

    #[test]
    fn merge_appends_or_restarts() {
        let mut p = Preview::new(&Mesh::default(), OutputFrame::Normalized);
        let mut a = p.push(&ev(0, 1)).unwrap();
        a.merge(p.push(&ev(0, 2)).unwrap());
        assert_eq!((a.faces.len(), a.candidate_faces, a.reset), (2, 2, true));
        let mut r = a.clone();
        r.reset = true;
        r.faces.truncate(1);
        a.merge(r.clone());
        assert_eq!(a, r);
    }

    #[test]
    fn an_edit_places_faces_in_the_client_frame() {
        let mesh = Mesh::new(
            vec![
                Vec3::new(10.0, 0.0, 0.0),
                Vec3::new(12.0, 0.0, 0.0),
                Vec3::new(10.0, 2.0, 0.0),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap();
        let frame = Frame::of(&mesh);
        let mut p = Preview::new(&mesh, OutputFrame::Client);
        let u = p.push(&ev(0, 64)).unwrap();
        assert_eq!(u.faces[0][0], frame.bin_position([64, 0, 0]));
        let mut n = Preview::new(&mesh, OutputFrame::Normalized);
        let u = n.push(&ev(0, 64)).unwrap();
        assert_eq!(
            u.faces[0][0],
            frame.to_model(frame.bin_position([64, 0, 0]))
        );
    }
}

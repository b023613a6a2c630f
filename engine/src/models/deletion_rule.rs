//! How per-vertex deletion probabilities become deleted faces.
//!
//! - [`DeletionRule::Vertex`]: the paper's eq. 1. A vertex is deleted when its probability
//!   exceeds the threshold; every face with a deleted vertex goes. On the 128-bin grid, parts
//!   that touch (a backrest standing on a seat) share vertices, so a deleted part takes the
//!   faces of its neighbours that touch it.
//! - [`DeletionRule::Part`]: decisions per part ([`meshpad_mesh::parts`]: faces joined through
//!   shared edges, so parts touching at vertices stay apart). A part whose (visibility-weighted)
//!   vertices are nearly all deleted goes whole, one whose vertices are nearly all kept stays
//!   whole; inside a part the probabilities split (an erased stroke covers part of a surface),
//!   a face goes when enough of its own vertices are deleted ([`PartRule::face_votes`]). A
//!   face's fate is decided by its part and its own vertices alone, so a kept part never loses a
//!   face because it touches a vertex of a deleted one.
//!
//! The part rule's vertices are weighted by visibility: a vertex hidden behind the mesh in the
//! sketch's view has no stroke of its own to read, so its probability is a guess from its
//! neighbours' strokes and counts for less ([`PartRule::hidden_weight`]).

use meshpad_mesh::parts::Parts;
use meshpad_mesh::QuantizedMesh;
use serde::Serialize;

/// The rule's name alone: what a flag or a request field selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RuleKind {
    /// [`DeletionRule::Vertex`].
    Vertex,
    /// [`DeletionRule::Part`].
    Part,
}

impl RuleKind {
    /// Both, in their documented order.
    pub const ALL: [RuleKind; 2] = [RuleKind::Vertex, RuleKind::Part];

    /// `"vertex"` or `"part"`.
    pub fn name(self) -> &'static str {
        match self {
            RuleKind::Vertex => "vertex",
            RuleKind::Part => "part",
        }
    }

    /// The kind a name names (`vertex` or `part`, as [`Self::name`] writes them).
    pub fn from_name(name: &str) -> Option<RuleKind> {
        RuleKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl std::fmt::Display for RuleKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for RuleKind {
    type Err = String;

    fn from_str(s: &str) -> Result<RuleKind, String> {
        RuleKind::from_name(s)
            .ok_or_else(|| format!("unknown deletion rule {s:?}; one of vertex, part"))
    }
}

/// The parameters of the part rule (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PartRule {
    /// A vertex counts as deleted when its probability exceeds this.
    pub threshold: f32,
    /// Weight of a hidden vertex in its part's vote (a visible vertex weighs 1).
    pub hidden_weight: f32,
    /// A part goes whole when at least this share of its vertex weight is deleted, and stays
    /// whole when at most `1 - whole` is; in between, its faces are decided one by one. In
    /// `(0.5, 1]`; 1 decides every part that is not unanimous face by face.
    pub whole: f32,
    /// Inside a split part, a face goes when at least this many of its three vertices are
    /// deleted (1 is eq. 1 inside the part, 3 takes only faces wholly inside the erased region).
    pub face_votes: u8,
}

impl PartRule {
    /// Checks the ranges; the error names the field.
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        if !(0.0..=1.0).contains(&self.threshold) {
            return Err(("threshold", "must lie in [0, 1]"));
        }
        if !(self.hidden_weight.is_finite() && self.hidden_weight >= 0.0) {
            return Err(("hidden_weight", "must be a finite number >= 0"));
        }
        if !(self.whole > 0.5 && self.whole <= 1.0) {
            return Err(("whole", "must lie in (0.5, 1]"));
        }
        if !(1..=3).contains(&self.face_votes) {
            return Err(("face_votes", "must lie in 1..=3"));
        }
        Ok(())
    }
}

/// How per-vertex probabilities become deleted faces (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "rule", rename_all = "lowercase")]
pub enum DeletionRule {
    /// Paper eq. 1 at this vertex threshold.
    Vertex {
        /// A vertex is deleted when its probability exceeds this.
        threshold: f32,
    },
    /// Decisions per part.
    Part(PartRule),
}

/// The vertices and faces a rule deletes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decision {
    /// Per vertex: for [`DeletionRule::Vertex`], its probability exceeds the threshold; for
    /// [`DeletionRule::Part`], it is a vertex of a deleted face (a vertex a kept face shares
    /// stays in the mesh all the same, as the training labels count it).
    pub vertex_deleted: Vec<bool>,
    /// Per face, whether it is deleted.
    pub face_deleted: Vec<bool>,
}

impl DeletionRule {
    /// Its kind.
    pub fn kind(&self) -> RuleKind {
        match self {
            DeletionRule::Vertex { .. } => RuleKind::Vertex,
            DeletionRule::Part(_) => RuleKind::Part,
        }
    }

    /// Decides for `mesh` from each vertex's deletion probability and whether it is hidden in
    /// the sketch's view (`hidden` may be empty: every vertex visible). Vertices past the end
    /// of `prob` count as kept.
    pub fn decide(&self, mesh: &QuantizedMesh, prob: &[f32], hidden: &[bool]) -> Decision {
        let faces = mesh.faces();
        let n = mesh.vertices().len();
        let over = |t: f32| -> Vec<bool> {
            (0..n)
                .map(|v| prob.get(v).is_some_and(|&p| p > t))
                .collect()
        };
        match *self {
            DeletionRule::Vertex { threshold } => {
                let vertex_deleted = over(threshold);
                let face_deleted = faces
                    .iter()
                    .map(|f| f.iter().any(|&v| vertex_deleted[v as usize]))
                    .collect();
                Decision {
                    vertex_deleted,
                    face_deleted,
                }
            }
            DeletionRule::Part(rule) => {
                let deleted = over(rule.threshold);
                let parts = Parts::of_faces(faces);
                let junction = junctions(faces, &parts.face_part, n);
                let weight = |v: usize| {
                    if hidden.get(v).copied().unwrap_or(false) {
                        f64::from(rule.hidden_weight)
                    } else {
                        1.0
                    }
                };
                let whole = f64::from(rule.whole);
                let mut face_deleted = vec![false; faces.len()];
                for members in parts.faces_by_part() {
                    let mut vertices: Vec<usize> = members
                        .iter()
                        .flat_map(|&fi| faces[fi].iter().map(|&v| v as usize))
                        .collect();
                    vertices.sort_unstable();
                    vertices.dedup();
                    let own: Vec<usize> =
                        vertices.iter().copied().filter(|&v| !junction[v]).collect();
                    // A part that is all junction (a sliver between parts) reads every vertex.
                    let voters = if own.is_empty() { &vertices } else { &own };
                    let share = deleted_share(voters, &deleted, weight);
                    for &fi in &members {
                        face_deleted[fi] = if share >= whole {
                            true
                        } else if share <= 1.0 - whole {
                            false
                        } else {
                            face_votes(&faces[fi], &deleted, &junction, rule.face_votes)
                        };
                    }
                }
                let mut vertex_deleted = vec![false; n];
                for (f, &d) in faces.iter().zip(&face_deleted) {
                    if d {
                        for &v in f {
                            vertex_deleted[v as usize] = true;
                        }
                    }
                }
                Decision {
                    vertex_deleted,
                    face_deleted,
                }
            }
        }
    }
}

/// Per vertex, whether faces of more than one part use it (where touching parts meet).
fn junctions(faces: &[[u32; 3]], face_part: &[u32], n: usize) -> Vec<bool> {
    let mut part_of = vec![u32::MAX; n];
    let mut junction = vec![false; n];
    for (f, &p) in faces.iter().zip(face_part) {
        for &v in f {
            let v = v as usize;
            if part_of[v] == u32::MAX {
                part_of[v] = p;
            } else if part_of[v] != p {
                junction[v] = true;
            }
        }
    }
    junction
}

/// The deleted share of `voters`' weight; unweighted when every voter weighs 0.
fn deleted_share(voters: &[usize], deleted: &[bool], weight: impl Fn(usize) -> f64) -> f64 {
    let (mut total, mut gone) = (0.0, 0.0);
    for &v in voters {
        total += weight(v);
        if deleted[v] {
            gone += weight(v);
        }
    }
    if total > 0.0 {
        gone / total
    } else {
        voters.iter().filter(|&&v| deleted[v]).count() as f64 / voters.len().max(1) as f64
    }
}

/// Whether a face of a split part goes: at least `votes` of three, in proportion, of its
/// vertices that are not junctions are deleted (a junction's probability speaks for whichever
/// part touching it was erased). A face of junctions alone reads all three.
fn face_votes(f: &[u32; 3], deleted: &[bool], junction: &[bool], votes: u8) -> bool {
    let own: Vec<usize> = f
        .iter()
        .map(|&v| v as usize)
        .filter(|&v| !junction[v])
        .collect();
    let voters: Vec<usize> = if own.is_empty() {
        f.iter().map(|&v| v as usize).collect()
    } else {
        own
    };
    let gone = voters.iter().filter(|&&v| deleted[v]).count();
    // gone / len >= votes / 3, in integers.
    3 * gone >= usize::from(votes) * voters.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seat (two faces, vertices 0-3) and a backrest standing on its back edge: a fan around
    /// vertex 6 that uses the seat's back vertices 2 and 3 but none of its edges, so the two
    /// are separate parts that touch at two vertices, as on the grid.
    fn touching() -> QuantizedMesh {
        QuantizedMesh::from_grid(
            vec![
                [0, 0, 0],    // 0 seat front left
                [40, 0, 0],   // 1 seat front right
                [0, 0, 40],   // 2 seat back left
                [40, 0, 40],  // 3 seat back right
                [0, 40, 40],  // 4 back top left
                [40, 40, 40], // 5 back top right
                [20, 20, 40], // 6 back middle
            ],
            // Seat: two faces sharing edge 0-3. Backrest: a fan around 6 touching the seat at
            // vertices 2 and 3 only (edges 2-6, 3-6, 2-4, 3-5; never 2-3).
            vec![[0, 1, 3], [0, 3, 2], [2, 6, 4], [4, 6, 5], [5, 6, 3]],
        )
        .unwrap()
    }

    fn part_rule() -> DeletionRule {
        DeletionRule::Part(PartRule {
            threshold: 0.5,
            hidden_weight: 0.5,
            whole: 0.75,
            face_votes: 2,
        })
    }

    /// Per grid vertex, 0.9 for the backrest's vertices (the shared ones included) and 0.1
    /// for the seat's own.
    fn backrest_erased(m: &QuantizedMesh) -> Vec<f32> {
        m.vertices()
            .iter()
            .map(|v| if v[1] > 0 || v[2] == 40 { 0.9 } else { 0.1 })
            .collect()
    }

    fn seat_faces(m: &QuantizedMesh) -> Vec<bool> {
        m.faces()
            .iter()
            .map(|f| f.iter().all(|&v| m.vertices()[v as usize][1] == 0))
            .collect()
    }

    #[test]
    fn part_rule_removes_the_backrest_and_keeps_the_seat() {
        let m = touching();
        assert_eq!(Parts::of_faces(m.faces()).count, 2);
        let p = backrest_erased(&m);
        let seat = seat_faces(&m);
        let d = part_rule().decide(&m, &p, &[]);
        for (&s, &del) in seat.iter().zip(&d.face_deleted) {
            assert_eq!(del, !s, "seat faces stay, backrest faces go");
        }
        // Eq. 1 takes the seat faces that touch the shared vertices.
        let v = DeletionRule::Vertex { threshold: 0.5 }.decide(&m, &p, &[]);
        assert!(v.face_deleted.iter().all(|&d| d));
        // The part rule's deleted vertices are those of deleted faces.
        for (i, &vd) in d.vertex_deleted.iter().enumerate() {
            let on_deleted = m
                .faces()
                .iter()
                .zip(&d.face_deleted)
                .any(|(f, &fd)| fd && f.contains(&(i as u32)));
            assert_eq!(vd, on_deleted);
        }
    }

    #[test]
    fn a_split_part_is_cut_face_by_face_and_hidden_vertices_weigh_less() {
        // A strip of four faces, one part; the erased stroke covers its right end.
        let m = QuantizedMesh::from_grid(
            vec![
                [0, 0, 0],
                [0, 10, 0],
                [10, 0, 0],
                [10, 10, 0],
                [20, 0, 0],
                [20, 10, 0],
            ],
            vec![[0, 2, 1], [1, 2, 3], [2, 4, 3], [3, 4, 5]],
        )
        .unwrap();
        assert_eq!(Parts::of_faces(m.faces()).count, 1);
        let x = |i: usize| m.vertices()[i][0];
        let p: Vec<f32> = (0..6).map(|i| if x(i) == 20 { 0.9 } else { 0.1 }).collect();
        // 2 of 6 vertices deleted: split; with two votes, no face has two deleted vertices
        // but the last one.
        let d = part_rule().decide(&m, &p, &[]);
        let expect: Vec<bool> = m
            .faces()
            .iter()
            .map(|f| f.iter().filter(|&&v| x(v as usize) == 20).count() >= 2)
            .collect();
        assert_eq!(d.face_deleted, expect);
        assert_eq!(d.face_deleted.iter().filter(|&&d| d).count(), 1);
        // Four of six deleted, and the two kept ones hidden at weight 0: the part goes whole.
        let p: Vec<f32> = (0..6).map(|i| if x(i) >= 10 { 0.9 } else { 0.1 }).collect();
        let hidden: Vec<bool> = (0..6).map(|i| x(i) == 0).collect();
        let rule = DeletionRule::Part(PartRule {
            hidden_weight: 0.0,
            ..match part_rule() {
                DeletionRule::Part(r) => r,
                DeletionRule::Vertex { .. } => unreachable!(),
            }
        });
        assert!(rule.decide(&m, &p, &hidden).face_deleted.iter().all(|&d| d));
        // Visible, the same vertices split the part.
        assert!(!rule.decide(&m, &p, &[]).face_deleted.iter().all(|&d| d));
    }

    #[test]
    fn names_round_trip_and_ranges_are_checked() {
        for k in RuleKind::ALL {
            assert_eq!(k.name().parse::<RuleKind>(), Ok(k));
        }
        assert!("edge".parse::<RuleKind>().is_err());
        let ok = PartRule {
            threshold: 0.5,
            hidden_weight: 0.5,
            whole: 0.75,
            face_votes: 2,
        };
        assert!(ok.validate().is_ok());
        assert_eq!(
            PartRule { whole: 0.5, ..ok }.validate().unwrap_err().0,
            "whole"
        );
        assert_eq!(
            PartRule {
                face_votes: 0,
                ..ok
            }
            .validate()
            .unwrap_err()
            .0,
            "face_votes"
        );
        assert_eq!(
            PartRule {
                threshold: 2.0,
                ..ok
            }
            .validate()
            .unwrap_err()
            .0,
            "threshold"
        );
    }
}

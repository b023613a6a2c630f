//! Coordinate constraints: which grid bins a generated vertex may take, given the coordinates
//! it has so far.
//!
//! The engine knows no sketch. A caller that knows where geometry may lie (the pipeline
//! projects the grid into the sketch's silhouette) implements [`CoordinateConstraint`] and
//! hands it to a request ([`crate::AdditionRequest::constraint`]); the
//! [grammar](super::grammar) then masks, for the head and the speculator alike, every
//! coordinate token the constraint does not allow. [`CoordinateMask`] is the table most
//! constraints start from: three levels of bit sets (the allowed `x`, the allowed `y` for each
//! `x`, the allowed `z` for each `(x, y)`), so a vertex is always completed inside the set once
//! its `x` was allowed.

use std::fmt;
use std::sync::Arc;

/// Bins per axis of the grid the mask covers (the layout's coordinate tokens).
pub const MASK_BINS: usize = 128;

/// Which grid bins the next coordinate of a generated vertex may take.
pub trait CoordinateConstraint: Send + Sync + fmt::Debug {
    /// The bins allowed for coordinate `prefix.len()` (0: x, 1: y, 2: z) of a vertex whose
    /// first coordinates are `prefix`; bit `b` set allows bin `b`. `face` holds the two
    /// vertices the new one completes a face with, where it does (a constraint may judge the
    /// whole triangle). Called once per coordinate token, on the decoding thread.
    fn next_bins(&self, prefix: &[u8], face: Option<&[[u8; 3]; 2]>) -> u128;
}

/// A request's constraint, shared by its candidates.
#[derive(Clone)]
pub struct Constraint(pub Arc<dyn CoordinateConstraint>);

impl Constraint {
    /// Wraps a constraint.
    pub fn new(c: impl CoordinateConstraint + 'static) -> Constraint {
        Constraint(Arc::new(c))
    }

    /// See [`CoordinateConstraint::next_bins`].
    pub fn next_bins(&self, prefix: &[u8], face: Option<&[[u8; 3]; 2]>) -> u128 {
        self.0.next_bins(prefix, face)
    }
}

impl fmt::Debug for Constraint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// Two requests' constraints are the same when they are the same object: a constraint is a
/// function, and requests share one by cloning it.
impl PartialEq for Constraint {
    fn eq(&self, other: &Constraint) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

/// The allowed grid vertices of a request, prepared for per-token lookups.
#[derive(Clone, PartialEq, Eq)]
pub struct CoordinateMask {
    x: u128,
    /// `y[x]`: the `y` bins that some allowed `z` completes.
    y: Box<[u128]>,
    /// `z[x * MASK_BINS + y]`: the allowed `z` bins.
    z: Box<[u128]>,
    vertices: usize,
}

impl fmt::Debug for CoordinateMask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CoordinateMask")
            .field("vertices", &self.vertices)
            .finish_non_exhaustive()
    }
}

impl CoordinateMask {
    /// The mask of every vertex `[x, y, z]` (bins in `0..MASK_BINS`) for which `allowed`
    /// holds. `None` when no vertex is allowed: such a mask would leave nothing to generate.
    pub fn from_fn(mut allowed: impl FnMut([u8; 3]) -> bool) -> Option<CoordinateMask> {
        let mut z = vec![0u128; MASK_BINS * MASK_BINS].into_boxed_slice();
        let mut y = vec![0u128; MASK_BINS].into_boxed_slice();
        let mut x = 0u128;
        let mut vertices = 0;
        for bx in 0..MASK_BINS {
            for by in 0..MASK_BINS {
                let mut set = 0u128;
                for bz in 0..MASK_BINS {
                    if allowed([bx as u8, by as u8, bz as u8]) {
                        set |= 1 << bz;
                    }
                }
                if set != 0 {
                    z[bx * MASK_BINS + by] = set;
                    y[bx] |= 1 << by;
                    vertices += set.count_ones() as usize;
                }
            }
            if y[bx] != 0 {
                x |= 1 << bx;
            }
        }
        (vertices > 0).then_some(CoordinateMask { x, y, z, vertices })
    }

    /// The bins allowed for the next coordinate of a vertex whose first `prefix.len()` (0, 1
    /// or 2) coordinates are `prefix`. Bit `b` set: bin `b` allowed. A prefix outside the mask
    /// (the grammar fell back to no constraint for an earlier coordinate) allows every bin.
    pub fn next_bins(&self, prefix: &[u8]) -> u128 {
        let full = u128::MAX;
        match *prefix {
            [] => self.x,
            [x] => self
                .y
                .get(usize::from(x))
                .copied()
                .filter(|&s| s != 0)
                .unwrap_or(full),
            [x, y, ..] => self
                .z
                .get(usize::from(x) * MASK_BINS + usize::from(y))
                .copied()
                .filter(|&s| s != 0)
                .unwrap_or(full),
        }
    }

    /// Whether the vertex `v` is allowed.
    pub fn allows(&self, v: [u8; 3]) -> bool {
        let [x, y, z] = v.map(usize::from);
        x < MASK_BINS && y < MASK_BINS && z < MASK_BINS && self.z[x * MASK_BINS + y] >> z & 1 == 1
    }

    /// How many grid vertices are allowed (of `MASK_BINS^3`).
    pub fn allowed_vertices(&self) -> usize {
        self.vertices
    }
}

impl CoordinateConstraint for CoordinateMask {
    fn next_bins(&self, prefix: &[u8], _face: Option<&[[u8; 3]; 2]>) -> u128 {
        CoordinateMask::next_bins(self, prefix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_agree_with_the_vertex_set() {
        // A ball of radius 20 bins around (64, 40, 90).
        let inside = |v: [u8; 3]| {
            let d = [64.0 - v[0] as f32, 40.0 - v[1] as f32, 90.0 - v[2] as f32];
            d.iter().map(|c| c * c).sum::<f32>() <= 400.0
        };
        let m = CoordinateMask::from_fn(inside).unwrap();
        let mut count = 0;
        for x in 0..128u8 {
            let xs = m.next_bins(&[]) >> x & 1 == 1;
            let mut any_y = false;
            for y in 0..128u8 {
                let zs = m.z[usize::from(x) * MASK_BINS + usize::from(y)];
                let ys = m.y[usize::from(x)] >> y & 1 == 1;
                assert_eq!(ys, zs != 0);
                any_y |= ys;
                for z in 0..128u8 {
                    assert_eq!(m.allows([x, y, z]), inside([x, y, z]));
                    count += usize::from(inside([x, y, z]));
                }
            }
            assert_eq!(xs, any_y);
        }
        assert_eq!(m.allowed_vertices(), count);
        assert!(CoordinateMask::from_fn(|_| false).is_none());
        // A prefix outside the mask allows everything rather than nothing.
        assert_eq!(m.next_bins(&[0]), u128::MAX);
        assert_eq!(m.next_bins(&[64, 0]), u128::MAX);
        assert_eq!(m.next_bins(&[64, 40]), m.z[64 * MASK_BINS + 40]);
    }
}

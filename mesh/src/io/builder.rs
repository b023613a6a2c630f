//! Collects vertices and polygons under [`Limits`], triangulating polygons.

use glam::{DVec3, Vec3};

use crate::io::Limits;
use crate::{ImportError, Mesh};

/// Polygons with more corners are fan-triangulated: ear clipping is quadratic.
const MAX_EAR_CLIP: usize = 64;

/// Accumulates an imported mesh, enforcing the limits on every addition.
#[derive(Debug)]
pub(crate) struct Builder<'a> {
    limits: &'a Limits,
    pub(crate) vertices: Vec<Vec3>,
    pub(crate) faces: Vec<[u32; 3]>,
    /// Set when a point or line primitive (or a polygon of fewer than 3 corners) was seen.
    pub(crate) saw_lines: bool,
    /// Upper bound on any one reservation: a declared count is checked against the limits in
    /// full, but storage is reserved only up to what the input's size could hold, so a tiny
    /// file declaring millions of elements allocates nothing large before it fails.
    reserve_cap: usize,
}

impl<'a> Builder<'a> {
    pub(crate) fn new(limits: &'a Limits) -> Self {
        Builder {
            limits,
            vertices: Vec::new(),
            faces: Vec::new(),
            saw_lines: false,
            reserve_cap: usize::MAX,
        }
    }

    /// Caps reservations at `input_len` elements (every element takes at least one byte).
    pub(crate) fn for_input(limits: &'a Limits, input_len: usize) -> Self {
        Builder {
            reserve_cap: input_len,
            ..Builder::new(limits)
        }
    }

    /// Checks that `n` more vertices fit the limit and reserves room for them.
    pub(crate) fn reserve_vertices(&mut self, n: u64) -> Result<(), ImportError> {
        let total = (self.vertices.len() as u64).saturating_add(n);
        if total > self.limits.max_vertices as u64 {
            return Err(ImportError::TooManyVertices {
                count: total,
                limit: self.limits.max_vertices,
            });
        }
        self.vertices.reserve((n as usize).min(self.reserve_cap));
        Ok(())
    }

    /// Checks that `n` more faces fit the limit and reserves room for them.
    pub(crate) fn reserve_faces(&mut self, n: u64) -> Result<(), ImportError> {
        let total = (self.faces.len() as u64).saturating_add(n);
        if total > self.limits.max_faces as u64 {
            return Err(ImportError::TooManyFaces {
                count: total,
                limit: self.limits.max_faces,
            });
        }
        self.faces.reserve((n as usize).min(self.reserve_cap));
        Ok(())
    }

    pub(crate) fn push_vertex(&mut self, v: Vec3) -> Result<(), ImportError> {
        if self.vertices.len() >= self.limits.max_vertices {
            return Err(ImportError::TooManyVertices {
                count: self.vertices.len() as u64 + 1,
                limit: self.limits.max_vertices,
            });
        }
        self.vertices.push(v);
        Ok(())
    }

    pub(crate) fn push_face(&mut self, f: [u32; 3]) -> Result<(), ImportError> {
        if self.faces.len() >= self.limits.max_faces {
            return Err(ImportError::TooManyFaces {
                count: self.faces.len() as u64 + 1,
                limit: self.limits.max_faces,
            });
        }
        self.faces.push(f);
        Ok(())
    }

    /// Adds a polygon, triangulated; fewer than 3 corners count as a line or point.
    pub(crate) fn push_polygon(&mut self, corners: &[u32]) -> Result<(), ImportError> {
        match corners.len() {
            0..=2 => {
                self.saw_lines = true;
                Ok(())
            }
            3 => self.push_face([corners[0], corners[1], corners[2]]),
            n => {
                self.reserve_faces(n as u64 - 2)?;
                for f in triangulate(corners, &self.vertices) {
                    self.push_face(f)?;
                }
                Ok(())
            }
        }
    }

    /// The finished mesh, or the typed error for a file without triangles.
    pub(crate) fn finish(self) -> Result<Mesh, ImportError> {
        if self.faces.is_empty() {
            return Err(if self.saw_lines {
                ImportError::LinesOnly
            } else if self.vertices.is_empty() {
                ImportError::Empty
            } else {
                ImportError::PointCloud {
                    vertices: self.vertices.len(),
                }
            });
        }
        Ok(Mesh::new(self.vertices, self.faces)?)
    }
}

/// Triangulates a polygon of at least 4 corners: ear clipping in the plane of its Newell
/// normal, or a fan when corners are out of range, the polygon is large, or clipping stalls
/// (self-intersecting input). Always returns `corners.len() - 2` triangles.
pub(crate) fn triangulate(corners: &[u32], vertices: &[Vec3]) -> Vec<[u32; 3]> {
    let fan = || -> Vec<[u32; 3]> {
        (1..corners.len() - 1)
            .map(|k| [corners[0], corners[k], corners[k + 1]])
            .collect()
    };
    if corners.len() > MAX_EAR_CLIP || corners.iter().any(|&i| i as usize >= vertices.len()) {
        return fan();
    }
    let p: Vec<DVec3> = corners
        .iter()
        .map(|&i| vertices[i as usize].as_dvec3())
        .collect();
    let mut normal = DVec3::ZERO;
    for k in 0..p.len() {
        let (a, b) = (p[k], p[(k + 1) % p.len()]);
        normal += DVec3::new(
            (a.y - b.y) * (a.z + b.z),
            (a.z - b.z) * (a.x + b.x),
            (a.x - b.x) * (a.y + b.y),
        );
    }
    if normal.length_squared() == 0.0 || !normal.is_finite() {
        return fan();
    }
    // Project on the plane: u, v an orthonormal basis perpendicular to the normal.
    let n = normal.normalize();
    let u = n.any_orthonormal_vector();
    let v = n.cross(u);
    let q: Vec<(f64, f64)> = p.iter().map(|x| (x.dot(u), x.dot(v))).collect();
    let cross = |a: usize, b: usize, c: usize| {
        (q[b].0 - q[a].0) * (q[c].1 - q[a].1) - (q[b].1 - q[a].1) * (q[c].0 - q[a].0)
    };
    let mut ring: Vec<usize> = (0..corners.len()).collect();
    let mut out = Vec::with_capacity(corners.len() - 2);
    let mut stall = 0;
    let mut k = 0;
    while ring.len() > 3 {
        let m = ring.len();
        let (a, b, c) = (ring[(k + m - 1) % m], ring[k % m], ring[(k + 1) % m]);
        let convex = cross(a, b, c) > 0.0;
        let empty = convex
            && ring.iter().all(|&o| {
                o == a
                    || o == b
                    || o == c
                    || !(cross(a, b, o) >= 0.0 && cross(b, c, o) >= 0.0 && cross(c, a, o) >= 0.0)
            });
        if empty {
            out.push([corners[a], corners[b], corners[c]]);
            ring.remove(k % m);
            stall = 0;
        } else {
            k += 1;
            stall += 1;
            if stall > m {
                return fan();
            }
        }
    }
    out.push([corners[ring[0]], corners[ring[1]], corners[ring[2]]]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn concave_quad_uses_the_inner_diagonal() {
        // An arrow-head quad: the fan from corner 0 would leave the polygon.
        let v = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(2.0, 1.0, 0.0),
            Vec3::new(0.0, 2.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
        ];
        let t = triangulate(&[0, 1, 2, 3], &v);
        assert_eq!(t.len(), 2);
        // Every triangle must contain the reflex corner 3.
        assert!(t.iter().all(|f| f.contains(&3)), "{t:?}");
    }

    #[test]
    fn empty_point_cloud_and_lines_are_distinct_errors() {
        let limits = Limits::default();
        assert!(matches!(
            Builder::new(&limits).finish(),
            Err(ImportError::Empty)
        ));
        let mut b = Builder::new(&limits);
        b.push_vertex(Vec3::ZERO).unwrap();
        assert!(matches!(
            b.finish(),
            Err(ImportError::PointCloud { vertices: 1 })
        ));
        let mut b = Builder::new(&limits);
        b.push_polygon(&[0, 1]).unwrap();
        assert!(matches!(b.finish(), Err(ImportError::LinesOnly)));
    }

    #[test]
    fn limits_are_checked_before_reserving() {
        let limits = Limits {
            max_vertices: 10,
            max_faces: 1,
            ..Limits::default()
        };
        let mut b = Builder::new(&limits);
        assert!(matches!(
            b.reserve_vertices(u64::MAX),
            Err(ImportError::TooManyVertices { .. })
        ));
        assert!(matches!(
            b.push_polygon(&[0, 1, 2, 3]),
            Err(ImportError::TooManyFaces { .. })
        ));
    }
}

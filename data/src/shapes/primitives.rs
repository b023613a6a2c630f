//! Low-poly primitives that the category generators assemble into meshes.
//!
//! Every primitive is a closed, consistently wound surface written into a [`MeshBuilder`] as one
//! *component*. Vertices inside a primitive are shared (a bevel ring, a lathe's rings, an
//! extruded profile's slices), which is how an artist welds a part; separate primitives never
//! share vertices, which is how an artist leaves a leg as its own box.
//!
//! Winding: each primitive is built with one consistent orientation and [`MeshBuilder::end`]
//! then checks the component's signed volume and flips it if the volume is negative. That makes
//! outward winding hold whatever the placement transform does (mirrors included), and keeps the
//! per-primitive code free of sign bookkeeping that is easy to get wrong.
//!
//! Coordinates: Y is up, +Z is the front of an object, X points to its right (right-handed,
//! the glTF and ShapeNet convention).

use glam::{Affine3A, Quat, Vec2, Vec3};

/// Radius under which a lathe profile point is treated as lying on the axis (a pole).
const POLE_EPS: f32 = 1e-6;

/// Collects the vertices and triangles of a shape under construction.
#[derive(Debug, Default, Clone)]
pub(crate) struct MeshBuilder {
    /// Vertex positions.
    pub(crate) positions: Vec<Vec3>,
    /// Triangles as indices into `positions`, counter-clockwise seen from outside.
    pub(crate) faces: Vec<[u32; 3]>,
    /// Smallest thickness, bevel or radius worth building, in world units: about two bins of
    /// the 128-bin grid once the shape is normalised. Thinner features would collapse on the
    /// grid and leave degenerate faces, so primitives thicken them or drop the bevel.
    min_feature: f32,
}

/// Start of a component in a [`MeshBuilder`], returned by [`MeshBuilder::begin`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct PartStart {
    first_face: usize,
}

/// A placement: translation only, the common case.
pub(crate) fn at(p: Vec3) -> Affine3A {
    Affine3A::from_translation(p)
}

/// A placement: rotation about Y by `angle` radians, then translation.
pub(crate) fn at_rot_y(p: Vec3, angle: f32) -> Affine3A {
    Affine3A::from_rotation_translation(Quat::from_rotation_y(angle), p)
}

/// A placement whose local +Y axis runs from `a` towards `b`, origin at `a`.
pub(crate) fn along(a: Vec3, b: Vec3) -> Affine3A {
    let dir = (b - a).normalize_or(Vec3::Y);
    Affine3A::from_rotation_translation(Quat::from_rotation_arc(Vec3::Y, dir), a)
}

/// A placement for a profile drawn in the `(z, y)` side plane and extruded along world X,
/// centred at `x`. The frame is a mirror; [`MeshBuilder::end`] keeps the winding outward.
pub(crate) fn side_frame(x: f32) -> Affine3A {
    Affine3A::from_cols(
        Vec3::Z.into(),
        Vec3::Y.into(),
        Vec3::X.into(),
        Vec3::new(x, 0.0, 0.0).into(),
    )
}

/// A placement for a plan drawn in the `(x, z)` ground plane and extruded along world Y,
/// centred at height `y`.
pub(crate) fn plan_frame(y: f32) -> Affine3A {
    Affine3A::from_cols(
        Vec3::X.into(),
        Vec3::Z.into(),
        Vec3::Y.into(),
        Vec3::new(0.0, y, 0.0).into(),
    )
}

/// Shorthand for `Vec2::new`.
pub(crate) fn v2(x: f32, y: f32) -> Vec2 {
    Vec2::new(x, y)
}

/// Shorthand for `Vec3::new`.
pub(crate) fn v3(x: f32, y: f32, z: f32) -> Vec3 {
    Vec3::new(x, y, z)
}

impl MeshBuilder {
    /// An empty builder.
    pub(crate) fn new() -> Self {
        Self {
            positions: Vec::with_capacity(512),
            faces: Vec::with_capacity(512),
            min_feature: 0.0,
        }
    }

    /// An empty builder whose features are at least `min_feature` thick.
    pub(crate) fn with_min_feature(min_feature: f32) -> Self {
        Self {
            min_feature: min_feature.max(0.0),
            ..Self::new()
        }
    }

    /// The largest bounding-box side of what was built so far (0 when empty).
    pub(crate) fn extent(&self) -> f32 {
        let Some(&first) = self.positions.first() else {
            return 0.0;
        };
        let (lo, hi) = self
            .positions
            .iter()
            .fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        (hi - lo).max_element()
    }

    /// `bevel` if it is at least the minimum feature, the minimum feature if that still fits
    /// under `limit`, otherwise zero (no bevel).
    fn usable_bevel(&self, bevel: f32, limit: f32) -> f32 {
        let b = bevel.clamp(0.0, limit);
        if b <= 0.0 || b >= self.min_feature {
            b
        } else if self.min_feature <= limit {
            self.min_feature
        } else {
            0.0
        }
    }

    /// Number of triangles so far.
    pub(crate) fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// Marks the start of a component.
    pub(crate) fn begin(&self) -> PartStart {
        PartStart {
            first_face: self.faces.len(),
        }
    }

    /// Closes a component: flips its triangles if its signed volume is negative, so that the
    /// winding faces outwards whatever placement transform was used.
    pub(crate) fn end(&mut self, start: PartStart) {
        let faces = &self.faces[start.first_face..];
        let Some(first) = faces.first() else { return };
        // Relative to one of the part's own vertices, for precision far from the origin.
        let o = self.positions[first[0] as usize];
        let mut six_vol = 0.0f32;
        for f in faces {
            let a = self.positions[f[0] as usize] - o;
            let b = self.positions[f[1] as usize] - o;
            let c = self.positions[f[2] as usize] - o;
            six_vol += a.dot(b.cross(c));
        }
        if six_vol < 0.0 {
            for f in &mut self.faces[start.first_face..] {
                f.swap(1, 2);
            }
        }
    }

    fn vertex(&mut self, xf: &Affine3A, p: Vec3) -> u32 {
        let i = self.positions.len() as u32;
        self.positions.push(xf.transform_point3(p));
        i
    }

    fn tri(&mut self, a: u32, b: u32, c: u32) {
        self.faces.push([a, b, c]);
    }

    /// A quad `a b c d` in counter-clockwise order, as two triangles.
    fn quad(&mut self, a: u32, b: u32, c: u32, d: u32) {
        self.tri(a, b, c);
        self.tri(a, c, d);
    }

    /// A triangle oriented so that its normal points away from `inside`. Used by convex
    /// primitives, where the centre is inside every face's back half-space.
    fn tri_away(&mut self, a: u32, b: u32, c: u32, inside: Vec3) {
        let pa = self.positions[a as usize];
        let n = (self.positions[b as usize] - pa).cross(self.positions[c as usize] - pa);
        let centroid = (pa + self.positions[b as usize] + self.positions[c as usize]) / 3.0;
        if n.dot(centroid - inside) >= 0.0 {
            self.tri(a, b, c);
        } else {
            self.tri(a, c, b);
        }
    }

    /// A convex planar polygon (vertex ids in cyclic order) oriented away from `inside`.
    fn convex_face_away(&mut self, ids: &[u32], inside: Vec3) {
        for k in 1..ids.len().saturating_sub(1) {
            self.tri_away(ids[0], ids[k], ids[k + 1], inside);
        }
    }

    /// An axis-aligned box of `size`, centred at the local origin: 12 triangles.
    pub(crate) fn cuboid(&mut self, xf: Affine3A, size: Vec3) {
        let h = size.abs().max(Vec3::splat(self.min_feature)) * 0.5;
        let corners: Vec<Vec3> = (0..8)
            .map(|i| {
                Vec3::new(
                    if i & 1 == 0 { -h.x } else { h.x },
                    if i & 2 == 0 { -h.y } else { h.y },
                    if i & 4 == 0 { -h.z } else { h.z },
                )
            })
            .collect();
        let faces: [[usize; 4]; 6] = [
            [0, 2, 3, 1], // -z
            [4, 5, 7, 6], // +z
            [0, 1, 5, 4], // -y
            [2, 6, 7, 3], // +y
            [0, 4, 6, 2], // -x
            [1, 3, 7, 5], // +x
        ];
        self.convex_polytope(xf, &corners, &faces);
    }

    /// A box spanning `min..max` in world coordinates: 12 triangles.
    pub(crate) fn block(&mut self, min: Vec3, max: Vec3) {
        let (lo, hi) = (min.min(max), min.max(max));
        self.cuboid(at((lo + hi) * 0.5), hi - lo);
    }

    /// A closed convex polytope from points and faces given as cyclic index lists; each face is
    /// oriented away from the points' centroid.
    pub(crate) fn convex_polytope(&mut self, xf: Affine3A, points: &[Vec3], faces: &[[usize; 4]]) {
        self.convex_polytope_dyn(xf, points, faces.iter().map(|f| f.as_slice()));
    }

    /// [`Self::convex_polytope`] for faces of any vertex count (triangles, pentagons ...).
    pub(crate) fn convex_polytope_dyn<'a>(
        &mut self,
        xf: Affine3A,
        points: &[Vec3],
        faces: impl Iterator<Item = &'a [usize]>,
    ) {
        if points.is_empty() {
            return;
        }
        let start = self.begin();
        let base = self.positions.len() as u32;
        let mut centre = Vec3::ZERO;
        for &p in points {
            self.vertex(&xf, p);
            centre += p;
        }
        let centre = xf.transform_point3(centre / points.len() as f32);
        let n = points.len();
        for face in faces {
            let ids: Vec<u32> = face
                .iter()
                .filter(|&&i| i < n)
                .map(|&i| base + i as u32)
                .collect();
            self.convex_face_away(&ids, centre);
        }
        self.end(start);
    }

    /// A box of `size` with every edge chamfered by `bevel`: 24 vertices, 44 triangles.
    /// The chamfer ring is welded into the box, as an artist's bevel is.
    pub(crate) fn bevel_box(&mut self, xf: Affine3A, size: Vec3, bevel: f32) {
        let h = size.abs().max(Vec3::splat(self.min_feature)) * 0.5;
        let b = self.usable_bevel(bevel, 0.45 * h.min_element());
        if b <= 0.0 {
            self.cuboid(xf, size);
            return;
        }
        let start = self.begin();
        let base = self.positions.len() as u32;
        let corner = |i: usize| {
            Vec3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            )
        };
        // Per corner: the vertex on its X face, on its Y face, on its Z face.
        for i in 0..8 {
            let s = corner(i);
            self.vertex(&xf, s * Vec3::new(h.x, h.y - b, h.z - b));
            self.vertex(&xf, s * Vec3::new(h.x - b, h.y, h.z - b));
            self.vertex(&xf, s * Vec3::new(h.x - b, h.y - b, h.z));
        }
        let v = |c: usize, axis: usize| base + (c * 3 + axis) as u32;
        let centre = xf.transform_point3(Vec3::ZERO);
        // Corner index from signs: bit0 x, bit1 y, bit2 z.
        let idx = |x: usize, y: usize, z: usize| x | (y << 1) | (z << 2);
        for s in 0..2 {
            // Main faces: X, Y, Z.
            self.convex_face_away(
                &[
                    v(idx(s, 0, 0), 0),
                    v(idx(s, 1, 0), 0),
                    v(idx(s, 1, 1), 0),
                    v(idx(s, 0, 1), 0),
                ],
                centre,
            );
            self.convex_face_away(
                &[
                    v(idx(0, s, 0), 1),
                    v(idx(1, s, 0), 1),
                    v(idx(1, s, 1), 1),
                    v(idx(0, s, 1), 1),
                ],
                centre,
            );
            self.convex_face_away(
                &[
                    v(idx(0, 0, s), 2),
                    v(idx(1, 0, s), 2),
                    v(idx(1, 1, s), 2),
                    v(idx(0, 1, s), 2),
                ],
                centre,
            );
        }
        for a in 0..2 {
            for c in 0..2 {
                // Edge along Z at (x=a, y=c): between X- and Y-face vertices.
                self.convex_face_away(
                    &[
                        v(idx(a, c, 0), 0),
                        v(idx(a, c, 1), 0),
                        v(idx(a, c, 1), 1),
                        v(idx(a, c, 0), 1),
                    ],
                    centre,
                );
                // Edge along X at (y=a, z=c): between Y- and Z-face vertices.
                self.convex_face_away(
                    &[
                        v(idx(0, a, c), 1),
                        v(idx(1, a, c), 1),
                        v(idx(1, a, c), 2),
                        v(idx(0, a, c), 2),
                    ],
                    centre,
                );
                // Edge along Y at (x=a, z=c): between X- and Z-face vertices.
                self.convex_face_away(
                    &[
                        v(idx(a, 0, c), 0),
                        v(idx(a, 1, c), 0),
                        v(idx(a, 1, c), 2),
                        v(idx(a, 0, c), 2),
                    ],
                    centre,
                );
            }
        }
        for c in 0..8 {
            self.tri_away(v(c, 0), v(c, 1), v(c, 2), centre);
        }
        self.end(start);
    }

    /// A box spanning `min..max` with chamfered edges.
    pub(crate) fn bevel_block(&mut self, min: Vec3, max: Vec3, bevel: f32) {
        let (lo, hi) = (min.min(max), min.max(max));
        self.bevel_box(at((lo + hi) * 0.5), hi - lo, bevel);
    }

    /// A polygon in the local XY plane extruded along local Z through `slices`, each slice a
    /// `(z, inset)`: the polygon offset inwards by `inset` at height `z`. Two slices with zero
    /// inset make a prism; insets at the ends make a bevelled prism. Caps on the first and last
    /// slice are ear-clipped, so the polygon may be concave (an L-shaped chair profile).
    pub(crate) fn loft_polygon(&mut self, xf: Affine3A, polygon: &[Vec2], slices: &[(f32, f32)]) {
        let mut poly: Vec<Vec2> = polygon.to_vec();
        dedup_ring(&mut poly);
        if poly.len() < 3 || slices.len() < 2 {
            return;
        }
        if signed_area(&poly) < 0.0 {
            poly.reverse();
        }
        let n = poly.len() as u32;
        let start = self.begin();
        let base = self.positions.len() as u32;
        for &(z, inset) in slices {
            let ring = if inset.abs() > 0.0 {
                offset_polygon(&poly, inset)
            } else {
                poly.clone()
            };
            for p in ring {
                self.vertex(&xf, p.extend(z));
            }
        }
        for s in 0..slices.len() as u32 - 1 {
            let r0 = base + s * n;
            let r1 = r0 + n;
            for i in 0..n {
                let j = (i + 1) % n;
                self.quad(r0 + i, r0 + j, r1 + j, r1 + i);
            }
        }
        let tris = ear_clip(&poly);
        let last = base + (slices.len() as u32 - 1) * n;
        for [a, b, c] in tris {
            // The last slice faces +z, the first faces -z.
            self.tri(last + a, last + b, last + c);
            self.tri(base + a, base + c, base + b);
        }
        self.end(start);
    }

    /// A prism: `polygon` in local XY extruded over `depth` along local Z, centred.
    pub(crate) fn prism(&mut self, xf: Affine3A, polygon: &[Vec2], depth: f32) {
        let h = depth.abs().max(self.min_feature) * 0.5;
        self.loft_polygon(xf, polygon, &[(-h, 0.0), (h, 0.0)]);
    }

    /// A prism whose two cap rims are chamfered by `bevel`.
    pub(crate) fn bevel_prism(&mut self, xf: Affine3A, polygon: &[Vec2], depth: f32, bevel: f32) {
        let depth = depth.abs().max(self.min_feature);
        let h = depth * 0.5;
        let b = self.usable_bevel(bevel, 0.45 * depth);
        if b <= 0.0 {
            self.prism(xf, polygon, depth);
        } else {
            self.loft_polygon(xf, polygon, &[(-h, b), (-h + b, 0.0), (h - b, 0.0), (h, b)]);
        }
    }

    /// A surface of revolution around local Y. `profile` holds `(radius, y)` points from one
    /// end of the solid's outline to the other; points with zero radius become poles, and an end
    /// with a non-zero radius gets a flat cap. `sides` is clamped to 3..=32; `phase` rotates the
    /// rings (a 4-sided lathe with phase pi/4 is axis-aligned).
    pub(crate) fn lathe(&mut self, xf: Affine3A, profile: &[Vec2], sides: u32, phase: f32) {
        if profile.len() < 2 {
            return;
        }
        let sides = sides.clamp(3, 32);
        // Thin rings are thickened to the minimum feature rather than left to collapse.
        let min_r = self.min_feature * 0.5;
        let start = self.begin();
        // Per profile point: either a pole (one vertex) or a ring (`sides` vertices).
        let mut rings: Vec<(u32, bool)> = Vec::with_capacity(profile.len());
        for p in profile {
            let first = self.positions.len() as u32;
            if p.x.abs() <= POLE_EPS {
                self.vertex(&xf, Vec3::new(0.0, p.y, 0.0));
                rings.push((first, true));
            } else {
                let r = p.x.abs().max(min_r);
                for j in 0..sides {
                    let t = phase + std::f32::consts::TAU * j as f32 / sides as f32;
                    self.vertex(&xf, Vec3::new(r * t.cos(), p.y, -r * t.sin()));
                }
                rings.push((first, false));
            }
        }
        for w in rings.windows(2) {
            let ((a0, pole0), (a1, pole1)) = (w[0], w[1]);
            for j in 0..sides {
                let k = (j + 1) % sides;
                match (pole0, pole1) {
                    (true, true) => {}
                    (true, false) => self.tri(a0, a1 + k, a1 + j),
                    (false, true) => self.tri(a0 + j, a0 + k, a1),
                    (false, false) => self.quad(a0 + j, a0 + k, a1 + k, a1 + j),
                }
            }
        }
        // Caps: the start cap faces against the sweep, the end cap with it; a fan suffices as
        // every ring is a convex regular polygon.
        if let Some(&(first, false)) = rings.first() {
            for j in 1..sides - 1 {
                self.tri(first, first + j + 1, first + j);
            }
        }
        if let Some(&(last, false)) = rings.last() {
            for j in 1..sides - 1 {
                self.tri(last, last + j, last + j + 1);
            }
        }
        self.end(start);
    }

    /// A cylinder of `radius` along local Y from 0 to `height`, with `sides` sides.
    pub(crate) fn cylinder(&mut self, xf: Affine3A, radius: f32, height: f32, sides: u32) {
        self.frustum(xf, radius, radius, height, sides);
    }

    /// A frustum along local Y from radius `r0` at 0 to `r1` at `height`; a zero radius makes a
    /// cone.
    pub(crate) fn frustum(&mut self, xf: Affine3A, r0: f32, r1: f32, height: f32, sides: u32) {
        let height = height.abs().max(self.min_feature);
        self.lathe(xf, &[Vec2::new(r0, 0.0), Vec2::new(r1, height)], sides, 0.0);
    }

    /// A cylinder of `radius` from world point `a` to `b`.
    pub(crate) fn rod(&mut self, a: Vec3, b: Vec3, radius: f32, sides: u32) {
        self.cylinder(along(a, b), radius, a.distance(b), sides);
    }

    /// A square-section beam of width `w` from world point `a` to `b` (a slanted leg, a strut).
    /// The beam's sides face world X/Z as far as its direction allows.
    pub(crate) fn beam(&mut self, a: Vec3, b: Vec3, w: f32) {
        let w = w.max(self.min_feature);
        self.lathe(
            along(a, b),
            &[
                Vec2::new(w * std::f32::consts::FRAC_1_SQRT_2, 0.0),
                Vec2::new(w * std::f32::consts::FRAC_1_SQRT_2, a.distance(b)),
            ],
            4,
            std::f32::consts::FRAC_PI_4,
        );
    }

    /// A UV sphere of `radius` centred at the local origin with `sides` segments around and
    /// `rings` bands from pole to pole (rings >= 2).
    pub(crate) fn uv_sphere(&mut self, xf: Affine3A, radius: f32, sides: u32, rings: u32) {
        let rings = rings.clamp(2, 16);
        let profile: Vec<Vec2> = (0..=rings)
            .map(|i| {
                let t = std::f32::consts::PI * i as f32 / rings as f32;
                let r = if i == 0 || i == rings {
                    0.0
                } else {
                    radius * t.sin()
                };
                Vec2::new(r, -radius * t.cos())
            })
            .collect();
        self.lathe(xf, &profile, sides, 0.0);
    }

    /// An icosphere of `radius`: level 0 is the icosahedron (20 triangles), level 1 and above
    /// subdivide once (80 triangles).
    pub(crate) fn icosphere(&mut self, xf: Affine3A, radius: f32, level: u32) {
        let phi = (1.0 + 5.0f32.sqrt()) * 0.5;
        let mut pts: Vec<Vec3> = vec![
            Vec3::new(-1.0, phi, 0.0),
            Vec3::new(1.0, phi, 0.0),
            Vec3::new(-1.0, -phi, 0.0),
            Vec3::new(1.0, -phi, 0.0),
            Vec3::new(0.0, -1.0, phi),
            Vec3::new(0.0, 1.0, phi),
            Vec3::new(0.0, -1.0, -phi),
            Vec3::new(0.0, 1.0, -phi),
            Vec3::new(phi, 0.0, -1.0),
            Vec3::new(phi, 0.0, 1.0),
            Vec3::new(-phi, 0.0, -1.0),
            Vec3::new(-phi, 0.0, 1.0),
        ];
        let mut tris: Vec<[usize; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        if level >= 1 {
            let mut mids: Vec<((usize, usize), usize)> = Vec::with_capacity(30);
            let mut next = Vec::with_capacity(80);
            for [a, b, c] in tris {
                let mut mid = |i: usize, j: usize| {
                    let key = (i.min(j), i.max(j));
                    if let Some(&(_, m)) = mids.iter().find(|(k, _)| *k == key) {
                        return m;
                    }
                    pts.push((pts[i] + pts[j]) * 0.5);
                    mids.push((key, pts.len() - 1));
                    pts.len() - 1
                };
                let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            tris = next;
        }
        let radius = radius.max(self.min_feature);
        let pts: Vec<Vec3> = pts.iter().map(|p| p.normalize() * radius).collect();
        self.convex_polytope_dyn(xf, &pts, tris.iter().map(|t| t.as_slice()));
    }

    /// A tube of the convex `section` (local 2D, counter-clockwise) swept along `path`; the ends
    /// are capped unless `closed`, in which case the last ring joins the first (a ring, a rim).
    /// `up` picks the section's orientation around the path.
    pub(crate) fn sweep(&mut self, path: &[Vec3], section: &[Vec2], up: Vec3, closed: bool) {
        let m = path.len();
        let mut sec = section.to_vec();
        dedup_ring(&mut sec);
        if m < 2 || sec.len() < 3 || (closed && m < 3) {
            return;
        }
        if signed_area(&sec) < 0.0 {
            sec.reverse();
        }
        // Stretch a section thinner than the minimum feature along its thin axis.
        let (lo, hi) = sec
            .iter()
            .fold((sec[0], sec[0]), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        let ext = hi - lo;
        let stretch = Vec2::new(
            if ext.x > 0.0 {
                (self.min_feature / ext.x).max(1.0)
            } else {
                1.0
            },
            if ext.y > 0.0 {
                (self.min_feature / ext.y).max(1.0)
            } else {
                1.0
            },
        );
        for p in &mut sec {
            *p *= stretch;
        }
        let n = sec.len() as u32;
        let start = self.begin();
        let base = self.positions.len() as u32;
        for i in 0..m {
            let (prev, next) = if closed {
                (path[(i + m - 1) % m], path[(i + 1) % m])
            } else {
                (path[i.saturating_sub(1)], path[(i + 1).min(m - 1)])
            };
            let t = (next - prev).normalize_or(Vec3::Y);
            let mut nrm = up - t * up.dot(t);
            if nrm.length_squared() < 1e-8 {
                nrm = t.any_orthonormal_vector();
            }
            let nrm = nrm.normalize();
            let bin = t.cross(nrm);
            // Mitre: widen the section at bends so the tube keeps its thickness.
            let mitre = if !closed && (i == 0 || i == m - 1) {
                1.0
            } else {
                let d0 = (path[i] - prev).normalize_or(t);
                (1.0 / d0.dot(t).max(0.5)).min(2.0)
            };
            for s in &sec {
                let p = path[i] + nrm * (s.x * mitre) + bin * s.y;
                self.positions.push(p);
            }
        }
        let segs = if closed { m as u32 } else { m as u32 - 1 };
        for r in 0..segs {
            let r0 = base + r * n;
            let r1 = base + ((r + 1) % m as u32) * n;
            for i in 0..n {
                let j = (i + 1) % n;
                self.quad(r0 + i, r0 + j, r1 + j, r1 + i);
            }
        }
        if !closed {
            let last = base + (m as u32 - 1) * n;
            for j in 1..n - 1 {
                self.tri(last, last + j, last + j + 1);
                self.tri(base, base + j + 1, base + j);
            }
        }
        self.end(start);
    }
}

/// A regular polygon of `sides` and circumradius `r`, first vertex at angle `phase`.
pub(crate) fn regular_polygon(sides: u32, r: f32, phase: f32) -> Vec<Vec2> {
    (0..sides.max(3))
        .map(|j| {
            let t = phase + std::f32::consts::TAU * j as f32 / sides.max(3) as f32;
            Vec2::new(r * t.cos(), r * t.sin())
        })
        .collect()
}

/// A `w` x `h` rectangle centred at the origin with its corners cut by `chamfer` (an octagon),
/// or a plain rectangle when `chamfer` is zero.
pub(crate) fn chamfered_rect(w: f32, h: f32, chamfer: f32) -> Vec<Vec2> {
    let (x, y) = (w * 0.5, h * 0.5);
    let c = chamfer.clamp(0.0, 0.45 * x.min(y));
    if c <= 0.0 {
        return vec![
            Vec2::new(-x, -y),
            Vec2::new(x, -y),
            Vec2::new(x, y),
            Vec2::new(-x, y),
        ];
    }
    vec![
        Vec2::new(-x + c, -y),
        Vec2::new(x - c, -y),
        Vec2::new(x, -y + c),
        Vec2::new(x, y - c),
        Vec2::new(x - c, y),
        Vec2::new(-x + c, y),
        Vec2::new(-x, y - c),
        Vec2::new(-x, -y + c),
    ]
}

/// Twice the signed area of a polygon: positive when counter-clockwise.
fn signed_area(poly: &[Vec2]) -> f32 {
    let n = poly.len();
    (0..n).map(|i| poly[i].perp_dot(poly[(i + 1) % n])).sum()
}

/// Drops consecutive duplicate points (and a closing point equal to the first).
fn dedup_ring(poly: &mut Vec<Vec2>) {
    poly.dedup_by(|a, b| a.distance_squared(*b) < 1e-12);
    while poly.len() > 1 && poly[0].distance_squared(poly[poly.len() - 1]) < 1e-12 {
        poly.pop();
    }
}

/// Offsets a counter-clockwise polygon inwards by `d` with mitred corners; the mitre is limited
/// so sharp corners do not shoot across the polygon.
fn offset_polygon(poly: &[Vec2], d: f32) -> Vec<Vec2> {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let prev = poly[(i + n - 1) % n];
            let next = poly[(i + 1) % n];
            let e0 = (poly[i] - prev).normalize_or_zero();
            let e1 = (next - poly[i]).normalize_or_zero();
            // Inward (left) normals of the two edges of a counter-clockwise polygon.
            let n0 = e0.perp();
            let n1 = e1.perp();
            let m = (n0 + n1).normalize_or(n0);
            let cos = m.dot(n0).max(0.35);
            poly[i] + m * (d / cos)
        })
        .collect()
}

/// Ear-clipping triangulation of a simple counter-clockwise polygon; returns triangles as
/// indices into `poly`, counter-clockwise.
fn ear_clip(poly: &[Vec2]) -> Vec<[u32; 3]> {
    let mut idx: Vec<usize> = (0..poly.len()).collect();
    let mut out = Vec::with_capacity(poly.len().saturating_sub(2));
    let mut guard = 0;
    while idx.len() > 3 && guard < 4 * poly.len() * poly.len() {
        guard += 1;
        let k = idx.len();
        let mut clipped = false;
        for i in 0..k {
            let (a, b, c) = (idx[(i + k - 1) % k], idx[i], idx[(i + 1) % k]);
            let (pa, pb, pc) = (poly[a], poly[b], poly[c]);
            if (pb - pa).perp_dot(pc - pb) <= 1e-12 {
                continue; // reflex or flat corner: not an ear
            }
            let blocked = idx
                .iter()
                .any(|&o| o != a && o != b && o != c && point_in_triangle(poly[o], pa, pb, pc));
            if blocked {
                continue;
            }
            out.push([a as u32, b as u32, c as u32]);
            idx.remove(i);
            clipped = true;
            break;
        }
        if !clipped {
            // Degenerate input (collinear runs): fan the rest rather than loop forever.
            break;
        }
    }
    for k in 1..idx.len().saturating_sub(1) {
        out.push([idx[0] as u32, idx[k] as u32, idx[k + 1] as u32]);
    }
    out
}

fn point_in_triangle(p: Vec2, a: Vec2, b: Vec2, c: Vec2) -> bool {
    let d0 = (b - a).perp_dot(p - a);
    let d1 = (c - b).perp_dot(p - b);
    let d2 = (a - c).perp_dot(p - c);
    d0 >= 0.0 && d1 >= 0.0 && d2 >= 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// Every directed edge appears once and its reverse once: closed and consistently wound.
    fn assert_closed_oriented(b: &MeshBuilder) {
        let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
        for f in &b.faces {
            for k in 0..3 {
                *edges.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(u, v), &count) in &edges {
            assert_eq!(count, 1, "directed edge {u}->{v} used {count} times");
            assert_eq!(edges.get(&(v, u)), Some(&1), "edge {u}->{v} has no twin");
        }
    }

    fn volume(b: &MeshBuilder) -> f32 {
        b.faces
            .iter()
            .map(|f| {
                let [a, c, d] = f.map(|i| b.positions[i as usize]);
                a.dot(c.cross(d)) / 6.0
            })
            .sum()
    }

    fn check(build: impl Fn(&mut MeshBuilder), faces: usize, expected_volume: Option<f32>) {
        let mut b = MeshBuilder::new();
        build(&mut b);
        assert_eq!(b.face_count(), faces);
        assert_closed_oriented(&b);
        let v = volume(&b);
        assert!(v > 0.0, "volume {v} must be positive (outward winding)");
        if let Some(e) = expected_volume {
            assert!(
                (v - e).abs() < 1e-3 * e.max(1.0),
                "volume {v}, expected {e}"
            );
        }
    }

    #[test]
    fn cuboid_is_closed_outward() {
        check(
            |b| b.cuboid(at(Vec3::ONE), Vec3::new(1.0, 2.0, 3.0)),
            12,
            Some(6.0),
        );
    }

    #[test]
    fn mirrored_cuboid_is_still_outward() {
        let mirror = Affine3A::from_scale(Vec3::new(-1.0, 1.0, 1.0));
        check(|b| b.cuboid(mirror, Vec3::ONE), 12, Some(1.0));
    }

    #[test]
    fn bevel_box_has_44_faces() {
        check(
            |b| b.bevel_box(at(Vec3::ZERO), Vec3::new(1.0, 0.5, 2.0), 0.1),
            44,
            None,
        );
    }

    #[test]
    fn cylinder_and_cone_are_closed() {
        check(|b| b.cylinder(at(Vec3::ZERO), 1.0, 2.0, 8), 28, None);
        check(|b| b.frustum(at(Vec3::ZERO), 1.0, 0.0, 2.0, 6), 6 + 4, None);
    }

    #[test]
    fn lathe_with_cavity_is_closed() {
        // A cup: outer wall, lip, inner wall, inner bottom pole.
        let profile = [
            Vec2::new(0.5, 0.0),
            Vec2::new(0.5, 1.0),
            Vec2::new(0.45, 1.0),
            Vec2::new(0.45, 0.1),
            Vec2::new(0.0, 0.1),
        ];
        check(
            |b| b.lathe(at(Vec3::ZERO), &profile, 8, 0.0),
            6 + 3 * 16 + 8,
            None,
        );
    }

    #[test]
    fn spheres_are_closed() {
        check(|b| b.icosphere(at(Vec3::ZERO), 1.0, 0), 20, None);
        check(|b| b.icosphere(at(Vec3::ZERO), 1.0, 1), 80, None);
        check(
            |b| b.uv_sphere(at(Vec3::ZERO), 1.0, 8, 4),
            8 * 2 + 8 * 2 * 2,
            None,
        );
    }

    #[test]
    fn concave_prism_is_closed() {
        let l = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 0.2),
            Vec2::new(0.2, 0.2),
            Vec2::new(0.2, 1.0),
            Vec2::new(0.0, 1.0),
        ];
        // Area 0.36, depth 2.
        check(|b| b.prism(at(Vec3::ZERO), &l, 2.0), 2 * 4 + 12, Some(0.72));
        check(
            |b| b.bevel_prism(at(Vec3::ZERO), &l, 2.0, 0.05),
            2 * 4 + 36,
            None,
        );
    }

    #[test]
    fn sweeps_are_closed() {
        let path = [
            Vec3::ZERO,
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        let sec = chamfered_rect(0.1, 0.1, 0.0);
        check(|b| b.sweep(&path, &sec, Vec3::Z, false), 2 * 8 + 4, None);
        let ring = regular_polygon(6, 1.0, 0.0);
        let ring: Vec<Vec3> = ring.iter().map(|p| Vec3::new(p.x, 0.0, p.y)).collect();
        check(|b| b.sweep(&ring, &sec, Vec3::Y, true), 6 * 8, None);
    }

    #[test]
    fn beams_and_rods_are_closed() {
        check(
            |b| b.beam(Vec3::ZERO, Vec3::new(0.2, 1.0, 0.1), 0.1),
            12,
            None,
        );
        check(
            |b| b.rod(Vec3::ZERO, Vec3::new(0.0, 0.0, 1.0), 0.1, 6),
            20,
            None,
        );
    }

    #[test]
    fn ear_clip_handles_concave_polygons() {
        let u = [
            Vec2::new(0.0, 0.0),
            Vec2::new(3.0, 0.0),
            Vec2::new(3.0, 2.0),
            Vec2::new(2.0, 2.0),
            Vec2::new(2.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 2.0),
            Vec2::new(0.0, 2.0),
        ];
        let tris = ear_clip(&u);
        assert_eq!(tris.len(), 6);
        let area: f32 = tris
            .iter()
            .map(|t| {
                (u[t[1] as usize] - u[t[0] as usize]).perp_dot(u[t[2] as usize] - u[t[0] as usize])
                    * 0.5
            })
            .sum();
        assert!((area - 5.0).abs() < 1e-5, "area {area}");
    }
}

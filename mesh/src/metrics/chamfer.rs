//! Chamfer distance by seeded, area-weighted surface sampling.

use glam::DVec3;
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::metrics::bvh::{Aabb, Bvh};
use crate::metrics::kdtree::KdTree;
use crate::{Mesh, MetricError};

/// Chamfer distance between two meshes, in units of 1e-3, as the paper reports it.
///
/// Both meshes are first normalised to the unit cube ([`Mesh::normalized`]: centred, longest
/// side 1). `samples` points are drawn on each surface, uniformly by area, from a PCG stream
/// seeded with `seed` (so the value is reproducible). The distance is mean L2 (not squared)
/// distance both ways, averaged (the MeshGPT convention), with each sample measured to the
/// other mesh's *surface* (exact point-to-triangle distance through a BVH):
///
/// `CD = 1000 * (mean_{p ~ A} d(p, B) + mean_{q ~ B} d(q, A)) / 2`
///
/// Measuring to the surface rather than to the other mesh's samples removes the estimator's
/// sampling floor: two independent sample sets of the *same* surface are about
/// `0.5 / sqrt(samples / area)` apart (about 27 at 2,000 samples on a cube, 12 at 10,000),
/// comparable to the differences being measured. Identical meshes give exactly 0 here.
/// [`chamfer_points_1e3`] gives the sample-to-sample value for comparison with numbers computed
/// that way.
///
/// Fails when a mesh has no face of positive area or `samples` is zero.
pub fn chamfer_1e3(a: &Mesh, b: &Mesh, samples: usize, seed: u64) -> Result<f64, MetricError> {
    let sampling = ChamferSampling { samples, seed };
    sampling.first(a)?.chamfer_1e3(&sampling.second(b)?)
}

/// The samples and seed of a [`chamfer_1e3`], for comparing one mesh with many: each side is
/// normalised, sampled and indexed once ([`ChamferFirst`], [`ChamferSecond`]), and
/// `sampling.first(a)?.chamfer_1e3(&sampling.second(b)?)` is `chamfer_1e3(a, b, samples, seed)`
/// to the bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChamferSampling {
    /// Points drawn on each surface.
    pub samples: usize,
    /// Seed of the PCG stream both sides draw from.
    pub seed: u64,
}

impl ChamferSampling {
    /// Mesh `a` of `chamfer_1e3(a, b, ..)`: its points are the stream's first draws.
    pub fn first(&self, a: &Mesh) -> Result<ChamferFirst, MetricError> {
        self.side(a, 0, "a").map(ChamferFirst)
    }

    /// Mesh `b` of `chamfer_1e3(a, b, ..)`: its points are the draws after `a`'s. Sampling
    /// takes exactly three draws per point whatever the mesh, so they do not depend on `a`.
    pub fn second(&self, b: &Mesh) -> Result<ChamferSecond, MetricError> {
        self.side(b, DRAWS_PER_POINT * self.samples, "b")
            .map(ChamferSecond)
    }

    fn side(&self, mesh: &Mesh, skip: usize, which: &'static str) -> Result<Side, MetricError> {
        if self.samples == 0 {
            return Err(MetricError::NoSamples);
        }
        let mesh = mesh.normalized();
        let mut rng = Pcg64Mcg::seed_from_u64(self.seed);
        for _ in 0..skip {
            rng.next_u64();
        }
        let points = sample_surface(&mesh, self.samples, &mut rng)
            .ok_or(MetricError::NoSurface { which })?;
        Ok(Side {
            sampling: *self,
            points,
            surface: Surface::new(&mesh),
        })
    }
}

#[derive(Debug)]
struct Side {
    sampling: ChamferSampling,
    points: Samples,
    surface: Surface,
}

/// Mesh `a` of a [`chamfer_1e3`], normalised, sampled and indexed ([`ChamferSampling::first`]).
#[derive(Debug)]
pub struct ChamferFirst(Side);

/// Mesh `b` of a [`chamfer_1e3`], normalised, sampled and indexed ([`ChamferSampling::second`]).
#[derive(Debug)]
pub struct ChamferSecond(Side);

impl ChamferFirst {
    /// `chamfer_1e3(a, b, ..)` with `self` as `a` and `b` as `b`; fails when the two were
    /// sampled differently (their numbers would be another distance's).
    pub fn chamfer_1e3(&self, b: &ChamferSecond) -> Result<f64, MetricError> {
        let (a, b) = (&self.0, &b.0);
        if a.sampling != b.sampling {
            return Err(MetricError::SamplingMismatch);
        }
        Ok(
            1000.0
                * 0.5
                * (b.surface.mean_distance(&a.points) + a.surface.mean_distance(&b.points)),
        )
    }
}

/// Uniform draws [`sample_surface`] takes per point: one for the face, two barycentric.
const DRAWS_PER_POINT: usize = 3;

/// The sample-to-sample Chamfer distance (point clouds of `samples` points per mesh, nearest
/// sample by a k-d tree), otherwise as [`chamfer_1e3`]; it has the sampling floor described
/// there.
pub fn chamfer_points_1e3(
    a: &Mesh,
    b: &Mesh,
    samples: usize,
    seed: u64,
) -> Result<f64, MetricError> {
    let (a, b) = (a.normalized(), b.normalized());
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let (pa, pb) = draw(&a, &b, samples, &mut rng)?;
    let ta = KdTree::new(pa.clone());
    let tb = KdTree::new(pb.clone());
    let mean = |from: &[DVec3], to: &KdTree| {
        from.iter().map(|&p| to.nearest_sq(p).sqrt()).sum::<f64>() / from.len() as f64
    };
    Ok(1000.0 * 0.5 * (mean(&pa, &tb) + mean(&pb, &ta)))
}

type Samples = Vec<DVec3>;

fn draw(
    a: &Mesh,
    b: &Mesh,
    samples: usize,
    rng: &mut Pcg64Mcg,
) -> Result<(Samples, Samples), MetricError> {
    if samples == 0 {
        return Err(MetricError::NoSamples);
    }
    let pa = sample_surface(a, samples, rng).ok_or(MetricError::NoSurface { which: "a" })?;
    let pb = sample_surface(b, samples, rng).ok_or(MetricError::NoSurface { which: "b" })?;
    Ok((pa, pb))
}

/// A mesh's triangles with a BVH, for point-to-surface distances.
#[derive(Debug)]
struct Surface {
    tris: Vec<[DVec3; 3]>,
    bvh: Bvh,
}

impl Surface {
    fn new(mesh: &Mesh) -> Surface {
        let tris: Vec<[DVec3; 3]> = mesh
            .faces()
            .iter()
            .map(|&f| mesh.triangle(f).map(|v| v.as_dvec3()))
            .collect();
        let boxes: Vec<Aabb> = tris.iter().map(Aabb::of).collect();
        let bvh = Bvh::new((0..tris.len()).collect(), &boxes);
        Surface { tris, bvh }
    }

    fn mean_distance(&self, points: &[DVec3]) -> f64 {
        points
            .iter()
            .map(|&p| self.bvh.nearest_sq(p, &self.tris).sqrt())
            .sum::<f64>()
            / points.len() as f64
    }
}

/// A uniform float in [0, 1) from the top 53 bits of a draw.
fn unit(rng: &mut impl RngCore) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `n` points uniformly distributed by area on the mesh surface; `None` without area.
pub(crate) fn sample_surface(mesh: &Mesh, n: usize, rng: &mut impl RngCore) -> Option<Vec<DVec3>> {
    let tris: Vec<[DVec3; 3]> = mesh
        .faces()
        .iter()
        .map(|&f| mesh.triangle(f).map(|v| v.as_dvec3()))
        .collect();
    let mut cumulative = Vec::with_capacity(tris.len());
    let mut total = 0.0;
    for [a, b, c] in &tris {
        total += 0.5 * (*b - *a).cross(*c - *a).length();
        cumulative.push(total);
    }
    if !(total > 0.0 && total.is_finite()) {
        return None;
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let r = unit(rng) * total;
        // First face whose cumulative area exceeds r: zero-area faces are never chosen.
        let k = cumulative.partition_point(|&c| c <= r).min(tris.len() - 1);
        let [a, b, c] = tris[k];
        // Uniform barycentric sampling (Osada et al. 2002).
        let (r1, r2) = (unit(rng).sqrt(), unit(rng));
        out.push(a * (1.0 - r1) + b * (r1 * (1.0 - r2)) + c * (r1 * r2));
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    fn square(z: f32, size: f32) -> Mesh {
        Mesh::new(
            vec![
                Vec3::new(0.0, 0.0, z),
                Vec3::new(size, 0.0, z),
                Vec3::new(size, size, z),
                Vec3::new(0.0, size, z),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn identical_shapes_are_close_and_seeded() {
        let a = square(0.0, 1.0);
        // Same shape at another scale: normalisation makes them equal.
        let b = square(5.0, 3.0);
        let d = chamfer_1e3(&a, &b, 4000, 7).unwrap();
        assert!(d < 1e-3, "{d}");
        // The sample-to-sample estimator has its sampling floor (about 0.5 / sqrt(4000)).
        let p = chamfer_points_1e3(&a, &b, 4000, 7).unwrap();
        assert!((3.0..15.0).contains(&p), "{p}");
        assert_eq!(d, chamfer_1e3(&a, &b, 4000, 7).unwrap());
        assert_ne!(p, chamfer_points_1e3(&a, &b, 4000, 8).unwrap());
    }

    #[test]
    fn prepared_sides_give_the_same_distance_to_the_bit() {
        let shapes = [
            square(0.0, 1.0),
            Mesh::new(
                vec![
                    Vec3::new(0.0, 0.0, 0.0),
                    Vec3::new(1.0, 0.0, 0.0),
                    Vec3::new(0.0, 1.0, 0.0),
                    Vec3::new(0.0, 0.0, 1.0),
                ],
                vec![[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]],
            )
            .unwrap(),
            square(2.0, 0.5),
        ];
        let sampling = ChamferSampling {
            samples: 500,
            seed: 3,
        };
        let seconds: Vec<ChamferSecond> =
            shapes.iter().map(|b| sampling.second(b).unwrap()).collect();
        for a in &shapes {
            let first = sampling.first(a).unwrap();
            for (b, second) in shapes.iter().zip(&seconds) {
                let d = first.chamfer_1e3(second).unwrap();
                assert_eq!(d.to_bits(), chamfer_1e3(a, b, 500, 3).unwrap().to_bits());
            }
        }
        let other = ChamferSampling {
            seed: 4,
            ..sampling
        };
        assert!(matches!(
            other.first(&shapes[0]).unwrap().chamfer_1e3(&seconds[0]),
            Err(MetricError::SamplingMismatch)
        ));
        let flat = Mesh::new(
            vec![Vec3::ZERO, Vec3::X, Vec3::new(2.0, 0.0, 0.0)],
            vec![[0, 1, 2]],
        );
        if let Ok(flat) = flat {
            assert!(matches!(
                sampling.second(&flat),
                Err(MetricError::NoSurface { which: "b" })
            ));
        }
        assert!(matches!(
            ChamferSampling {
                samples: 0,
                seed: 0
            }
            .first(&shapes[0]),
            Err(MetricError::NoSamples)
        ));
    }

    #[test]
    fn distance_grows_with_separation() {
        // A unit square against itself plus a parallel copy 0.5 above. After normalisation the
        // single square sits at z = 0 and the pair at z = -0.25 and 0.25: every sample is 0.25
        // from the other surface, so CD = 1000 * (0.25 + 0.25) / 2 = 250.
        let near = square(0.0, 1.0);
        let mut v = near.vertices().to_vec();
        v.extend(square(0.5, 1.0).vertices());
        let both = Mesh::new(v, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]).unwrap();
        let d = chamfer_1e3(&near, &both, 4000, 1).unwrap();
        assert!((249.0..251.0).contains(&d), "{d}");
        assert_eq!(d, chamfer_1e3(&near, &both, 4000, 1).unwrap());
        let p = chamfer_points_1e3(&near, &both, 4000, 1).unwrap();
        assert!((249.0..262.0).contains(&p), "{p}");
    }

    #[test]
    fn errors() {
        let flat = Mesh::new(vec![Vec3::ZERO; 3], vec![[0, 1, 2]]).unwrap();
        let ok = square(0.0, 1.0);
        assert_eq!(
            chamfer_1e3(&flat, &ok, 10, 0),
            Err(MetricError::NoSurface { which: "a" })
        );
        assert_eq!(chamfer_1e3(&ok, &ok, 0, 0), Err(MetricError::NoSamples));
    }
}

//! Chamfer distance by seeded, area-weighted surface sampling.

use glam::DVec3;
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::metrics::kdtree::KdTree;
use crate::{Mesh, MetricError};

/// Chamfer distance between two meshes, in units of 1e-3, as the paper reports it.
///
/// Both meshes are first normalised to the unit cube ([`Mesh::normalized`]: centred, longest
/// side 1). `samples` points are drawn on each surface, uniformly by area, from a PCG stream
/// seeded with `seed` (so the value is reproducible). The distance is the MeshGPT convention,
/// mean L2 (not squared) distance both ways, averaged:
///
/// `CD = 1000 * (mean_{p in A} min_{q in B} |p - q| + mean_{q in B} min_{p in A} |p - q|) / 2`
///
/// Fails when a mesh has no face of positive area or `samples` is zero.
pub fn chamfer_1e3(a: &Mesh, b: &Mesh, samples: usize, seed: u64) -> Result<f64, MetricError> {
    if samples == 0 {
        return Err(MetricError::NoSamples);
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let pa = sample_surface(&a.normalized(), samples, &mut rng)
        .ok_or(MetricError::NoSurface { which: "a" })?;
    let pb = sample_surface(&b.normalized(), samples, &mut rng)
        .ok_or(MetricError::NoSurface { which: "b" })?;
    let ta = KdTree::new(pa.clone());
    let tb = KdTree::new(pb.clone());
    let mean = |from: &[DVec3], to: &KdTree| {
        from.iter().map(|&p| to.nearest_sq(p).sqrt()).sum::<f64>() / from.len() as f64
    };
    Ok(1000.0 * 0.5 * (mean(&pa, &tb) + mean(&pb, &ta)))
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
        assert!(d < 15.0, "{d}");
        assert_eq!(d, chamfer_1e3(&a, &b, 4000, 7).unwrap());
        assert_ne!(d, chamfer_1e3(&a, &b, 4000, 8).unwrap());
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
        assert!((249.0..252.0).contains(&d), "{d}");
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

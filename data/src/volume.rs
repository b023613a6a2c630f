//! The paper's random crop volumes (appendix B, "Random sampling of volumes").
//!
//! A volume is a slab `{p : p_i in R}` along one axis `i`, with `R` one of four region forms:
//! `[-inf, a]`, `[a, +inf]`, `[b - c, b + c]` and `[-inf, b - c] u [b + c, +inf]`, where
//! `a in [0.2, 0.8]`, `b in [0.4, 0.6]`, `c in [0.1, 0.4]`. Coordinates are those of the complete
//! mesh's bounding box mapped to the unit cube `[0, 1]^3` (see [`UnitBox`]), so the parameters
//! mean the same thing for a flat bench and a tall lamp.
//!
//! Two volumes `L_a`, `L_b` are drawn; the kept volume is `L_k = L_a` and the crop volume is
//! `L = L_a u L_b`, so `L_k` is always inside `L`. When `L_b` lies inside `L_a` (within the unit
//! cube) the edited part would be empty, so `L_b` is replaced by all of space
//! ([`Volume::Everything`]): the sample becomes a completion task, as the paper does.

use glam::Vec3;
use rand::RngExt;

/// Range of the one-sided threshold `a` (region forms `[-inf, a]` and `[a, +inf]`).
pub const A_RANGE: (f32, f32) = (0.2, 0.8);
/// Range of the band centre `b` (region forms `[b-c, b+c]` and its complement).
pub const B_RANGE: (f32, f32) = (0.4, 0.6);
/// Range of the band half-width `c`.
pub const C_RANGE: (f32, f32) = (0.1, 0.4);

/// One of the three coordinate axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// The x axis.
    X,
    /// The y axis.
    Y,
    /// The z axis.
    Z,
}

impl Axis {
    /// All axes, in index order.
    pub const ALL: [Axis; 3] = [Axis::X, Axis::Y, Axis::Z];

    /// The coordinate of `p` along this axis.
    pub fn of(self, p: Vec3) -> f32 {
        match self {
            Axis::X => p.x,
            Axis::Y => p.y,
            Axis::Z => p.z,
        }
    }
}

/// A region of the real line, one of the paper's four forms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Region {
    /// `[-inf, a]`.
    Below {
        /// The upper bound `a`.
        a: f32,
    },
    /// `[a, +inf]`.
    Above {
        /// The lower bound `a`.
        a: f32,
    },
    /// `[b - c, b + c]`.
    Band {
        /// The band centre `b`.
        b: f32,
        /// The half-width `c`.
        c: f32,
    },
    /// `[-inf, b - c] u [b + c, +inf]`.
    OutsideBand {
        /// The band centre `b`.
        b: f32,
        /// The half-width `c`.
        c: f32,
    },
}

impl Region {
    /// Whether the coordinate `t` lies in the region (bounds included).
    pub fn contains(&self, t: f32) -> bool {
        match *self {
            Region::Below { a } => t <= a,
            Region::Above { a } => t >= a,
            Region::Band { b, c } => t >= b - c && t <= b + c,
            Region::OutsideBand { b, c } => t <= b - c || t >= b + c,
        }
    }

    /// The region intersected with `[0, 1]`, as at most two disjoint closed intervals
    /// (empty intervals dropped).
    pub fn clipped(&self) -> Vec<(f32, f32)> {
        let raw: Vec<(f32, f32)> = match *self {
            Region::Below { a } => vec![(f32::NEG_INFINITY, a)],
            Region::Above { a } => vec![(a, f32::INFINITY)],
            Region::Band { b, c } => vec![(b - c, b + c)],
            Region::OutsideBand { b, c } => {
                vec![(f32::NEG_INFINITY, b - c), (b + c, f32::INFINITY)]
            }
        };
        raw.into_iter()
            .map(|(lo, hi)| (lo.max(0.0), hi.min(1.0)))
            .filter(|(lo, hi)| lo <= hi)
            .collect()
    }

    /// Whether every parameter is inside the paper's sampling range.
    pub fn params_in_range(&self) -> bool {
        let within = |v: f32, (lo, hi): (f32, f32)| v >= lo && v <= hi;
        match *self {
            Region::Below { a } | Region::Above { a } => within(a, A_RANGE),
            Region::Band { b, c } | Region::OutsideBand { b, c } => {
                within(b, B_RANGE) && within(c, C_RANGE)
            }
        }
    }
}

/// A crop volume in unit-cube coordinates of the complete mesh's bounding box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Volume {
    /// No point at all (the kept volume of a generation-from-scratch sample).
    Nothing,
    /// All of space (`L_b = R^3`).
    Everything,
    /// `{p : p_axis in region}`.
    Slab {
        /// The axis the region constrains.
        axis: Axis,
        /// The region on that axis.
        region: Region,
    },
}

impl Volume {
    /// Whether the unit-cube point `p` lies in the volume.
    pub fn contains(&self, p: Vec3) -> bool {
        match self {
            Volume::Nothing => false,
            Volume::Everything => true,
            Volume::Slab { axis, region } => region.contains(axis.of(p)),
        }
    }

    /// Whether `self` lies inside `other` within the unit cube `[0, 1]^3`.
    ///
    /// Exact on the interval structure: slabs on different axes nest only when the inner one is
    /// empty in the cube or the outer one covers the whole cube.
    pub fn is_inside(&self, other: &Volume) -> bool {
        match (self, other) {
            (Volume::Nothing, _) | (_, Volume::Everything) => true,
            (Volume::Everything, Volume::Nothing) => false,
            (Volume::Slab { region, .. }, Volume::Nothing) => region.clipped().is_empty(),
            (Volume::Everything, Volume::Slab { region, .. }) => covers_unit(region),
            (
                Volume::Slab {
                    axis: ia,
                    region: ra,
                },
                Volume::Slab {
                    axis: ib,
                    region: rb,
                },
            ) => {
                let inner = ra.clipped();
                if inner.is_empty() || covers_unit(rb) {
                    return true;
                }
                if ia != ib {
                    return false;
                }
                let outer = rb.clipped();
                // Each inner interval is connected, so it must sit inside one outer interval.
                inner
                    .iter()
                    .all(|&(lo, hi)| outer.iter().any(|&(olo, ohi)| olo <= lo && hi <= ohi))
            }
        }
    }
}

/// Whether a region contains all of `[0, 1]`.
fn covers_unit(region: &Region) -> bool {
    region
        .clipped()
        .iter()
        .any(|&(lo, hi)| lo <= 0.0 && hi >= 1.0)
}

/// The two volumes of one editing sample: `L_k = kept`, `L = kept u extra`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumePair {
    /// `L_a`, which is also the kept volume `L_k`.
    pub kept: Volume,
    /// `L_b`, after the rules (possibly [`Volume::Everything`]).
    pub extra: Volume,
}

impl VolumePair {
    /// The pair of a generation-from-scratch sample: nothing kept, everything generated.
    pub const SCRATCH: VolumePair = VolumePair {
        kept: Volume::Nothing,
        extra: Volume::Everything,
    };

    /// Whether `p` lies in the crop volume `L = L_a u L_b`.
    pub fn in_crop(&self, p: Vec3) -> bool {
        self.kept.contains(p) || self.extra.contains(p)
    }

    /// Whether `p` lies in the kept volume `L_k = L_a`.
    pub fn in_kept(&self, p: Vec3) -> bool {
        self.kept.contains(p)
    }

    /// The same pair with `L_b` widened to all of space (the paper's fallback).
    pub fn widened(self) -> VolumePair {
        VolumePair {
            kept: self.kept,
            extra: Volume::Everything,
        }
    }
}

/// Draws one slab volume: a uniform axis, a uniform region form, uniform parameters.
pub fn sample_volume<R: RngExt + ?Sized>(rng: &mut R) -> Volume {
    let axis = Axis::ALL[rng.random_range(0..3usize)];
    let a = rng.random_range(A_RANGE.0..=A_RANGE.1);
    let b = rng.random_range(B_RANGE.0..=B_RANGE.1);
    let c = rng.random_range(C_RANGE.0..=C_RANGE.1);
    let region = match rng.random_range(0..4u8) {
        0 => Region::Below { a },
        1 => Region::Above { a },
        2 => Region::Band { b, c },
        _ => Region::OutsideBand { b, c },
    };
    Volume::Slab { axis, region }
}

/// Draws `L_a` and `L_b` and applies the nesting rule: `L_b` becomes all of space when it lies
/// inside `L_a`. The coverage rule needs a render and is applied by the sample builder.
pub fn sample_pair<R: RngExt + ?Sized>(rng: &mut R) -> VolumePair {
    let kept = sample_volume(rng);
    let extra = sample_volume(rng);
    let pair = VolumePair { kept, extra };
    if extra.is_inside(&kept) {
        pair.widened()
    } else {
        pair
    }
}

/// Maps positions into unit-cube coordinates of a bounding box; a flat axis maps to 0.5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnitBox {
    min: Vec3,
    inv_extent: Vec3,
}

impl UnitBox {
    /// The bounding box of `points`; `None` when there are none or any is not finite.
    pub fn of_points(points: impl IntoIterator<Item = Vec3>) -> Option<UnitBox> {
        let mut min = Vec3::splat(f32::INFINITY);
        let mut max = Vec3::splat(f32::NEG_INFINITY);
        let mut any = false;
        for p in points {
            if !p.is_finite() {
                return None;
            }
            min = min.min(p);
            max = max.max(p);
            any = true;
        }
        if !any {
            return None;
        }
        let extent = max - min;
        // A zero extent (a flat shape) has no meaningful unit coordinate: put it mid-cube.
        let inv = |e: f32| if e > 0.0 { 1.0 / e } else { 0.0 };
        Some(UnitBox {
            min,
            inv_extent: Vec3::new(inv(extent.x), inv(extent.y), inv(extent.z)),
        })
    }

    /// `p` in unit-cube coordinates: the box's minimum corner is 0 and its maximum is 1.
    pub fn to_unit(&self, p: Vec3) -> Vec3 {
        let u = (p - self.min) * self.inv_extent;
        Vec3::new(
            if self.inv_extent.x > 0.0 { u.x } else { 0.5 },
            if self.inv_extent.y > 0.0 { u.y } else { 0.5 },
            if self.inv_extent.z > 0.0 { u.z } else { 0.5 },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn unit_point() -> impl Strategy<Value = Vec3> {
        (0.0f32..=1.0, 0.0f32..=1.0, 0.0f32..=1.0).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    proptest! {
        #[test]
        fn sampled_volumes_respect_the_paper_ranges(seed in any::<u64>()) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pair = sample_pair(&mut rng);
            match pair.kept {
                Volume::Slab { region, .. } => prop_assert!(region.params_in_range()),
                other => prop_assert!(false, "L_a must be a slab, got {other:?}"),
            }
            match pair.extra {
                Volume::Slab { region, .. } => prop_assert!(region.params_in_range()),
                Volume::Everything => {}
                Volume::Nothing => prop_assert!(false, "L_b is never empty"),
            }
        }

        #[test]
        fn kept_volume_is_inside_the_crop_volume(seed in any::<u64>(), points in proptest::collection::vec(unit_point(), 64)) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pair = sample_pair(&mut rng);
            for p in points {
                prop_assert!(!pair.in_kept(p) || pair.in_crop(p));
            }
        }

        #[test]
        fn extra_volume_never_nests_in_the_kept_one_unless_everything(seed in any::<u64>()) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pair = sample_pair(&mut rng);
            if pair.extra != Volume::Everything {
                prop_assert!(!pair.extra.is_inside(&pair.kept));
            }
        }

        #[test]
        fn nesting_test_agrees_with_dense_sampling(sa in any::<u64>(), sb in any::<u64>()) {
            // `is_inside` claims nesting exactly when no cube point is in the inner volume but
            // not the outer one; check on a dense 1-D grid along both axes' coordinates.
            let va = sample_volume(&mut ChaCha8Rng::seed_from_u64(sa));
            let vb = sample_volume(&mut ChaCha8Rng::seed_from_u64(sb));
            let grid: Vec<f32> = (0..=200).map(|i| i as f32 / 200.0).collect();
            let mut counterexample = false;
            for &x in &grid {
                for &y in &[0.0f32, 0.37, 1.0] {
                    for p in [Vec3::new(x, y, y), Vec3::new(y, x, y), Vec3::new(y, y, x)] {
                        if vb.contains(p) && !va.contains(p) {
                            counterexample = true;
                        }
                    }
                }
            }
            if vb.is_inside(&va) {
                prop_assert!(!counterexample);
            }
        }

        #[test]
        fn unit_box_maps_the_extremes_to_zero_and_one(points in proptest::collection::vec((-5.0f32..5.0, -5.0f32..5.0, -5.0f32..5.0), 2..20)) {
            let pts: Vec<Vec3> = points.iter().map(|&(x, y, z)| Vec3::new(x, y, z)).collect();
            let ub = UnitBox::of_points(pts.iter().copied()).ok_or_else(|| TestCaseError::fail("no box"))?;
            for p in &pts {
                let u = ub.to_unit(*p);
                prop_assert!(u.min_element() >= -1e-5 && u.max_element() <= 1.0 + 1e-5);
            }
        }
    }

    #[test]
    fn same_axis_band_inside_wider_band_is_detected() {
        let inner = Volume::Slab {
            axis: Axis::Y,
            region: Region::Band { b: 0.5, c: 0.1 },
        };
        let outer = Volume::Slab {
            axis: Axis::Y,
            region: Region::Band { b: 0.5, c: 0.3 },
        };
        assert!(inner.is_inside(&outer));
        assert!(!outer.is_inside(&inner));
        let other_axis = Volume::Slab {
            axis: Axis::X,
            region: Region::Band { b: 0.5, c: 0.1 },
        };
        assert!(!other_axis.is_inside(&outer));
    }

    #[test]
    fn outside_band_nests_in_matching_one_sided_regions_only_when_both_parts_fit() {
        let outside = Volume::Slab {
            axis: Axis::Z,
            region: Region::OutsideBand { b: 0.5, c: 0.2 },
        };
        let below = Volume::Slab {
            axis: Axis::Z,
            region: Region::Below { a: 0.8 },
        };
        assert!(!outside.is_inside(&below));
        let wide_outside = Volume::Slab {
            axis: Axis::Z,
            region: Region::OutsideBand { b: 0.5, c: 0.1 },
        };
        assert!(outside.is_inside(&wide_outside));
    }

    #[test]
    fn flat_axis_maps_to_mid_cube() {
        let ub = UnitBox::of_points([Vec3::new(0.0, 1.0, 2.0), Vec3::new(1.0, 1.0, 4.0)]);
        let ub = ub.expect("two finite points have a box");
        assert_eq!(
            ub.to_unit(Vec3::new(1.0, 1.0, 3.0)),
            Vec3::new(1.0, 0.5, 0.5)
        );
        assert!(UnitBox::of_points([Vec3::new(f32::NAN, 0.0, 0.0)]).is_none());
        assert!(UnitBox::of_points(std::iter::empty()).is_none());
    }
}

//! The two conditioning inputs of schema version 2 (MODEL_SPEC.md sections 2.3 and 2.4): the
//! camera view a sketch was drawn in, and the deletion model's per-token vertex features.
//!
//! Both are tiny (8 and 9 values), so they are computed on the host in plain loops; the
//! networks add their projections to the sketch prefix and to the token embeddings.
//!
//! ```
//! use meshpad_engine::{view_features, ViewAngles};
//!
//! let front = ViewAngles { azimuth_deg: 0.0, elevation_deg: 30.0 };
//! let f = view_features(front);
//! // sin a, cos a, sin e, cos e, sin 2a, cos 2a, sin 2e, cos 2e
//! assert_eq!(f[0], 0.0);
//! assert_eq!(f[1], 1.0);
//! assert!((f[2] - 0.5).abs() < 1e-6);
//! ```

use crate::error::DecodeError;

/// Values of [`view_features`]: the width of `sketch.view.weight`'s input.
pub const VIEW_FEATURES: usize = 8;

/// Window radii of the deletion vertex features, in pixels.
pub const VERTEX_FEATURE_RADII: [u32; 3] = [1, 3, 6];

/// Values per token of the deletion vertex features: (keep, edit) window counts per radius,
/// (keep, edit) stroke distances, hidden.
pub const VERTEX_FEATURES: usize = 2 * VERTEX_FEATURE_RADII.len() + 3;

/// The `vertex_features` a config may name besides 0: the nine features, or the first six (the
/// window counts alone, what deletion models before the distances and the hidden flag were
/// trained on; such a model reads the first six values of every row).
pub const VERTEX_FEATURE_WIDTHS: [usize; 2] = [6, VERTEX_FEATURES];

/// The vertex features of one token of `S` (MODEL_SPEC.md section 2.3), in the order keep r1,
/// edit r1, keep r3, edit r3, keep r6, edit r6 (window counts, each clipped to `2r + 1`), keep
/// distance, edit distance (Chebyshev pixels to the nearest stroke, clipped to 31), hidden (0 or
/// 1). What `meshpad_sketch::vertex_features` returns per token.
pub type VertexCounts = [u8; VERTEX_FEATURES];

/// Per feature, the largest value and its divisor: `2r + 1` for the windows (3, 3, 7, 7, 13,
/// 13), 31 for the distances, 1 for the hidden flag.
pub const VERTEX_COUNT_MAX: [u8; VERTEX_FEATURES] = [3, 3, 7, 7, 13, 13, 31, 31, 1];

/// The camera view of a sketch: the azimuth and elevation of `meshpad_sketch::Camera`, in
/// degrees (the engine does not depend on the sketch crate; `Camera::azimuth_deg` and
/// `Camera::elevation_deg` give these values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewAngles {
    /// Azimuth in degrees: 0 front (+z), 90 right (+x), -90 left.
    pub azimuth_deg: f32,
    /// Elevation in degrees above the horizon.
    pub elevation_deg: f32,
}

impl ViewAngles {
    /// Checks that both angles are finite.
    pub fn check(self) -> Result<Self, DecodeError> {
        if self.azimuth_deg.is_finite() && self.elevation_deg.is_finite() {
            Ok(self)
        } else {
            Err(DecodeError::ViewNotFinite)
        }
    }
}

/// `[sin a, cos a, sin e, cos e, sin 2a, cos 2a, sin 2e, cos 2e]` with `a`, `e` the view's
/// azimuth and elevation in radians, computed in f64 and rounded to f32 (MODEL_SPEC.md
/// section 2.4; `view_features` in `training/meshpad_model.py`).
pub fn view_features(view: ViewAngles) -> [f32; VIEW_FEATURES] {
    let a = f64::from(view.azimuth_deg).to_radians();
    let e = f64::from(view.elevation_deg).to_radians();
    [
        a.sin(),
        a.cos(),
        e.sin(),
        e.cos(),
        (2.0 * a).sin(),
        (2.0 * a).cos(),
        (2.0 * e).sin(),
        (2.0 * e).cos(),
    ]
    .map(|x| x as f32)
}

/// `counts / VERTEX_COUNT_MAX` per feature (f32 division), the vertex feature vector of one
/// token.
pub fn vertex_feature_values(counts: &VertexCounts) -> [f32; VERTEX_FEATURES] {
    let mut out = [0.0; VERTEX_FEATURES];
    for ((o, &c), &m) in out.iter_mut().zip(counts).zip(&VERTEX_COUNT_MAX) {
        *o = f32::from(c) / f32::from(m);
    }
    out
}

/// Checks caller-given features against a body of `tokens` tokens: one row per token, every
/// value within `0..=VERTEX_COUNT_MAX`.
pub fn check_vertex_counts(counts: &[VertexCounts], tokens: usize) -> Result<(), DecodeError> {
    if counts.len() != tokens {
        return Err(DecodeError::VertexCountsLength {
            expected: tokens,
            found: counts.len(),
        });
    }
    for (position, row) in counts.iter().enumerate() {
        for (feature, (&c, &max)) in row.iter().zip(&VERTEX_COUNT_MAX).enumerate() {
            if c > max {
                return Err(DecodeError::VertexCountRange {
                    position,
                    feature,
                    count: c,
                    max,
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_features_follow_the_reference_formula() {
        let f = view_features(ViewAngles {
            azimuth_deg: -37.5,
            elevation_deg: 21.0,
        });
        let (a, e) = ((-37.5f64).to_radians(), 21.0f64.to_radians());
        let want = [
            a.sin(),
            a.cos(),
            e.sin(),
            e.cos(),
            (2.0 * a).sin(),
            (2.0 * a).cos(),
            (2.0 * e).sin(),
            (2.0 * e).cos(),
        ];
        for (g, w) in f.iter().zip(want) {
            assert_eq!(*g, w as f32);
        }
        assert!(ViewAngles {
            azimuth_deg: f32::NAN,
            elevation_deg: 0.0
        }
        .check()
        .is_err());
    }

    #[test]
    fn vertex_features_are_divided_by_their_maximum_and_checked() {
        let v = vertex_feature_values(&[3, 1, 7, 0, 13, 6, 31, 4, 1]);
        assert_eq!(
            v,
            [
                1.0,
                1.0 / 3.0,
                1.0,
                0.0,
                1.0,
                6.0 / 13.0,
                1.0,
                4.0 / 31.0,
                1.0
            ]
        );
        assert!(check_vertex_counts(&[[0; 9]; 4], 4).is_ok());
        assert_eq!(
            check_vertex_counts(&[[0; 9]; 3], 4),
            Err(DecodeError::VertexCountsLength {
                expected: 4,
                found: 3
            })
        );
        assert_eq!(
            check_vertex_counts(&[[0; 9], [0, 0, 8, 0, 0, 0, 0, 0, 0]], 2),
            Err(DecodeError::VertexCountRange {
                position: 1,
                feature: 2,
                count: 8,
                max: 7
            })
        );
        assert_eq!(
            check_vertex_counts(&[[0, 0, 0, 0, 0, 0, 32, 0, 0]], 1),
            Err(DecodeError::VertexCountRange {
                position: 0,
                feature: 6,
                count: 32,
                max: 31
            })
        );
    }
}

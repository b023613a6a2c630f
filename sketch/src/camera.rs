//! The sketch camera: azimuth and elevation on the upper viewing hemisphere.
//!
//! Conventions (shared by every renderer and by the training data):
//!
//! - World axes: `+y` is up, `+z` is the front of the object, `+x` its right as seen from the
//!   front. Meshes are expected unit-cube normalised (`Mesh::normalized`: centred, inside
//!   `[-0.5, 0.5]^3`), so the whole mesh lies in the sphere of radius `sqrt(3)/2` about the
//!   origin.
//! - The camera sits at distance [`CAMERA_DISTANCE`] from the origin and looks at it. Azimuth
//!   rotates it about `+y`: `0` is in front (on `+z`, looking along `-z`), `+90` on the right
//!   (`+x`), `-90` on the left. Elevation tilts it up toward `+y`: `0` is level, `90` would be
//!   straight above. Position: `d * (cos(el) sin(az), sin(el), cos(el) cos(az))`.
//! - Projection: perspective, vertical and horizontal field of view [`FOV_Y_DEG`] (square
//!   images), chosen with the distance so the bounding sphere of the unit cube always fits
//!   (`asin(0.866 / 2.6) = 19.5 deg < 20 deg`), whatever the view.
//! - Image: `x` to the right, `y` down, pixel `(i, j)` sampled at its centre `(i + 0.5, j + 0.5)`.
//!   Depth is the view-space distance along the viewing axis (not the distance to the eye).

use std::fmt;
use std::str::FromStr;

use glam::{Mat4, Vec2, Vec3};

use crate::SketchError;

/// Distance from the camera to the origin, in unit-cube units.
pub const CAMERA_DISTANCE: f32 = 2.6;
/// Vertical (and horizontal) field of view in degrees.
pub const FOV_Y_DEG: f32 = 40.0;
/// Points nearer to the camera than this (view-space depth) are not rendered.
pub const NEAR: f32 = 0.05;
/// Depth given to background pixels when an edge detector needs a finite value: behind the
/// whole unit cube (`CAMERA_DISTANCE + 0.87`), with margin.
pub const BACKGROUND_DEPTH: f32 = CAMERA_DISTANCE + 1.0;
/// Training range of the azimuth in degrees (paper, appendix B).
pub const TRAIN_AZIMUTH_DEG: (f32, f32) = (-90.0, 90.0);
/// Training range of the elevation in degrees (paper, appendix B).
pub const TRAIN_ELEVATION_DEG: (f32, f32) = (0.0, 60.0);
/// Elevation of the five named evaluation views.
pub const VIEW_ELEVATION_DEG: f32 = 30.0;

/// Largest accepted elevation: at 90 deg the camera's up direction is undefined.
const MAX_ELEVATION_DEG: f32 = 89.0;

/// The five evaluation views of the paper, all at [`VIEW_ELEVATION_DEG`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum View {
    /// Azimuth -90: from the left.
    TopLeft,
    /// Azimuth -45.
    TopFrontLeft,
    /// Azimuth 0: from the front.
    TopFront,
    /// Azimuth 45.
    TopFrontRight,
    /// Azimuth 90: from the right.
    TopRight,
}

impl View {
    /// All five views, left to right.
    pub const ALL: [View; 5] = [
        View::TopLeft,
        View::TopFrontLeft,
        View::TopFront,
        View::TopFrontRight,
        View::TopRight,
    ];

    /// The names of [`View::ALL`], comma-separated: what an unknown name is told to pick
    /// from.
    pub fn names() -> String {
        View::ALL.map(View::name).join(", ")
    }

    /// The kebab-case name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            View::TopLeft => "top-left",
            View::TopFrontLeft => "top-front-left",
            View::TopFront => "top-front",
            View::TopFrontRight => "top-front-right",
            View::TopRight => "top-right",
        }
    }

    /// The view's azimuth in degrees.
    pub fn azimuth_deg(self) -> f32 {
        match self {
            View::TopLeft => -90.0,
            View::TopFrontLeft => -45.0,
            View::TopFront => 0.0,
            View::TopFrontRight => 45.0,
            View::TopRight => 90.0,
        }
    }
}

impl fmt::Display for View {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for View {
    type Err = SketchError;

    fn from_str(s: &str) -> Result<View, SketchError> {
        View::ALL
            .into_iter()
            .find(|v| v.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| SketchError::UnknownView { name: s.to_owned() })
    }
}

/// A camera on the upper viewing hemisphere looking at the origin (see the module docs for
/// the conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    azimuth_deg: f32,
    elevation_deg: f32,
    view: Mat4,
}

impl Camera {
    /// A camera at the given azimuth (`[-180, 180]`) and elevation (`[0, 89]`) in degrees.
    pub fn new(azimuth_deg: f32, elevation_deg: f32) -> Result<Camera, SketchError> {
        check_range("azimuth", azimuth_deg, -180.0, 180.0)?;
        check_range("elevation", elevation_deg, 0.0, MAX_ELEVATION_DEG)?;
        let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        let eye = CAMERA_DISTANCE * Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos());
        Ok(Camera {
            azimuth_deg,
            elevation_deg,
            view: Mat4::look_at_rh(eye, Vec3::ZERO, Vec3::Y),
        })
    }

    /// The camera of a named evaluation view.
    pub fn view(v: View) -> Camera {
        // The named angles are inside the accepted ranges, so this cannot fail; the fallback
        // only keeps the function total.
        Camera::new(v.azimuth_deg(), VIEW_ELEVATION_DEG).unwrap_or(Camera::FRONT)
    }

    /// The level front camera (azimuth 0, elevation 0).
    pub const FRONT: Camera = Camera {
        azimuth_deg: 0.0,
        elevation_deg: 0.0,
        view: Mat4::from_cols_array(&[
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            -CAMERA_DISTANCE,
            1.0,
        ]),
    };

    /// Azimuth in degrees.
    pub fn azimuth_deg(&self) -> f32 {
        self.azimuth_deg
    }

    /// Elevation in degrees.
    pub fn elevation_deg(&self) -> f32 {
        self.elevation_deg
    }

    /// The world-to-view matrix (right-handed, the camera looks along view-space `-z`).
    pub fn view_matrix(&self) -> Mat4 {
        self.view
    }

    /// The camera position in world space.
    pub fn eye(&self) -> Vec3 {
        self.view.inverse().transform_point3(Vec3::ZERO)
    }

    /// `tan(FOV_Y / 2)`: view-space `x / depth` and `y / depth` of the image border.
    pub fn tan_half_fov() -> f32 {
        (FOV_Y_DEG.to_radians() * 0.5).tan()
    }

    /// Projects a world point onto a `size`-pixel square image: pixel coordinates (continuous,
    /// `y` down) and view depth; `None` when the point is nearer than [`NEAR`].
    pub fn project(&self, p: Vec3, size: u32) -> Option<(Vec2, f32)> {
        let v = self.view.transform_point3(p);
        let depth = -v.z;
        if depth.is_nan() || depth < NEAR {
            return None;
        }
        let s = size as f32;
        let k = 0.5 * s / (Camera::tan_half_fov() * depth);
        Some((Vec2::new(0.5 * s + v.x * k, 0.5 * s - v.y * k), depth))
    }
}

fn check_range(what: &'static str, value: f32, min: f32, max: f32) -> Result<(), SketchError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(SketchError::InvalidCamera {
            what,
            value,
            min,
            max,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_parse_and_round_trip() {
        for v in View::ALL {
            assert_eq!(v.name().parse::<View>().ok(), Some(v));
        }
        assert!(matches!(
            "top-back".parse::<View>(),
            Err(SketchError::UnknownView { .. })
        ));
        // Case and surrounding blanks do not matter.
        assert_eq!(" Top-Left ".parse::<View>().ok(), Some(View::TopLeft));
    }

    #[test]
    fn an_unknown_view_lists_the_valid_names() {
        let e = "top-frnt".parse::<View>().unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown view \"top-frnt\": the views are top-left, top-front-left, top-front, \
             top-front-right, top-right"
        );
        for v in View::ALL {
            assert!(e.contains(v.name()), "{e}");
        }
    }

    #[test]
    fn rejects_bad_angles() {
        assert!(Camera::new(f32::NAN, 10.0).is_err());
        assert!(Camera::new(0.0, -1.0).is_err());
        assert!(Camera::new(0.0, 90.0).is_err());
        assert!(Camera::new(181.0, 0.0).is_err());
        assert!(Camera::new(-90.0, 60.0).is_ok());
    }

    #[test]
    fn front_constant_matches_constructor() {
        let c = Camera::new(0.0, 0.0).unwrap();
        assert!(c
            .view_matrix()
            .abs_diff_eq(Camera::FRONT.view_matrix(), 1e-6));
    }

    #[test]
    fn azimuth_and_elevation_place_the_eye() {
        let right = Camera::new(90.0, 0.0).unwrap().eye();
        assert!(right.abs_diff_eq(Vec3::new(CAMERA_DISTANCE, 0.0, 0.0), 1e-5));
        let up = Camera::new(0.0, 60.0).unwrap().eye();
        assert!(up.y > 2.0 && up.z > 0.0 && up.x.abs() < 1e-5);
    }

    #[test]
    fn projection_orientation_and_fit() {
        let c = Camera::FRONT;
        let (centre, d) = c.project(Vec3::ZERO, 100).unwrap();
        assert!(centre.abs_diff_eq(Vec2::new(50.0, 50.0), 1e-4));
        assert!((d - CAMERA_DISTANCE).abs() < 1e-5);
        // +x is right, +y is up (smaller row index).
        let (px, _) = c.project(Vec3::new(0.3, 0.3, 0.0), 100).unwrap();
        assert!(px.x > 50.0 && px.y < 50.0);
        // Every cube corner is inside the frame from every training-range view.
        for az in [-90.0, -45.0, 0.0, 30.0, 90.0] {
            for el in [0.0, 30.0, 60.0] {
                let cam = Camera::new(az, el).unwrap();
                for i in 0..8 {
                    let corner = Vec3::new(
                        if i & 1 == 0 { -0.5 } else { 0.5 },
                        if i & 2 == 0 { -0.5 } else { 0.5 },
                        if i & 4 == 0 { -0.5 } else { 0.5 },
                    );
                    let (p, _) = cam.project(corner, 128).unwrap();
                    assert!(p.min_element() > 0.0 && p.max_element() < 128.0, "{p}");
                }
            }
        }
    }
}

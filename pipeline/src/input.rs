//! Turning raw request parts (view text or angles, PNG bytes, mesh files) into the validated
//! values the operations take. Every failure names the request field it is about.

use std::str::FromStr;

use meshpad_mesh::io::{self, Format, Limits};
use meshpad_mesh::{Mesh, QuantizedMesh};
use meshpad_sketch::{
    decode_image, photo_to_sketch, Camera, ImageLimits, SketchError, StrokeSet, View,
};

use crate::error::PipelineError;

/// Azimuth range the models were trained on, degrees.
pub const AZIMUTH_RANGE: (f32, f32) = (-90.0, 90.0);
/// Elevation range the models were trained on, degrees.
pub const ELEVATION_RANGE: (f32, f32) = (0.0, 60.0);

/// The largest mesh an operation accepts, in faces and vertices (the models' sequences hold
/// far fewer faces on the grid; this bounds the work done before they are asked).
pub const MAX_INPUT_FACES: usize = 200_000;

/// A camera for a request, checked against the models' training range.
pub fn camera(azimuth_deg: f32, elevation_deg: f32) -> Result<Camera, PipelineError> {
    let check = |field, v: f32, (lo, hi): (f32, f32)| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(PipelineError::invalid(
                field,
                format!("{v} is outside [{lo}, {hi}] degrees, the range the models know"),
            ))
        }
    };
    check("view.azimuth_deg", azimuth_deg, AZIMUTH_RANGE)?;
    check("view.elevation_deg", elevation_deg, ELEVATION_RANGE)?;
    Camera::new(azimuth_deg, elevation_deg)
        .map_err(|e| PipelineError::invalid("view", e.to_string()))
}

/// Parses a view: a name (top-left, top-front-left, top-front, top-front-right, top-right)
/// or `AZIMUTH,ELEVATION` in degrees. Anything else is refused with the names and the
/// angles' ranges.
pub fn parse_view(text: &str) -> Result<Camera, PipelineError> {
    if let Ok(v) = View::from_str(text) {
        return Ok(Camera::view(v));
    }
    let bad = || {
        let ((az_lo, az_hi), (el_lo, el_hi)) = (AZIMUTH_RANGE, ELEVATION_RANGE);
        PipelineError::invalid(
            "view",
            format!(
                "{text:?} is neither a view name ({}) nor AZIMUTH,ELEVATION in degrees \
                 (azimuth in [{az_lo}, {az_hi}], elevation in [{el_lo}, {el_hi}], e.g. -45,30)",
                View::names()
            ),
        )
    };
    let (az, el) = text.split_once(',').ok_or_else(bad)?;
    let az: f32 = az.trim().parse().map_err(|_| bad())?;
    let el: f32 = el.trim().parse().map_err(|_| bad())?;
    camera(az, el)
}

/// How the pixels of a sketch input are to be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SketchKind {
    /// A line drawing: dark strokes (black kept, red edit) on white.
    #[default]
    Drawing,
    /// A photo or render: its Canny edges become the strokes (paper, image conditioning).
    Image,
}

fn sketch_error(field: &'static str, e: SketchError) -> PipelineError {
    PipelineError::invalid(field, e.to_string())
}

/// Reads a sketch input at the model's `size`.
///
/// Drawings may be PNG only; images may be PNG or JPEG. Header sizes are checked against
/// [`ImageLimits`] before any pixel is decoded.
pub fn read_sketch(
    bytes: &[u8],
    kind: SketchKind,
    size: u32,
    field: &'static str,
) -> Result<StrokeSet, PipelineError> {
    let limits = ImageLimits::default();
    match kind {
        SketchKind::Drawing => {
            StrokeSet::from_png(bytes, size, &limits).map_err(|e| sketch_error(field, e))
        }
        SketchKind::Image => {
            let img = decode_image(bytes, &limits).map_err(|e| sketch_error(field, e))?;
            Ok(StrokeSet::keep_only(photo_to_sketch(&img, size)))
        }
    }
}

/// A sketch input that must hold strokes.
pub fn read_nonempty_sketch(
    bytes: &[u8],
    kind: SketchKind,
    size: u32,
    field: &'static str,
) -> Result<StrokeSet, PipelineError> {
    let s = read_sketch(bytes, kind, size, field)?;
    if s.all().is_empty() {
        return Err(PipelineError::invalid(field, "the sketch has no strokes"));
    }
    Ok(s)
}

/// Checks a client mesh for an operation: within [`MAX_INPUT_FACES`], and, when it has
/// faces, something left on the grid after clean-up (a mesh whose faces are all degenerate
/// cannot be seen by the models). An empty mesh is accepted: it is the start of a creation.
pub fn check_mesh(mesh: &Mesh, field: &'static str) -> Result<(), PipelineError> {
    check_mesh_size(mesh, field)?;
    check_grid(mesh, &QuantizedMesh::from_mesh(mesh), field)
}

/// The size half of [`check_mesh`].
pub fn check_mesh_size(mesh: &Mesh, field: &'static str) -> Result<(), PipelineError> {
    if mesh.faces().len() > MAX_INPUT_FACES || mesh.vertices().len() > 3 * MAX_INPUT_FACES {
        return Err(PipelineError::invalid(
            field,
            format!(
                "{} faces and {} vertices; at most {MAX_INPUT_FACES} faces are accepted",
                mesh.faces().len(),
                mesh.vertices().len()
            ),
        ));
    }
    Ok(())
}

/// The grid half of [`check_mesh`], given the mesh's quantized copy.
pub fn check_grid(
    mesh: &Mesh,
    grid: &QuantizedMesh,
    field: &'static str,
) -> Result<(), PipelineError> {
    if !mesh.is_empty() && grid.is_empty() {
        return Err(PipelineError::invalid(
            field,
            format!(
                "all {} faces are degenerate (no area on the 128-bin grid): nothing is left after clean-up",
                mesh.faces().len()
            ),
        ));
    }
    Ok(())
}

/// A client mesh from packed positions (`x, y, z` per vertex) and indices (three per face):
/// the wire form of the API.
pub fn mesh_from_buffers(
    positions: &[f32],
    indices: &[u32],
    field: &'static str,
) -> Result<Mesh, PipelineError> {
    if !positions.len().is_multiple_of(3) {
        return Err(PipelineError::invalid(
            field,
            format!("{} position values is not a multiple of 3", positions.len()),
        ));
    }
    if !indices.len().is_multiple_of(3) {
        return Err(PipelineError::invalid(
            field,
            format!("{} indices is not a multiple of 3", indices.len()),
        ));
    }
    if indices.len() / 3 > MAX_INPUT_FACES || positions.len() / 3 > 3 * MAX_INPUT_FACES {
        return Err(PipelineError::invalid(
            field,
            format!("at most {MAX_INPUT_FACES} faces are accepted"),
        ));
    }
    let vertices = positions
        .chunks_exact(3)
        .map(|c| glam::Vec3::new(c[0], c[1], c[2]))
        .collect();
    let faces = indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let mesh =
        Mesh::new(vertices, faces).map_err(|e| PipelineError::invalid(field, e.to_string()))?;
    check_mesh(&mesh, field)?;
    Ok(mesh)
}

/// A client mesh from file bytes in `format`, with [`MAX_INPUT_FACES`] enforced while
/// parsing. Refuses files with no face left after clean-up.
pub fn mesh_from_file(
    bytes: &[u8],
    format: Format,
    field: &'static str,
) -> Result<Mesh, PipelineError> {
    let limits = Limits {
        max_faces: MAX_INPUT_FACES,
        max_vertices: 3 * MAX_INPUT_FACES,
        ..Limits::default()
    };
    let mesh = io::import_bytes(bytes, format, &limits)
        .map_err(|e| PipelineError::invalid(field, error_chain(&e)))?;
    if mesh.is_empty() {
        return Err(PipelineError::invalid(field, "the file has no faces"));
    }
    check_mesh(&mesh, field)?;
    Ok(mesh)
}

/// `e` and its sources on one line.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_are_names_or_angles() {
        for v in View::ALL {
            assert_eq!(parse_view(v.name()).unwrap(), Camera::view(v));
        }
        assert_eq!(
            parse_view(" -45 , 30 ").unwrap(),
            Camera::view(View::TopFrontLeft)
        );
        let e = parse_view("120,30").unwrap_err().to_string();
        assert!(
            e.contains("view.azimuth_deg") || e.contains("[-90, 90]"),
            "{e}"
        );
    }

    #[test]
    fn a_mistyped_view_is_told_the_names_and_the_angle_form() {
        for text in ["top-frnt", "front", "-45;30", "a,b", ""] {
            let e = parse_view(text).unwrap_err().to_string();
            for v in View::ALL {
                assert!(e.contains(v.name()), "{text:?}: {e}");
            }
            assert!(e.contains("AZIMUTH,ELEVATION in degrees"), "{e}");
            assert!(e.contains("[-90, 90]") && e.contains("[0, 60]"), "{e}");
        }
        assert_eq!(
            parse_view("top-frnt").unwrap_err().to_string(),
            "invalid view: \"top-frnt\" is neither a view name (top-left, top-front-left, \
             top-front, top-front-right, top-right) nor AZIMUTH,ELEVATION in degrees (azimuth \
             in [-90, 90], elevation in [0, 60], e.g. -45,30)"
        );
    }

    #[test]
    fn an_empty_sketch_says_it_is_empty() {
        for kind in [SketchKind::Drawing, SketchKind::Image] {
            let e = read_sketch(&[], kind, 128, "sketch.png").unwrap_err();
            assert!(e.is_invalid_argument(), "{e:?}");
            assert_eq!(
                e.to_string(),
                "invalid sketch.png: the image is empty (0 bytes)",
                "{kind:?}"
            );
        }
        // Bytes that are not a PNG are still told so.
        let e = read_sketch(b"GIF89a", SketchKind::Drawing, 128, "sketch.png").unwrap_err();
        assert_eq!(e.to_string(), "invalid sketch.png: not a PNG image");
    }
}

//! Decoding held to the sketch: the grid vertices a request may generate, from the region its
//! strokes enclose.
//!
//! Every point of an object projects inside the object's own silhouette in the sketch's view,
//! and the sketch's camera is fixed for the models' unit cube (`meshpad_sketch::camera`), so a
//! grid vertex whose centre projects outside the filled strokes (grown by a margin for the
//! quantization and for strokes drawn a little inside the outline) cannot belong to what was
//! drawn. [`silhouette_mask`] turns that region into the engine's [`CoordinateMask`]; the
//! engine's grammar then masks coordinate tokens that would leave it, for the head and for the
//! speculator alike. The same holds for every point of every face, so [`SketchHold::Faces`]
//! also masks a `z` whose vertex would complete a face whose projected triangle leaves the
//! region (judged on a grid of points over the triangle); where no `z` passes that test, the
//! vertex test alone applies.
//!
//! A sketch whose outline stays open after gap closing encloses nothing but its own strokes;
//! holding a mesh to those would cut away its interior, so such a sketch (one whose filled
//! region is not at least [`MIN_FILL_RATIO`] times its stroke pixels) gets no constraint
//! rather than a wrong one. For an addition the region is that of the whole edited sketch
//! (kept and new strokes together): the new part may lean on the kept one.

use std::fmt;
use std::str::FromStr;

use meshpad_engine::{Constraint, CoordinateConstraint, CoordinateMask};
use meshpad_mesh::dequantize;
use meshpad_sketch::silhouette::{fill_silhouette, SILHOUETTE_CLOSE_PX};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};
use serde::Serialize;

use crate::error::PipelineError;

/// The filled region must cover at least this many times the stroke pixels for the fill to
/// count as a silhouette (a closed outline encloses far more than its own strokes; an open
/// one, nothing).
pub const MIN_FILL_RATIO: f64 = 1.5;

/// The default margin, in pixels at the model's image size, that the silhouette grows by.
pub const DEFAULT_MARGIN_PX: u32 = 2;

/// How decoding is held to the sketch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum SketchHold {
    /// Vertices anywhere in the unit cube.
    Off,
    /// Vertices whose projection lies in the filled strokes grown by `margin_px` pixels.
    Silhouette {
        /// How far (Chebyshev pixels at the model's image size) the region grows.
        margin_px: u32,
    },
    /// As [`SketchHold::Silhouette`], and the faces' projected triangles too.
    Faces {
        /// How far (Chebyshev pixels at the model's image size) the region grows.
        margin_px: u32,
    },
}

impl SketchHold {
    /// The largest margin accepted: past this the region covers the whole cube's projection.
    pub const MAX_MARGIN_PX: u32 = 32;

    /// Checks the margin's range.
    pub fn validate(&self) -> Result<(), PipelineError> {
        match *self {
            SketchHold::Silhouette { margin_px } | SketchHold::Faces { margin_px }
                if margin_px > Self::MAX_MARGIN_PX =>
            {
                Err(PipelineError::invalid(
                    "hold",
                    format!("margin {margin_px} px is more than {}", Self::MAX_MARGIN_PX),
                ))
            }
            _ => Ok(()),
        }
    }

    /// The margin, where the hold is on.
    pub fn margin_px(&self) -> Option<u32> {
        match *self {
            SketchHold::Off => None,
            SketchHold::Silhouette { margin_px } | SketchHold::Faces { margin_px } => {
                Some(margin_px)
            }
        }
    }
}

impl fmt::Display for SketchHold {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SketchHold::Off => f.write_str("off"),
            SketchHold::Silhouette { margin_px } => write!(f, "silhouette:{margin_px}"),
            SketchHold::Faces { margin_px } => write!(f, "faces:{margin_px}"),
        }
    }
}

impl FromStr for SketchHold {
    type Err = PipelineError;

    /// `off`, `silhouette` or `faces` (the default margin), `silhouette:N` or `faces:N` (N
    /// pixels).
    fn from_str(s: &str) -> Result<SketchHold, PipelineError> {
        let bad = || {
            PipelineError::invalid(
                "hold",
                format!("`{s}` is not one of off, silhouette[:PIXELS], faces[:PIXELS]"),
            )
        };
        let hold = match s.trim() {
            "off" => SketchHold::Off,
            "silhouette" => SketchHold::Silhouette {
                margin_px: DEFAULT_MARGIN_PX,
            },
            "faces" => SketchHold::Faces {
                margin_px: DEFAULT_MARGIN_PX,
            },
            other => {
                let (kind, px) = other.split_once(':').ok_or_else(bad)?;
                let margin_px = px.parse().map_err(|_| bad())?;
                match kind {
                    "silhouette" => SketchHold::Silhouette { margin_px },
                    "faces" => SketchHold::Faces { margin_px },
                    _ => return Err(bad()),
                }
            }
        };
        hold.validate()?;
        Ok(hold)
    }
}

/// The region a sketch's strokes enclose, or `None` where the outline does not close (see the
/// module docs) or there are no strokes.
pub fn enclosed_region(strokes: &Bitmap) -> Option<Bitmap> {
    let ink = strokes.count();
    if ink == 0 {
        return None;
    }
    let filled = fill_silhouette(strokes, SILHOUETTE_CLOSE_PX);
    (filled.count() as f64 >= MIN_FILL_RATIO * ink as f64).then_some(filled)
}

/// The grid vertices a request with `strokes` seen from `camera` may generate under `hold`;
/// `None` for no constraint (hold off, no strokes, an outline that does not close, or a region
/// no grid vertex projects into).
pub fn silhouette_mask(
    strokes: &StrokeSet,
    camera: &Camera,
    hold: SketchHold,
) -> Option<CoordinateMask> {
    mask_of(&held_region(strokes, hold)?, camera)
}

/// The region `hold` keeps vertices in: the strokes' enclosed region grown by its margin.
fn held_region(strokes: &StrokeSet, hold: SketchHold) -> Option<Bitmap> {
    Some(enclosed_region(&strokes.all())?.dilate(hold.margin_px()?))
}

fn mask_of(region: &Bitmap, camera: &Camera) -> Option<CoordinateMask> {
    let grid = GridProjector::new(camera, region.width());
    CoordinateMask::from_fn(|v| {
        grid.pixel(v)
            .is_some_and(|p| region.get(p.x.floor() as i64, p.y.floor() as i64))
    })
}

/// Projects grid vertices into a `size`-pixel sketch as [`Camera::project`] does. The view
/// transform is affine, so a vertex's view-space position is the sum of one precomputed term
/// per axis: the two million vertices of a mask cost three additions and a division each
/// instead of a matrix product.
#[derive(Debug)]
struct GridProjector {
    axis: [[glam::Vec3; 128]; 3],
    size: f32,
    /// `0.5 * size / tan(FOV_Y / 2)`: pixels per unit of `x / depth`.
    scale: f32,
}

impl GridProjector {
    fn new(camera: &Camera, size: u32) -> GridProjector {
        let m = camera.view_matrix();
        let mut axis = [[glam::Vec3::ZERO; 128]; 3];
        let origin = m.transform_point3(glam::Vec3::ZERO);
        for (a, terms) in axis.iter_mut().enumerate() {
            for (b, t) in terms.iter_mut().enumerate() {
                let mut q = [0u8; 3];
                q[a] = b as u8;
                let mut e = glam::Vec3::ZERO;
                e[a] = dequantize(q)[a];
                // The translation split evenly, so the three terms sum to the whole transform.
                *t = m.transform_vector3(e) + origin / 3.0;
            }
        }
        let size_f = size as f32;
        GridProjector {
            axis,
            size: size_f,
            scale: 0.5 * size_f / Camera::tan_half_fov(),
        }
    }

    fn pixel(&self, v: [u8; 3]) -> Option<glam::Vec2> {
        let [x, y, z] = v.map(usize::from);
        let p = self.axis[0].get(x)? + self.axis[1].get(y)? + self.axis[2].get(z)?;
        let depth = -p.z;
        if depth.is_nan() || depth < meshpad_sketch::camera::NEAR {
            return None;
        }
        let k = self.scale / depth;
        Some(glam::Vec2::new(
            0.5 * self.size + p.x * k,
            0.5 * self.size - p.y * k,
        ))
    }
}

/// The engine constraint of a request with `strokes` seen from `camera` under `hold`; `None`
/// where [`silhouette_mask`] gives none.
pub fn sketch_constraint(
    strokes: &StrokeSet,
    camera: &Camera,
    hold: SketchHold,
) -> Option<Constraint> {
    let region = held_region(strokes, hold)?;
    Some(match hold {
        SketchHold::Faces { .. } => Constraint::new(FaceHold::new(region, camera)?),
        _ => Constraint::new(mask_of(&region, camera)?),
    })
}

/// Points per triangle edge of the face test's barycentric grid.
const FACE_GRID: u32 = 6;

/// Side, in pixels, of the blocks the face test is judged on: a face's third vertex is placed
/// at its block's centre, which the margin absorbs, and a face costs a test per block instead
/// of per pixel.
const FACE_BLOCK: u32 = 2;

/// The vertex mask, and the face test ([`SketchHold::Faces`]): with the two vertices a new one
/// completes a face with, a coordinate is allowed only if some allowed vertex it leads to
/// projects into a block whose centre `c` makes the triangle of the three projections lie in
/// the region. That test depends on `c`'s block alone, so it is computed once per face (for
/// every block of the region) and kept for the vertex's three tokens; each `x`'s set of blocks
/// is precomputed, so the test for `x` is a bit-set intersection, and every grid vertex's block
/// is tabled, so the tests for `y` and `z` are lookups.
#[derive(Debug)]
struct FaceHold {
    mask: CoordinateMask,
    region: Bitmap,
    /// Centres of the blocks that hold a region pixel, with their block index.
    region_blocks: Vec<(glam::Vec2, u16)>,
    /// `x_blocks[x]`: the blocks the allowed vertices with that `x` project into.
    x_blocks: Vec<Vec<u64>>,
    /// The block of every grid vertex (`x * 128^2 + y * 128 + z`); `u16::MAX` off the image.
    vertex_block: Vec<u16>,
    blocks_per_row: u32,
    grid: GridProjector,
}

/// Blocks for which a face of the two keyed vertices stays inside.
struct GoodBlocks {
    key: ([u8; 3], [u8; 3]),
    /// The address of the hold the blocks were computed for (only compared).
    hold: usize,
    bits: Vec<u64>,
}

thread_local! {
    /// The last face's good blocks on this decoding thread: a vertex's three tokens ask about
    /// the same face one after another.
    static GOOD: std::cell::RefCell<Option<GoodBlocks>> = const { std::cell::RefCell::new(None) };
}

fn bit(bits: &[u64], i: usize) -> bool {
    bits[i / 64] >> (i % 64) & 1 == 1
}

impl FaceHold {
    /// `None` where no grid vertex projects into `region`.
    fn new(region: Bitmap, camera: &Camera) -> Option<FaceHold> {
        let size = region.width();
        let per_row = size.div_ceil(FACE_BLOCK);
        let words = (per_row * per_row) as usize / 64 + 1;
        let mut has_region = vec![false; (per_row * per_row) as usize];
        for y in 0..size {
            for x in 0..size {
                if region.get(i64::from(x), i64::from(y)) {
                    has_region[((y / FACE_BLOCK) * per_row + x / FACE_BLOCK) as usize] = true;
                }
            }
        }
        let half = FACE_BLOCK as f32 * 0.5;
        let region_blocks = (0..per_row * per_row)
            .filter(|&i| has_region[i as usize])
            .map(|i| {
                let (bx, by) = (i % per_row, i / per_row);
                let c = glam::Vec2::new(
                    (bx * FACE_BLOCK) as f32 + half,
                    (by * FACE_BLOCK) as f32 + half,
                );
                (c, i as u16)
            })
            .collect();
        // One projection per grid vertex gives both its block and the vertex mask.
        let grid = GridProjector::new(camera, size);
        let n = size as f32;
        let mut vertex_block = vec![u16::MAX; 128 * 128 * 128];
        let mask = CoordinateMask::from_fn(|v| {
            let Some(p) = grid.pixel(v) else {
                return false;
            };
            if p.x >= 0.0 && p.y >= 0.0 && p.x < n && p.y < n {
                let [x, y, z] = v.map(usize::from);
                let b = (p.y as u32 / FACE_BLOCK) * per_row + p.x as u32 / FACE_BLOCK;
                vertex_block[(x * 128 + y) * 128 + z] = b as u16;
            }
            region.get(p.x.floor() as i64, p.y.floor() as i64)
        })?;
        let mut x_blocks = vec![vec![0u64; words]; 128];
        for (x, blocks) in x_blocks.iter_mut().enumerate() {
            for y in 0..128u8 {
                for z in 0..128u8 {
                    let b = vertex_block[(x * 128 + usize::from(y)) * 128 + usize::from(z)];
                    if b != u16::MAX && mask.allows([x as u8, y, z]) {
                        blocks[usize::from(b) / 64] |= 1 << (b % 64);
                    }
                }
            }
        }
        Some(FaceHold {
            mask,
            region,
            region_blocks,
            x_blocks,
            vertex_block,
            blocks_per_row: per_row,
            grid,
        })
    }

    fn block(&self, v: [u8; 3]) -> Option<usize> {
        let [x, y, z] = v.map(usize::from);
        let b = *self.vertex_block.get((x * 128 + y) * 128 + z)?;
        (b != u16::MAX).then_some(usize::from(b))
    }

    fn pixel(&self, v: [u8; 3]) -> Option<glam::Vec2> {
        self.grid.pixel(v)
    }

    /// Whether every point of the grid over the projected triangle `abc` is in the region.
    fn triangle_inside(&self, a: glam::Vec2, b: glam::Vec2, c: glam::Vec2) -> bool {
        let n = FACE_GRID;
        for i in 0..=n {
            for j in 0..=n - i {
                let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
                let p = a + (b - a) * u + (c - a) * v;
                if !self.region.get(p.x.floor() as i64, p.y.floor() as i64) {
                    return false;
                }
            }
        }
        true
    }

    /// Runs `f` on the good blocks of a face with `face`'s two vertices.
    fn with_good<T>(&self, face: &[[u8; 3]; 2], f: impl FnOnce(&[u64]) -> T) -> Option<T> {
        let (a, b) = (self.pixel(face[0])?, self.pixel(face[1])?);
        let key = (face[0], face[1]);
        let me = self as *const FaceHold as usize;
        GOOD.with(|cell| {
            let mut cache = cell.borrow_mut();
            let fresh = cache.as_ref().is_some_and(|g| g.key == key && g.hold == me);
            if !fresh {
                let per_row = self.blocks_per_row as usize;
                let mut bits = vec![0u64; per_row * per_row / 64 + 1];
                for &(c, i) in &self.region_blocks {
                    if self.triangle_inside(a, b, c) {
                        let i = usize::from(i);
                        bits[i / 64] |= 1 << (i % 64);
                    }
                }
                *cache = Some(GoodBlocks {
                    key,
                    hold: me,
                    bits,
                });
            }
            cache.as_ref().map(|g| f(&g.bits))
        })
    }
}

impl CoordinateConstraint for FaceHold {
    fn next_bins(&self, prefix: &[u8], face: Option<&[[u8; 3]; 2]>) -> u128 {
        let bins = self.mask.next_bins(prefix);
        let Some(face) = face else {
            return bins;
        };
        let good_vertex = |bits: &[u64], v: [u8; 3]| self.block(v).is_some_and(|i| bit(bits, i));
        let narrowed = self.with_good(face, |bits| {
            let mut out = 0u128;
            match *prefix {
                [] => {
                    for x in 0..128usize {
                        if bins >> x & 1 == 1
                            && self.x_blocks[x].iter().zip(bits).any(|(p, g)| p & g != 0)
                        {
                            out |= 1 << x;
                        }
                    }
                }
                [x] => {
                    for y in 0..128u8 {
                        if bins >> y & 1 == 0 {
                            continue;
                        }
                        let zs = self.mask.next_bins(&[x, y]);
                        if (0..128u8).any(|z| zs >> z & 1 == 1 && good_vertex(bits, [x, y, z])) {
                            out |= 1 << y;
                        }
                    }
                }
                [x, y, ..] => {
                    for z in 0..128u8 {
                        if bins >> z & 1 == 1 && good_vertex(bits, [x, y, z]) {
                            out |= 1 << z;
                        }
                    }
                }
            }
            out
        });
        // No face of these two vertices stays inside: the vertex test alone.
        match narrowed {
            Some(out) if out != 0 => out,
            _ => bins,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_mesh::quantize;
    use meshpad_sketch::View;

    fn disc(size: u32, cx: f32, cy: f32, r: f32, outline_only: bool) -> Bitmap {
        let mut b = Bitmap::new(size, size);
        for y in 0..size as i64 {
            for x in 0..size as i64 {
                let d = ((x as f32 + 0.5 - cx).powi(2) + (y as f32 + 0.5 - cy).powi(2)).sqrt();
                if d <= r && (!outline_only || d > r - 1.5) {
                    b.set(x, y, true);
                }
            }
        }
        b
    }

    #[test]
    fn holds_vertices_to_the_filled_outline() {
        let camera = Camera::view(View::TopFront);
        let outline = disc(128, 64.0, 64.0, 12.0, true);
        let strokes = StrokeSet::keep_only(outline.clone());
        let mask = silhouette_mask(&strokes, &camera, SketchHold::Silhouette { margin_px: 0 })
            .expect("a closed outline");
        // The origin projects to the image centre, inside the disc; a cube corner far out.
        assert!(mask.allows(quantize(glam::Vec3::ZERO)));
        assert!(!mask.allows([0, 0, 0]) && !mask.allows([127, 127, 127]));
        let filled = disc(128, 64.0, 64.0, 12.0, false);
        let mut checked = 0;
        for x in (0..128u8).step_by(3) {
            for y in (0..128u8).step_by(3) {
                for z in (0..128u8).step_by(3) {
                    let (p, _) = camera.project(dequantize([x, y, z]), 128).unwrap();
                    let inside = filled.dilate(1).get(p.x.floor() as i64, p.y.floor() as i64);
                    if mask.allows([x, y, z]) {
                        assert!(inside, "{x} {y} {z} at {p}");
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 100);
        // A wider margin allows more.
        let wide =
            silhouette_mask(&strokes, &camera, SketchHold::Silhouette { margin_px: 4 }).unwrap();
        assert!(wide.allowed_vertices() > mask.allowed_vertices());
    }

    #[test]
    fn the_grid_projector_matches_the_camera() {
        for view in View::ALL {
            let camera = Camera::view(view);
            let grid = GridProjector::new(&camera, 128);
            for v in [
                [0, 0, 0],
                [127, 127, 127],
                [64, 3, 100],
                [5, 120, 60],
                [99, 42, 7],
            ] {
                let (want, _) = camera.project(dequantize(v), 128).unwrap();
                let got = grid.pixel(v).unwrap();
                assert!((want - got).length() < 1e-3, "{view} {v:?}: {want} {got}");
            }
        }
    }

    #[test]
    fn open_outlines_and_hold_off_give_no_constraint() {
        let camera = Camera::view(View::TopFrontLeft);
        // Half a circle: an open outline encloses nothing but itself.
        let mut arc = disc(128, 64.0, 64.0, 30.0, true);
        for y in 64..128 {
            for x in 0..128 {
                arc.set(x, y, false);
            }
        }
        let strokes = StrokeSet::keep_only(arc);
        let hold = SketchHold::Silhouette { margin_px: 2 };
        assert!(silhouette_mask(&strokes, &camera, hold).is_none());
        let empty = StrokeSet::keep_only(Bitmap::new(128, 128));
        assert!(silhouette_mask(&empty, &camera, hold).is_none());
        let closed = StrokeSet::keep_only(disc(128, 64.0, 64.0, 20.0, true));
        assert!(silhouette_mask(&closed, &camera, SketchHold::Off).is_none());
        assert!(silhouette_mask(&closed, &camera, hold).is_some());
    }

    #[test]
    fn faces_whose_triangle_leaves_the_region_are_masked() {
        // Two discs side by side: a face joining them spans the gap between.
        let camera = Camera::view(View::TopFront);
        let mut strokes = disc(128, 44.0, 64.0, 8.0, true);
        let right = disc(128, 84.0, 64.0, 8.0, true);
        for (p, &r) in strokes.pixels_mut().iter_mut().zip(right.pixels()) {
            *p |= r;
        }
        let strokes = StrokeSet::keep_only(strokes);
        let hold = SketchHold::Faces { margin_px: 0 };
        let c = sketch_constraint(&strokes, &camera, hold).unwrap();
        let vertices = silhouette_mask(&strokes, &camera, hold).unwrap();
        // A vertex in the left disc's middle, one in the right's (at the same depth).
        let find = |px: f32| {
            (0..128u8)
                .find(|&x| {
                    let v = [x, 64, 64];
                    camera.project(dequantize(v), 128).unwrap().0.x >= px
                })
                .map(|x| [x, 64, 64])
                .unwrap()
        };
        let (l, r) = (find(44.0), find(84.0));
        assert!(vertices.allows(l) && vertices.allows(r));
        // Completing a face with the left vertex twice (nearby) stays allowed near the left;
        // a face from the left disc to the right one is masked.
        let l2 = [l[0], l[1] + 1, l[2]];
        let bins = c.next_bins(&[r[0], r[1]], Some(&[l, l2]));
        let vertex_bins = vertices.next_bins(&[r[0], r[1]]);
        assert_ne!(vertex_bins, 0);
        // Where no z passes the face test, the vertex test alone applies.
        assert_eq!(bins, vertex_bins);
        let near = c.next_bins(&[l[0] + 1, l[1]], Some(&[l, l2]));
        assert_ne!(near, 0);
        assert!(near.count_ones() <= vertices.next_bins(&[l[0] + 1, l[1]]).count_ones());
    }

    #[test]
    fn holds_parse_and_print() {
        for (s, h) in [
            ("off", SketchHold::Off),
            (
                "silhouette",
                SketchHold::Silhouette {
                    margin_px: DEFAULT_MARGIN_PX,
                },
            ),
            ("silhouette:5", SketchHold::Silhouette { margin_px: 5 }),
        ] {
            let parsed: SketchHold = s.parse().unwrap();
            assert_eq!(parsed, h);
            assert_eq!(parsed.to_string().parse::<SketchHold>().unwrap(), h);
        }
        assert_eq!(
            "faces:3".parse::<SketchHold>().unwrap(),
            SketchHold::Faces { margin_px: 3 }
        );
        for bad in [
            "",
            "on",
            "silhouette:",
            "silhouette:-1",
            "silhouette:99",
            "edges:2",
        ] {
            assert!(bad.parse::<SketchHold>().is_err(), "{bad}");
        }
    }
}

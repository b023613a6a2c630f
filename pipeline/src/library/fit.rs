//! Fitting a library item to a sketch: the per-axis scale, offset and turn about the vertical
//! axis ([`Placement`]) that best align the item's render in the sketch's view with the
//! strokes, the 2D analogue of aligning a retrieved shape by its bounding box and then by ICP.
//!
//! The search is coarse to fine: the item's stroke bounding box is first matched to the
//! sketch's (scale, then offset, in the image plane) at each of a few turns, the best turn is
//! kept, and a coordinate descent on the seven parameters with halving steps refines it. Each
//! placement is scored by its render against the strokes ([`FitScore`]): the stroke Chamfer,
//! how far the silhouettes fail to overlap, and a small pull towards the item's own
//! proportions, since one view cannot say how deep a shape is and the item's depth is a better
//! guess than whatever the search drifts to where the render does not change.

use glam::{Quat, Vec2};
use meshpad_mesh::{Mesh, Vec3};
use meshpad_sketch::camera::{CAMERA_DISTANCE, FOV_Y_DEG};
use meshpad_sketch::distance::SketchDistance;
use meshpad_sketch::silhouette::{fill_silhouette, silhouette_iou, SILHOUETTE_CLOSE_PX};
use meshpad_sketch::{edge_map, Bitmap, Camera, CpuRenderer, Renderer};
use serde::Serialize;

use crate::error::PipelineError;

/// Weight of the silhouettes' non-overlap (`1 - IoU`) in a fit's score, in stroke Chamfer
/// units x1e-3: a tenth of the region missed costs what 0.4 px of mean stroke distance does.
pub const SILHOUETTE_WEIGHT: f64 = 30.0;
/// Weight of the squared log scale per axis: a 20% stretch costs a sixth of a Chamfer unit,
/// so the item keeps its proportions where the view cannot tell.
pub const SCALE_PULL: f64 = 4.0;
/// Weight of the squared offset along the view direction (unit-cube units), which a view only
/// sees as a change of size.
pub const DEPTH_PULL: f64 = 50.0;
/// Turns about the vertical axis tried at the coarse stage, in degrees.
pub const TURNS_DEG: [f32; 6] = [0.0, 90.0, -90.0, 180.0, 30.0, -30.0];
/// Per-axis scales are kept within `[1 / MAX_STRETCH, MAX_STRETCH]` of the item's.
pub const MAX_STRETCH: f32 = 3.0;

/// Where an item is put: `p -> turn(yaw) * (scale * p) + offset`, in the unit-cube frame the
/// item is normalised into (centred, longest side 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Placement {
    /// Scale per axis (x, y, z) before the turn.
    pub scale: Vec3,
    /// Offset after the turn.
    pub offset: Vec3,
    /// Turn about the vertical (y) axis, degrees, counter-clockwise seen from above.
    pub yaw_deg: f32,
}

impl Placement {
    /// The item as it is.
    pub const IDENTITY: Placement = Placement {
        scale: Vec3::ONE,
        offset: Vec3::ZERO,
        yaw_deg: 0.0,
    };

    /// Where `p` goes.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        Quat::from_rotation_y(self.yaw_deg.to_radians()) * (p * self.scale) + self.offset
    }

    /// `mesh` placed (same faces, in the same order).
    pub fn place(&self, mesh: &Mesh) -> Result<Mesh, PipelineError> {
        Mesh::new(
            mesh.vertices().iter().map(|&p| self.apply(p)).collect(),
            mesh.faces().to_vec(),
        )
        .map_err(|e| PipelineError::invalid("library item", e.to_string()))
    }

    fn params(&self) -> [f32; 7] {
        [
            self.scale.x.ln(),
            self.scale.y.ln(),
            self.scale.z.ln(),
            self.offset.x,
            self.offset.y,
            self.offset.z,
            self.yaw_deg,
        ]
    }

    fn from_params(p: &[f32; 7]) -> Placement {
        let lim = MAX_STRETCH.ln();
        let s = |v: f32| v.clamp(-lim, lim).exp();
        Placement {
            scale: Vec3::new(s(p[0]), s(p[1]), s(p[2])),
            offset: Vec3::new(p[3], p[4], p[5]),
            yaw_deg: p[6],
        }
    }
}

/// How a placed item's render matches the strokes; lower `total` is better.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FitScore {
    /// Symmetric 2D Chamfer x1e-3 between the strokes and the render's edge map.
    pub chamfer_1e3: f64,
    /// Intersection over union of the region the strokes enclose and the render's coverage.
    pub silhouette_iou: f64,
    /// `chamfer_1e3 + SILHOUETTE_WEIGHT * (1 - silhouette_iou)` plus the pulls towards the
    /// item's proportions and depth.
    pub total: f64,
}

/// A sketch prepared for fitting items to it.
#[derive(Debug, Clone)]
pub struct FitTarget {
    camera: Camera,
    size: u32,
    distance: SketchDistance,
    silhouette: Bitmap,
    bounds: Option<(Vec2, Vec2)>,
}

impl FitTarget {
    /// The strokes (all of them) of a sketch drawn in `camera`'s view.
    pub fn new(strokes: &Bitmap, camera: Camera) -> FitTarget {
        FitTarget {
            camera,
            size: strokes.width(),
            distance: SketchDistance::new(strokes),
            silhouette: fill_silhouette(strokes, SILHOUETTE_CLOSE_PX),
            bounds: pixel_bounds(strokes),
        }
    }

    /// The view the sketch was drawn in.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Scores `mesh` placed by `placement`.
    pub fn score(&self, mesh: &Mesh, placement: &Placement) -> Result<FitScore, PipelineError> {
        Ok(self.render(mesh, placement)?.0)
    }

    /// The score and the edge map of `mesh` placed by `placement`.
    fn render(
        &self,
        mesh: &Mesh,
        placement: &Placement,
    ) -> Result<(FitScore, Bitmap), PipelineError> {
        let vertices: Vec<Vec3> = mesh
            .vertices()
            .iter()
            .map(|&p| placement.apply(p))
            .collect();
        let buffers = CpuRenderer.render(&vertices, mesh.faces(), &self.camera, self.size)?;
        let edges = edge_map(&buffers);
        let mut coverage = Bitmap::new(self.size, self.size);
        for (p, f) in coverage.pixels_mut().iter_mut().zip(buffers.face_id()) {
            *p = f.is_some();
        }
        let chamfer_1e3 = self.distance.chamfer_1e3(&SketchDistance::new(&edges));
        let silhouette_iou = silhouette_iou(&self.silhouette, &coverage)?;
        let log_scale = [placement.scale.x, placement.scale.y, placement.scale.z]
            .map(|s| f64::from(s.ln()).powi(2))
            .iter()
            .sum::<f64>();
        let depth = f64::from(placement.offset.dot(self.view_dir()));
        let total = chamfer_1e3
            + SILHOUETTE_WEIGHT * (1.0 - silhouette_iou)
            + SCALE_PULL * log_scale
            + DEPTH_PULL * depth * depth;
        Ok((
            FitScore {
                chamfer_1e3,
                silhouette_iou,
                total,
            },
            edges,
        ))
    }

    /// Unit vector from the camera to the origin.
    fn view_dir(&self) -> Vec3 {
        (-self.camera.eye()).normalize_or_zero()
    }

    /// The camera's right and up vectors in world space.
    fn image_axes(&self) -> (Vec3, Vec3) {
        let inv = self.camera.view_matrix().inverse();
        (
            inv.transform_vector3(Vec3::X),
            inv.transform_vector3(Vec3::Y),
        )
    }

    /// Unit-cube units per pixel at the origin's depth.
    fn world_per_px(&self) -> f32 {
        2.0 * (FOV_Y_DEG.to_radians() * 0.5).tan() * CAMERA_DISTANCE / self.size as f32
    }

    /// `placement` with its scale and offset set so that the item's stroke bounding box
    /// covers the sketch's: the coarse, bounding-box stage.
    fn match_bounds(&self, mesh: &Mesh, placement: Placement) -> Result<Placement, PipelineError> {
        let Some((lo, hi)) = self.bounds else {
            return Ok(placement);
        };
        let mut p = placement;
        // Scale first (about the centre, which the scale does not move), then the offset.
        for stage in 0..2 {
            let (_, edges) = self.render(mesh, &p)?;
            let Some((rlo, rhi)) = pixel_bounds(&edges) else {
                return Ok(p);
            };
            if stage == 0 {
                let ratio = |a: f32, b: f32| if b > 1.0 { a / b } else { 1.0 };
                let (sx, sy) = (
                    ratio(hi.x - lo.x, rhi.x - rlo.x),
                    ratio(hi.y - lo.y, rhi.y - rlo.y),
                );
                // The image's horizontal extent comes from x and z, its vertical mostly from y.
                let lim = MAX_STRETCH.ln();
                let s = |v: f32| v.ln().clamp(-lim, lim).exp();
                p.scale *= Vec3::new(s(sx), s(sy), s(sx));
                p.offset *= Vec3::new(s(sx), s(sy), s(sx));
            } else {
                let shift = (lo + hi - rlo - rhi) * 0.5 * self.world_per_px();
                let (right, up) = self.image_axes();
                // Pixel y grows downwards.
                p.offset += right * shift.x - up * shift.y;
            }
        }
        Ok(p)
    }
}

/// An item placed on a sketch.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    /// The placement found.
    pub placement: Placement,
    /// Its score.
    pub score: FitScore,
    /// Placements scored to find it.
    pub evaluations: usize,
}

/// Halvings of the coordinate descent's steps.
pub const LEVELS: usize = 5;
/// Levels of a coarse fit ([`fit_coarse`]), which [`refine`] continues.
pub const COARSE_LEVELS: usize = 2;

/// Fits `mesh` (normalised to the unit cube) to `target`: the placement of lowest
/// [`FitScore::total`] the search finds, never worse than the item as it is.
pub fn fit(mesh: &Mesh, target: &FitTarget) -> Result<Fitted, PipelineError> {
    refine(mesh, target, &fit_coarse(mesh, target)?)
}

/// The bounding-box stage and the first [`COARSE_LEVELS`] levels of the descent: enough to
/// rank a few items against each other before the best is refined.
pub fn fit_coarse(mesh: &Mesh, target: &FitTarget) -> Result<Fitted, PipelineError> {
    let mut evaluations = 1usize;
    let mut best = (
        target.score(mesh, &Placement::IDENTITY)?,
        Placement::IDENTITY,
    );
    for turn in TURNS_DEG {
        let start = Placement {
            yaw_deg: turn,
            ..Placement::IDENTITY
        };
        let p = target.match_bounds(mesh, start)?;
        let s = target.score(mesh, &p)?;
        evaluations += 3;
        if s.total < best.0.total {
            best = (s, p);
        }
    }
    let start = Fitted {
        placement: best.1,
        score: best.0,
        evaluations,
    };
    descend(mesh, target, &start, 0..COARSE_LEVELS)
}

/// The rest of the descent from a [`fit_coarse`] result.
pub fn refine(mesh: &Mesh, target: &FitTarget, coarse: &Fitted) -> Result<Fitted, PipelineError> {
    descend(mesh, target, coarse, COARSE_LEVELS..LEVELS)
}

/// Coordinate descent from `from` over the step `levels` (level `l` halves the first steps
/// `l` times): log scale, offset (unit cube), degrees.
fn descend(
    mesh: &Mesh,
    target: &FitTarget,
    from: &Fitted,
    levels: std::ops::Range<usize>,
) -> Result<Fitted, PipelineError> {
    let mut evaluations = from.evaluations;
    let mut eval = |p: &[f32; 7]| -> Result<FitScore, PipelineError> {
        evaluations += 1;
        target.score(mesh, &Placement::from_params(p))
    };
    let first: [f32; 7] = [0.16, 0.16, 0.16, 0.06, 0.06, 0.06, 12.0];
    let mut params = from.placement.params();
    let mut score = from.score;
    for level in levels {
        let step = first.map(|s| s * 0.5f32.powi(level as i32));
        for _pass in 0..4 {
            let mut improved = false;
            for i in 0..7 {
                for sign in [1.0f32, -1.0] {
                    let mut q = params;
                    q[i] += sign * step[i];
                    let s = eval(&q)?;
                    if s.total < score.total {
                        (score, params, improved) = (s, q, true);
                        break;
                    }
                }
            }
            // A stretch moves the drawing's centre unless the offset follows: where no single
            // move helps, try each scale with each offset.
            if !improved {
                'pairs: for i in 0..3 {
                    for j in 3..6 {
                        for (si, sj) in [(1.0f32, 1.0f32), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                            let mut q = params;
                            q[i] += si * step[i];
                            q[j] += sj * step[j];
                            let s = eval(&q)?;
                            if s.total < score.total {
                                (score, params, improved) = (s, q, true);
                                break 'pairs;
                            }
                        }
                    }
                }
            }
            if !improved {
                break;
            }
        }
    }
    Ok(Fitted {
        placement: Placement::from_params(&params),
        score,
        evaluations,
    })
}

/// The bounding box of a bitmap's set pixels (pixel centres), `None` when it has none.
fn pixel_bounds(b: &Bitmap) -> Option<(Vec2, Vec2)> {
    let w = b.width() as usize;
    let mut lo = Vec2::splat(f32::MAX);
    let mut hi = Vec2::splat(f32::MIN);
    let mut any = false;
    for (i, _) in b.pixels().iter().enumerate().filter(|(_, &p)| p) {
        let q = Vec2::new((i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
        lo = lo.min(q);
        hi = hi.max(q);
        any = true;
    }
    any.then_some((lo, hi))
}

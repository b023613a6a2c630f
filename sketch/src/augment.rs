//! Training augmentations of sketches (paper, appendix B): a random affine and a random
//! elastic transform, plus stroke-width and jitter variation, all drawn from one seed.
//!
//! The warp is applied forward: every stroke pixel centre is moved by the affine map plus a
//! smooth elastic displacement plus a finer, smaller jitter displacement, and each pair of
//! 8-adjacent stroke pixels is redrawn as a line between their moved positions. Strokes thus
//! stay connected under any stretch (a backward nearest-pixel lookup would break thin strokes
//! when it shrinks them). Displacement fields are random vectors on a coarse grid of control
//! points, bilinearly interpolated (the usual cheap stand-in for a Gaussian-smoothed field).
//! Both channels move together, so `I_k` and `I_r` stay aligned and disjoint.

use glam::{Mat2, Vec2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{Bitmap, StrokeSet};

/// Ranges of the random sketch augmentation; lengths are fractions of the image side so the
/// same settings fit any resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augmentation {
    /// Largest rotation, degrees (uniform in `[-r, r]`).
    pub max_rotation_deg: f32,
    /// Scale range (uniform).
    pub scale: (f32, f32),
    /// Largest shear, degrees.
    pub max_shear_deg: f32,
    /// Largest translation per axis, fraction of the side.
    pub max_translate: f32,
    /// Amplitude of the elastic displacement, fraction of the side.
    pub elastic_amplitude: f32,
    /// Control cells per side of the elastic field (smaller = smoother).
    pub elastic_cells: u32,
    /// Amplitude of the jitter displacement, in pixels (a hand's wobble, resolution-free).
    pub jitter_px: f32,
    /// Control cells per side of the jitter field.
    pub jitter_cells: u32,
    /// Probability that strokes are drawn two pixels wide.
    pub thicken_probability: f32,
}

impl Default for Augmentation {
    /// Moderate settings: +-8 deg, scale 0.9-1.1, +-5 deg shear, 5% shifts, a 2% elastic
    /// field on a 4x4 grid, 0.7 px jitter on a 16x16 grid, thick strokes a third of the time.
    fn default() -> Self {
        Augmentation {
            max_rotation_deg: 8.0,
            scale: (0.9, 1.1),
            max_shear_deg: 5.0,
            max_translate: 0.05,
            elastic_amplitude: 0.02,
            elastic_cells: 4,
            jitter_px: 0.7,
            jitter_cells: 16,
            thicken_probability: 0.33,
        }
    }
}

impl Augmentation {
    /// The identity: `apply` returns its input unchanged.
    pub fn none() -> Augmentation {
        Augmentation {
            max_rotation_deg: 0.0,
            scale: (1.0, 1.0),
            max_shear_deg: 0.0,
            max_translate: 0.0,
            elastic_amplitude: 0.0,
            elastic_cells: 1,
            jitter_px: 0.0,
            jitter_cells: 1,
            thicken_probability: 0.0,
        }
    }

    /// Applies one random draw of the augmentation; the same seed gives the same result.
    pub fn apply(&self, s: &StrokeSet, seed: u64) -> StrokeSet {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (w, h) = s.dimensions();
        let side = w.max(h) as f32;
        let centre = Vec2::new(w as f32, h as f32) * 0.5;
        let rot = symmetric(&mut rng, self.max_rotation_deg).to_radians();
        let (lo, hi) = (
            self.scale.0.min(self.scale.1),
            self.scale.0.max(self.scale.1),
        );
        let scale = if hi > lo {
            rng.random_range(lo..=hi)
        } else {
            lo
        };
        let shear = symmetric(&mut rng, self.max_shear_deg).to_radians().tan();
        let shift = Vec2::new(
            symmetric(&mut rng, self.max_translate),
            symmetric(&mut rng, self.max_translate),
        ) * side;
        let linear =
            Mat2::from_angle(rot) * Mat2::from_cols(Vec2::X, Vec2::new(shear, 1.0)) * scale;
        let elastic = Field::random(
            &mut rng,
            self.elastic_cells,
            self.elastic_amplitude * side,
            w,
            h,
        );
        let jitter = Field::random(&mut rng, self.jitter_cells, self.jitter_px, w, h);
        let thicken = rng.random::<f32>() < self.thicken_probability;
        let warp = |x: i64, y: i64| -> (i64, i64) {
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let q = linear * (p - centre) + centre + shift + elastic.at(p) + jitter.at(p);
            // Back to the pixel containing q; NaN cannot occur (all inputs finite).
            ((q.x - 0.5).round() as i64, (q.y - 0.5).round() as i64)
        };
        let mut keep = redraw(&s.keep, &warp);
        let mut edit = redraw(&s.edit, &warp);
        if thicken {
            keep = thicken_2px(&keep);
            edit = thicken_2px(&edit);
        }
        let keep = keep.and_not(&edit).unwrap_or(keep);
        StrokeSet { keep, edit }
    }
}

fn symmetric(rng: &mut ChaCha8Rng, r: f32) -> f32 {
    if r > 0.0 {
        rng.random_range(-r..=r)
    } else {
        0.0
    }
}

/// A smooth random displacement field: vectors on a `(cells + 1)^2` grid of control points
/// spanning the image, bilinearly interpolated.
struct Field {
    cells: usize,
    grid: Vec<Vec2>,
    cell_size: Vec2,
}

impl Field {
    fn random(rng: &mut ChaCha8Rng, cells: u32, amplitude: f32, w: u32, h: u32) -> Field {
        let cells = cells.clamp(1, 256) as usize;
        let grid = (0..(cells + 1) * (cells + 1))
            .map(|_| Vec2::new(symmetric(rng, amplitude), symmetric(rng, amplitude)))
            .collect();
        Field {
            cells,
            grid,
            cell_size: Vec2::new(w.max(1) as f32, h.max(1) as f32) / cells as f32,
        }
    }

    fn at(&self, p: Vec2) -> Vec2 {
        let g = (p / self.cell_size).clamp(Vec2::ZERO, Vec2::splat(self.cells as f32));
        let (i, j) = (
            (g.x as usize).min(self.cells - 1),
            (g.y as usize).min(self.cells - 1),
        );
        let (fx, fy) = (g.x - i as f32, g.y - j as f32);
        let n = self.cells + 1;
        let v = |a: usize, b: usize| self.grid[b * n + a];
        let top = v(i, j).lerp(v(i + 1, j), fx);
        let bottom = v(i, j + 1).lerp(v(i + 1, j + 1), fx);
        top.lerp(bottom, fy)
    }
}

/// Redraws a bitmap under a pixel warp, joining 8-adjacent stroke pixels with lines.
fn redraw(src: &Bitmap, warp: &impl Fn(i64, i64) -> (i64, i64)) -> Bitmap {
    let (w, h) = (i64::from(src.width()), i64::from(src.height()));
    let mut out = Bitmap::new(src.width(), src.height());
    for y in 0..h {
        for x in 0..w {
            if !src.get(x, y) {
                continue;
            }
            let a = warp(x, y);
            out.set(a.0, a.1, true);
            // Each adjacency once: the four forward neighbours.
            for (dx, dy) in [(1, 0), (1, 1), (0, 1), (-1, 1)] {
                if src.get(x + dx, y + dy) {
                    line(&mut out, a, warp(x + dx, y + dy));
                }
            }
        }
    }
    out
}

/// Two-pixel-wide strokes: each pixel also inks its right and lower neighbours (a 3x3
/// dilation would triple the width, far past what pens vary by).
fn thicken_2px(b: &Bitmap) -> Bitmap {
    let mut out = b.clone();
    for y in 0..i64::from(b.height()) {
        for x in 0..i64::from(b.width()) {
            if b.get(x, y) {
                out.set(x + 1, y, true);
                out.set(x, y + 1, true);
            }
        }
    }
    out
}

/// Bresenham line, both ends included, clipped by `Bitmap::set`.
fn line(out: &mut Bitmap, (mut x0, mut y0): (i64, i64), (x1, y1): (i64, i64)) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    // A warp moves adjacent pixels at most a few pixels apart; the bound guards the loop.
    for _ in 0..=(dx - dy) {
        out.set(x0, y0, true);
        if x0 == x1 && y0 == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x0 += sx;
        }
        if e2 <= dx {
            err += dx;
            y0 += sy;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{edge_map, shapes, split_strokes, Camera, CpuRenderer, Renderer, View};

    fn chair_strokes() -> StrokeSet {
        let (v, f) = shapes::chair();
        let b = CpuRenderer
            .render(&v, &f, &Camera::view(View::TopFrontRight), 128)
            .unwrap();
        let edited: Vec<bool> = (0..f.len()).map(|i| i >= f.len() - 12).collect();
        split_strokes(&edge_map(&b), &b, &edited)
    }

    #[test]
    fn identity_is_exact() {
        let s = chair_strokes();
        assert_eq!(Augmentation::none().apply(&s, 7), s);
    }

    #[test]
    fn seeded_and_varied() {
        let s = chair_strokes();
        let a = Augmentation::default();
        assert_eq!(a.apply(&s, 42), a.apply(&s, 42));
        assert_ne!(a.apply(&s, 42), a.apply(&s, 43));
    }

    #[test]
    fn keeps_strokes_connected_aligned_and_disjoint() {
        let s = chair_strokes();
        let a = Augmentation::default();
        for seed in 0..20 {
            let t = a.apply(&s, seed);
            assert_eq!(t.keep.and(&t.edit).unwrap().count(), 0);
            // Roughly the same amount of ink (no broken or exploded strokes).
            let (before, after) = (s.all().count() as f64, t.all().count() as f64);
            assert!(
                after > 0.7 * before && after < 3.5 * before,
                "seed {seed}: {before} -> {after}"
            );
            assert!(t.edit.count() > 0 && t.keep.count() > 0);
            // The warp is small: the edit strokes stay near where they were.
            assert!(t.edit.fraction_near(&s.edit, 16).unwrap() > 0.9);
        }
    }

    #[test]
    fn stretching_does_not_break_lines() {
        let mut keep = Bitmap::new(64, 64);
        for x in 10..54 {
            keep.set(x, 32, true);
        }
        let s = StrokeSet::keep_only(keep);
        let stretch = Augmentation {
            scale: (1.4, 1.4),
            ..Augmentation::none()
        };
        let t = stretch.apply(&s, 1);
        // 44 px become about 62, with no gaps: every column in the span is inked.
        let cols: Vec<i64> = (0..64)
            .filter(|&x| (0..64).any(|y| t.keep.get(x, y)))
            .collect();
        let (first, last) = (cols[0], cols[cols.len() - 1]);
        assert!(last - first >= 58, "{first}..{last}");
        assert_eq!(cols.len() as i64, last - first + 1);
    }
}

//! Sketch diff: which strokes the user erased and which they added.
//!
//! A hand redrawing near an existing line never lands on the same pixels, and its strokes are
//! thicker or thinner than the rendered ones. So an old stroke pixel counts as kept while any
//! new stroke lies within `tolerance_px` (Chebyshev distance) of it, and a new stroke pixel
//! counts as added only when no old stroke lies that close. Fragments smaller than
//! `min_stroke_px` pixels (8-connected) that survive are the frayed ends of a redrawn line,
//! not an edit, and are dropped from both results.

use crate::{Bitmap, StrokeSet};

/// Options of [`diff_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiffOptions {
    /// How far (pixels, Chebyshev) a redrawn stroke may sit from the original and still count
    /// as the same stroke.
    pub tolerance_px: u32,
    /// Connected fragments of erased or added pixels smaller than this are ignored.
    pub min_stroke_px: usize,
}

impl Default for DiffOptions {
    /// 2 px tolerance at the model's 128 px resolution, fragments under 4 px ignored.
    fn default() -> Self {
        DiffOptions {
            tolerance_px: 2,
            min_stroke_px: 4,
        }
    }
}

/// The difference between an old sketch and the user's edited one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SketchDiff {
    /// Old strokes that the new sketch no longer has.
    pub erased: Bitmap,
    /// New strokes that the old sketch did not have.
    pub added: Bitmap,
    /// Old strokes still present (old strokes that are not erased).
    pub kept: Bitmap,
}

impl SketchDiff {
    /// True when the user neither erased nor added anything.
    pub fn is_empty(&self) -> bool {
        self.erased.is_empty() && self.added.is_empty()
    }

    /// The deletion network's input: remaining strokes black, erased strokes red.
    pub fn deletion_strokes(&self) -> StrokeSet {
        StrokeSet {
            keep: self.kept.clone(),
            edit: self.erased.clone(),
        }
    }

    /// The addition network's input: the old strokes that remain black, the added red.
    pub fn addition_strokes(&self) -> StrokeSet {
        StrokeSet {
            keep: self.kept.clone(),
            edit: self.added.clone(),
        }
    }
}

/// Diffs two same-sized sketches with the given tolerance (other options default).
/// Bitmaps of different sizes are treated as "everything erased, everything added".
pub fn diff(old: &Bitmap, new: &Bitmap, tolerance_px: u32) -> SketchDiff {
    diff_with(
        old,
        new,
        &DiffOptions {
            tolerance_px,
            ..DiffOptions::default()
        },
    )
}

/// Diffs two same-sized sketches.
pub fn diff_with(old: &Bitmap, new: &Bitmap, options: &DiffOptions) -> SketchDiff {
    let (Ok(erased), Ok(added)) = (
        old.and_not(&new.dilate(options.tolerance_px)),
        new.and_not(&old.dilate(options.tolerance_px)),
    ) else {
        return SketchDiff {
            erased: old.clone(),
            added: new.clone(),
            kept: Bitmap::new(old.width(), old.height()),
        };
    };
    let erased = drop_small_components(&erased, options.min_stroke_px);
    let added = drop_small_components(&added, options.min_stroke_px);
    let kept = old.and_not(&erased).unwrap_or_else(|_| old.clone());
    SketchDiff {
        erased,
        added,
        kept,
    }
}

/// Removes 8-connected components with fewer than `min` pixels.
fn drop_small_components(b: &Bitmap, min: usize) -> Bitmap {
    if min <= 1 {
        return b.clone();
    }
    let (w, h) = (b.width() as usize, b.height() as usize);
    let src = b.pixels();
    let mut seen = vec![false; w * h];
    let mut out = b.clone();
    let mut stack = Vec::new();
    let mut component = Vec::new();
    for start in 0..w * h {
        if !src[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        component.clear();
        while let Some(i) = stack.pop() {
            component.push(i);
            let (x, y) = (i % w, i / w);
            for ny in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                    let j = ny * w + nx;
                    if src[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        if component.len() < min {
            for &i in &component {
                out.pixels_mut()[i] = false;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{edge_map, shapes, Camera, CpuRenderer, Renderer, View};

    fn sketch(v: &[glam::Vec3], f: &[[u32; 3]]) -> Bitmap {
        let b = CpuRenderer
            .render(v, f, &Camera::view(View::TopFrontLeft), 128)
            .unwrap();
        edge_map(&b)
    }

    /// A chair without its backrest (the last 12 faces).
    fn chair_parts() -> (shapes::Shape, shapes::Shape) {
        let full = shapes::chair();
        let mut without = full.clone();
        without.1.truncate(full.1.len() - 12);
        (full, without)
    }

    #[test]
    fn identical_and_redrawn_sketches_have_no_diff() {
        let (full, _) = chair_parts();
        let s = sketch(&full.0, &full.1);
        assert!(diff(&s, &s, 2).is_empty());
        // A hand redraw: shifted by one pixel and drawn thicker.
        let mut redrawn = Bitmap::new(128, 128);
        for y in 0..128 {
            for x in 0..128 {
                if s.get(x, y) {
                    redrawn.set(x + 1, y, true);
                }
            }
        }
        let d = diff(&s, &redrawn.dilate(1), 2);
        assert!(
            d.is_empty(),
            "{} erased, {} added",
            d.erased.count(),
            d.added.count()
        );
        assert_eq!(d.kept, s);
    }

    #[test]
    fn erasing_a_part() {
        let (full, without) = chair_parts();
        let (old, new) = (sketch(&full.0, &full.1), sketch(&without.0, &without.1));
        let d = diff(&old, &new, 2);
        assert!(
            d.added.count() * 10 < d.erased.count().max(1),
            "added {}",
            d.added.count()
        );
        // The erased strokes are the backrest's: they lie on backrest pixels (within 1 px).
        let b = CpuRenderer
            .render(&full.0, &full.1, &Camera::view(View::TopFrontLeft), 128)
            .unwrap();
        let backrest: Vec<bool> = (0..full.1.len()).map(|i| i >= full.1.len() - 12).collect();
        let mask = crate::visibility_mask(&b, &backrest).dilate(1);
        assert!(d.erased.count() > 40);
        assert!(d.erased.fraction_near(&mask, 0).unwrap() > 0.95);
        assert_eq!(d.deletion_strokes().edit, d.erased);
    }

    #[test]
    fn adding_a_part() {
        let (full, without) = chair_parts();
        let (old, new) = (sketch(&without.0, &without.1), sketch(&full.0, &full.1));
        let d = diff(&old, &new, 2);
        assert!(d.added.count() > 40);
        assert!(d.erased.count() * 10 < d.added.count());
        assert_eq!(d.addition_strokes().edit, d.added);
    }

    #[test]
    fn erase_and_add_at_once() {
        // Old: a horizontal and a vertical line. New: the horizontal one redrawn a pixel off,
        // the vertical erased, a diagonal added.
        let mut old = Bitmap::new(64, 64);
        let mut new = Bitmap::new(64, 64);
        for i in 5..60 {
            old.set(i, 10, true);
            old.set(40, i, true);
            new.set(i, 11, true);
            new.set(i - 3, i, true);
        }
        let d = diff(&old, &new, 2);
        // The vertical line is gone except within the tolerance of a new stroke (the redrawn
        // horizontal one and the diagonal crossing it); the diagonal is added except near old strokes.
        assert!(
            (38..=46).contains(&d.erased.count()),
            "{}",
            d.erased.count()
        );
        assert!(!d.erased.get(40, 11) && d.erased.get(40, 30));
        assert!(d.added.get(30, 33) && !d.added.get(20, 10));
        assert!((38..=46).contains(&d.added.count()), "{}", d.added.count());
        assert!(d.kept.get(20, 10));
    }

    #[test]
    fn small_fragments_are_ignored_and_sizes_checked() {
        let old = Bitmap::new(32, 32);
        let mut new = Bitmap::new(32, 32);
        new.set(3, 3, true);
        new.set(4, 4, true);
        assert!(diff(&old, &new, 1).is_empty());
        let d = diff(&old, &Bitmap::new(16, 16), 1);
        assert_eq!(d.erased.width(), 32);
    }
}

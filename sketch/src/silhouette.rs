//! Silhouettes: the region a line drawing encloses, and how well two regions overlap.
//!
//! A sketch is strokes only, but most of its 3D information is in the area its outline
//! encloses: a candidate mesh whose rendered coverage fills that area has the right extent,
//! even where its interior edges differ. Reranking compares the two ([`silhouette_iou`]).

use std::collections::VecDeque;

use crate::{Bitmap, SketchError};

/// Stroke gaps up to about twice this many pixels are bridged before filling, so an outline
/// broken by edge extraction still encloses its interior.
pub const SILHOUETTE_CLOSE_PX: u32 = 2;

/// The region `strokes` enclose: every pixel not reachable from the image border without
/// crossing a stroke (4-connected), after closing gaps of about `2 * close_px` pixels. An
/// outline that stays open after closing encloses nothing but its own strokes.
pub fn fill_silhouette(strokes: &Bitmap, close_px: u32) -> Bitmap {
    let (w, h) = (strokes.width() as usize, strokes.height() as usize);
    if w == 0 || h == 0 {
        return strokes.clone();
    }
    let walls = strokes.dilate(close_px);
    let walls = walls.pixels();
    let mut outside = vec![false; w * h];
    let mut queue = VecDeque::new();
    let visit = |i: usize, outside: &mut [bool], queue: &mut VecDeque<usize>| {
        if !walls[i] && !outside[i] {
            outside[i] = true;
            queue.push_back(i);
        }
    };
    for x in 0..w {
        visit(x, &mut outside, &mut queue);
        visit((h - 1) * w + x, &mut outside, &mut queue);
    }
    for y in 0..h {
        visit(y * w, &mut outside, &mut queue);
        visit(y * w + w - 1, &mut outside, &mut queue);
    }
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % w, i / w);
        if x > 0 {
            visit(i - 1, &mut outside, &mut queue);
        }
        if x + 1 < w {
            visit(i + 1, &mut outside, &mut queue);
        }
        if y > 0 {
            visit(i - w, &mut outside, &mut queue);
        }
        if y + 1 < h {
            visit(i + w, &mut outside, &mut queue);
        }
    }
    // The walls grew by `close_px` outwards; growing the outside back by as much returns the
    // region to the strokes' own extent.
    let mut grown = Bitmap::new(strokes.width(), strokes.height());
    grown.pixels_mut().copy_from_slice(&outside);
    let grown = grown.dilate(close_px);
    let mut inside = Bitmap::new(strokes.width(), strokes.height());
    for ((p, &o), &s) in inside
        .pixels_mut()
        .iter_mut()
        .zip(grown.pixels())
        .zip(strokes.pixels())
    {
        *p = !o || s;
    }
    inside
}

/// Intersection over union of two regions of the same size; two empty regions overlap
/// perfectly (1.0).
pub fn silhouette_iou(a: &Bitmap, b: &Bitmap) -> Result<f64, SketchError> {
    let inter = a.and(b)?.count();
    let union = a.or(b)?.count();
    Ok(if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_outline(size: u32, lo: i64, hi: i64, gap: Option<(i64, i64)>) -> Bitmap {
        let mut b = Bitmap::new(size, size);
        for t in lo..=hi {
            for (x, y) in [(t, lo), (t, hi), (lo, t), (hi, t)] {
                if gap.is_some_and(|(g0, g1)| y == lo && (g0..=g1).contains(&x)) {
                    continue;
                }
                b.set(x, y, true);
            }
        }
        b
    }

    #[test]
    fn a_closed_outline_encloses_its_interior() {
        let s = fill_silhouette(&square_outline(64, 10, 40, None), SILHOUETTE_CLOSE_PX);
        // The 31 x 31 square, outline included, and nothing else.
        assert_eq!(s.count(), 31 * 31);
        assert!(s.get(25, 25) && s.get(10, 10) && !s.get(9, 25) && !s.get(41, 25));
    }

    #[test]
    fn small_gaps_are_bridged_and_large_ones_are_not() {
        let small = fill_silhouette(&square_outline(64, 10, 40, Some((20, 22))), 2);
        assert!(small.get(25, 25), "a 3 px gap is closed");
        let large = fill_silhouette(&square_outline(64, 10, 40, Some((15, 35))), 2);
        assert!(!large.get(25, 25), "a 21 px gap leaves the outline open");
        // An open outline still counts its own strokes.
        assert!(large.get(10, 25));
    }

    #[test]
    fn iou_of_hand_made_regions() {
        let a = fill_silhouette(&square_outline(64, 10, 29, None), 0);
        let b = fill_silhouette(&square_outline(64, 20, 39, None), 0);
        // 20 x 20 squares overlapping in 10 x 10: 100 / (400 + 400 - 100).
        let iou = silhouette_iou(&a, &b).unwrap();
        assert!((iou - 100.0 / 700.0).abs() < 1e-12, "{iou}");
        assert_eq!(silhouette_iou(&a, &a).unwrap(), 1.0);
        let empty = Bitmap::new(64, 64);
        assert_eq!(silhouette_iou(&empty, &empty).unwrap(), 1.0);
        assert_eq!(silhouette_iou(&a, &empty).unwrap(), 0.0);
        assert!(silhouette_iou(&a, &Bitmap::new(8, 8)).is_err());
    }
}

//! Binary images: one `bool` per pixel, row-major.

use crate::SketchError;

/// A binary image (`true` = stroke or mask pixel), row-major, `(0, 0)` at the top left.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct Bitmap {
    width: u32,
    height: u32,
    pixels: Vec<bool>,
}

impl Bitmap {
    /// An all-`false` bitmap.
    pub fn new(width: u32, height: u32) -> Bitmap {
        Bitmap {
            width,
            height,
            pixels: vec![false; width as usize * height as usize],
        }
    }

    /// A bitmap from row-major pixels; their count must be `width * height`.
    pub fn from_pixels(width: u32, height: u32, pixels: Vec<bool>) -> Result<Bitmap, SketchError> {
        let expected = width as usize * height as usize;
        if pixels.len() != expected {
            return Err(SketchError::SizeMismatch {
                what: "bitmap pixels",
                expected,
                actual: pixels.len(),
            });
        }
        Ok(Bitmap {
            width,
            height,
            pixels,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The row-major pixels.
    pub fn pixels(&self) -> &[bool] {
        &self.pixels
    }

    /// The row-major pixels, mutable.
    pub fn pixels_mut(&mut self) -> &mut [bool] {
        &mut self.pixels
    }

    /// The pixel at `(x, y)`; `false` outside the image.
    pub fn get(&self, x: i64, y: i64) -> bool {
        self.index(x, y).is_some_and(|i| self.pixels[i])
    }

    /// Sets the pixel at `(x, y)`; does nothing outside the image.
    pub fn set(&mut self, x: i64, y: i64, value: bool) {
        if let Some(i) = self.index(x, y) {
            self.pixels[i] = value;
        }
    }

    /// Sets the outline of the rectangle from `(x0, y0)` to `(x1, y1)`, corners included; the
    /// parts outside the image are left out.
    pub fn outline_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64) {
        let (x0, x1) = (x0.min(x1), x0.max(x1));
        let (y0, y1) = (y0.min(y1), y0.max(y1));
        for x in x0..=x1 {
            self.set(x, y0, true);
            self.set(x, y1, true);
        }
        for y in y0..=y1 {
            self.set(x0, y, true);
            self.set(x1, y, true);
        }
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        let inside = x >= 0 && y >= 0 && x < i64::from(self.width) && y < i64::from(self.height);
        // Both coordinates are non-negative and below u32 bounds here.
        inside.then(|| y as usize * self.width as usize + x as usize)
    }

    /// Number of `true` pixels.
    pub fn count(&self) -> usize {
        self.pixels.iter().filter(|&&p| p).count()
    }

    /// True when no pixel is set.
    pub fn is_empty(&self) -> bool {
        !self.pixels.contains(&true)
    }

    /// Dilation by a `(2 px + 1)`-wide square: every pixel within Chebyshev distance `px` of a
    /// set pixel becomes set (what `cv2.dilate` does with a square kernel).
    pub fn dilate(&self, px: u32) -> Bitmap {
        if px == 0 {
            return self.clone();
        }
        let (w, h) = (self.width as usize, self.height as usize);
        let r = px as usize;
        // Separable: a running count along rows, then along columns, so cost is independent
        // of the radius.
        let mut rows = vec![false; w * h];
        for y in 0..h {
            let src = &self.pixels[y * w..(y + 1) * w];
            let dst = &mut rows[y * w..(y + 1) * w];
            dilate_line(src, dst, r);
        }
        let mut out = vec![false; w * h];
        let mut col = vec![false; h];
        let mut col_out = vec![false; h];
        for x in 0..w {
            for y in 0..h {
                col[y] = rows[y * w + x];
            }
            dilate_line(&col, &mut col_out, r);
            for y in 0..h {
                out[y * w + x] = col_out[y];
            }
        }
        Bitmap {
            width: self.width,
            height: self.height,
            pixels: out,
        }
    }

    /// Pixel-wise `self AND other`; sizes must match.
    pub fn and(&self, other: &Bitmap) -> Result<Bitmap, SketchError> {
        self.zip(other, |a, b| a && b)
    }

    /// Pixel-wise `self AND NOT other`; sizes must match.
    pub fn and_not(&self, other: &Bitmap) -> Result<Bitmap, SketchError> {
        self.zip(other, |a, b| a && !b)
    }

    /// Pixel-wise `self OR other`; sizes must match.
    pub fn or(&self, other: &Bitmap) -> Result<Bitmap, SketchError> {
        self.zip(other, |a, b| a || b)
    }

    fn zip(&self, other: &Bitmap, f: impl Fn(bool, bool) -> bool) -> Result<Bitmap, SketchError> {
        if (self.width, self.height) != (other.width, other.height) {
            return Err(SketchError::SizeMismatch {
                what: "bitmap pixels",
                expected: self.pixels.len(),
                actual: other.pixels.len(),
            });
        }
        Ok(Bitmap {
            width: self.width,
            height: self.height,
            pixels: self
                .pixels
                .iter()
                .zip(&other.pixels)
                .map(|(&a, &b)| f(a, b))
                .collect(),
        })
    }

    /// Packs the pixels into bytes, row-major, most significant bit first, the last byte
    /// zero-padded (`numpy.unpackbits(..., bitorder="big")` reads it back).
    pub fn pack_bits(&self) -> Vec<u8> {
        self.pixels
            .chunks(8)
            .map(|chunk| {
                chunk
                    .iter()
                    .enumerate()
                    .fold(0u8, |acc, (i, &p)| acc | (u8::from(p) << (7 - i)))
            })
            .collect()
    }

    /// The inverse of [`Bitmap::pack_bits`]; `bytes` must hold exactly `ceil(w * h / 8)` bytes.
    pub fn from_packed(width: u32, height: u32, bytes: &[u8]) -> Result<Bitmap, SketchError> {
        let n = width as usize * height as usize;
        let expected = n.div_ceil(8);
        if bytes.len() != expected {
            return Err(SketchError::SizeMismatch {
                what: "packed bitmap bytes",
                expected,
                actual: bytes.len(),
            });
        }
        let pixels = (0..n)
            .map(|i| bytes[i / 8] & (0x80 >> (i % 8)) != 0)
            .collect();
        Ok(Bitmap {
            width,
            height,
            pixels,
        })
    }

    /// The fraction of this bitmap's set pixels that lie within Chebyshev distance
    /// `tolerance_px` of a set pixel of `other` (1.0 when this bitmap is empty).
    pub fn fraction_near(&self, other: &Bitmap, tolerance_px: u32) -> Result<f64, SketchError> {
        let total = self.count();
        if total == 0 {
            return Ok(1.0);
        }
        let near = self.and(&other.dilate(tolerance_px))?.count();
        Ok(near as f64 / total as f64)
    }
}

/// 1-D dilation of `src` by radius `r` into `dst` (same length), via a sliding window count.
fn dilate_line(src: &[bool], dst: &mut [bool], r: usize) {
    let n = src.len();
    let mut count = 0usize;
    // Window for position i is [i - r, i + r]; prime it with [0, r - 1].
    for &p in src.iter().take(r.min(n)) {
        count += usize::from(p);
    }
    for i in 0..n {
        if let Some(&p) = src.get(i + r) {
            count += usize::from(p);
        }
        if i > r {
            count -= usize::from(src[i - r - 1]);
        }
        dst[i] = count > 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rectangle_outline_sets_its_border_and_clips() {
        let mut b = Bitmap::new(6, 5);
        b.outline_rect(4, 3, 1, 1);
        // The border of a 4 x 3 rectangle: 2 * 4 + 2 * 1 pixels.
        assert_eq!(b.count(), 10);
        assert!(b.get(1, 1) && b.get(4, 3) && b.get(1, 3) && b.get(4, 1));
        assert!(!b.get(2, 2) && !b.get(0, 0));
        let mut c = Bitmap::new(4, 4);
        c.outline_rect(-2, 1, 10, 2);
        assert_eq!(c.count(), 8);
    }

    #[test]
    fn pack_round_trip_msb_first() {
        let mut b = Bitmap::new(5, 3);
        b.set(0, 0, true);
        b.set(4, 2, true);
        b.set(2, 1, true);
        let packed = b.pack_bits();
        assert_eq!(packed.len(), 2);
        assert_eq!(packed[0], 0b1000_0001); // pixel 0 and pixel 7 = (2, 1)
        assert_eq!(packed[1], 0b0000_0010); // pixel 14 = (4, 2)
        assert_eq!(Bitmap::from_packed(5, 3, &packed).unwrap(), b);
        assert!(Bitmap::from_packed(5, 3, &packed[..1]).is_err());
    }

    #[test]
    fn dilate_square() {
        let mut b = Bitmap::new(7, 7);
        b.set(3, 3, true);
        let d = b.dilate(1);
        assert_eq!(d.count(), 9);
        assert!(d.get(2, 2) && d.get(4, 4) && !d.get(1, 3));
        assert_eq!(b.dilate(2).count(), 25);
        assert_eq!(b.dilate(10).count(), 49);
        let mut corner = Bitmap::new(4, 4);
        corner.set(0, 0, true);
        assert_eq!(corner.dilate(1).count(), 4);
    }

    #[test]
    fn get_outside_is_false_and_set_outside_ignored() {
        let mut b = Bitmap::new(2, 2);
        b.set(-1, 0, true);
        b.set(2, 0, true);
        assert!(b.is_empty());
        assert!(!b.get(-1, -1));
    }

    #[test]
    fn boolean_ops_check_sizes() {
        let a = Bitmap::new(2, 2);
        assert!(a.and(&Bitmap::new(3, 2)).is_err());
        let mut x = Bitmap::new(2, 2);
        x.set(0, 0, true);
        x.set(1, 1, true);
        let mut y = Bitmap::new(2, 2);
        y.set(0, 0, true);
        assert_eq!(x.and_not(&y).unwrap().count(), 1);
        assert_eq!(x.and(&y).unwrap().count(), 1);
        assert_eq!(x.or(&y).unwrap().count(), 2);
        assert_eq!(x.fraction_near(&y, 0).unwrap(), 0.5);
        assert_eq!(x.fraction_near(&y, 1).unwrap(), 1.0);
    }
}

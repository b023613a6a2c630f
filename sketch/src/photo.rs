//! Image conditioning (paper, appendix): a photo or render becomes a sketch through Canny.

use image::imageops::FilterType;
use image::DynamicImage;
use imageproc::edges::canny;

use crate::edges::thin;
use crate::Bitmap;

/// The Canny edge sketch of a photo at `size x size` (aspect kept, centred).
///
/// The image is fitted into the square in grey, then `imageproc`'s Canny (Gaussian sigma
/// 1.4) runs with thresholds taken from the image itself: the high one at the 90th
/// percentile of its Sobel gradient magnitudes (photos differ a lot in contrast), never below
/// a floor that keeps flat images blank, the low one at 40% of it. Canny runs on the fitted
/// image only, so the letterbox border makes no stroke.
pub fn photo_to_sketch(img: &DynamicImage, size: u32) -> Bitmap {
    let size = size.clamp(1, crate::MAX_SIZE);
    let (w, h) = (img.width(), img.height());
    if w == 0 || h == 0 {
        return Bitmap::new(size, size);
    }
    let scale = f64::from(size) / f64::from(w.max(h));
    let fw = ((f64::from(w) * scale).round() as u32).clamp(1, size);
    let fh = ((f64::from(h) * scale).round() as u32).clamp(1, size);
    let grey = image::imageops::resize(&img.to_luma8(), fw, fh, FilterType::Triangle);
    let blurred = imageproc::filter::gaussian_blur_f32(&grey, 1.4);
    let mut mags: Vec<u16> = imageproc::gradients::sobel_gradients(&blurred)
        .pixels()
        .map(|p| p.0[0])
        .collect();
    mags.sort_unstable();
    let p90 = mags.get(mags.len() * 9 / 10).copied().unwrap_or(0);
    let high = f32::from(p90).max(60.0);
    let low = 0.4 * high;
    let edges = canny(&grey, low, high);
    let (ox, oy) = (i64::from((size - fw) / 2), i64::from((size - fh) / 2));
    let mut out = Bitmap::new(size, size);
    for (x, y, p) in edges.enumerate_pixels() {
        if p.0[0] > 0 {
            out.set(ox + i64::from(x), oy + i64::from(y), true);
        }
    }
    let n = size as usize;
    thin(out.pixels_mut(), n);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Rgb, RgbImage};

    #[test]
    fn a_photo_of_a_box_gives_its_outline() {
        // A 300x200 "photo": a dark grey rectangle on a light, slightly noisy background.
        let img = RgbImage::from_fn(300, 200, |x, y| {
            let noise = ((x * 7 + y * 13) % 5) as u8;
            if (100..200).contains(&x) && (50..150).contains(&y) {
                Rgb([60 + noise, 60, 70])
            } else {
                Rgb([220 - noise, 215, 210])
            }
        });
        let s = photo_to_sketch(&img.into(), 128);
        // The rectangle maps to about x 43..85, y 53..96 (scale 128/300, centred vertically).
        let count = s.count();
        assert!((120..=220).contains(&count), "{count}");
        assert!((40..=46).any(|x| s.get(x, 75)));
        assert!((82..=88).any(|x| s.get(x, 75)));
        // Nothing on the letterbox border or the flat background.
        for x in 0..128 {
            assert!(!s.get(x, 10) && !s.get(x, 120));
        }
    }

    #[test]
    fn flat_image_is_blank() {
        let img = RgbImage::from_pixel(64, 64, Rgb([128, 128, 128]));
        assert!(photo_to_sketch(&img.into(), 128).is_empty());
    }
}

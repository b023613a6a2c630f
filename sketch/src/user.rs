//! Reading user sketches: any PNG to a [`StrokeSet`] at the model's square resolution.
//!
//! Steps: the header is checked before a single pixel is decoded (signature, declared size
//! against [`ImageLimits`], so decompression bombs cost nothing); the pixels are decoded with
//! the `image` crate's own allocation limits as a second guard; alpha is composited over
//! white; each pixel gets an ink amount (`1 - min(r, g, b)`: how far from white) and a
//! redness (`r - max(g, b)`); the canvas is scaled to fit the square with its aspect ratio
//! kept and centred (the canvas, not the strokes' bounding box, so a sketch stays aligned
//! with its camera view); every output pixel takes the strongest ink of the source pixels
//! it covers (thin strokes survive downscaling) and the colour that carries most of that
//! ink; strokes are thinned to one pixel like rendered ones.

use std::io::Cursor;

use image::{DynamicImage, ImageReader};

use crate::buffers::check_size;
use crate::edges::thin;
use crate::{Bitmap, SketchError, StrokeSet};

/// The eight bytes every PNG file starts with.
const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
/// Ink at or above which a pixel is a stroke (0.4: the peak of an antialiased one-pixel line
/// drawn between two pixel centres still counts).
const STROKE_INK: f32 = 0.4;
/// Redness, as a share of the ink, at or above which ink is red: pure and antialiased red
/// (pink) are well above it, black and grey are at zero, dark red and orange-red above.
const RED_SHARE: f32 = 0.35;

/// Limits on user images, enforced from the PNG header before decoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageLimits {
    /// Largest accepted encoded file, in bytes.
    pub max_file_bytes: usize,
    /// Largest accepted width or height.
    pub max_side: u32,
    /// Largest accepted `width * height`.
    pub max_pixels: u64,
}

impl Default for ImageLimits {
    /// 32 MiB files, 16384 px sides, 25 Mpx (a 6000x4000 photo; 100 MB as RGBA8).
    fn default() -> Self {
        ImageLimits {
            max_file_bytes: 32 << 20,
            max_side: 16384,
            max_pixels: 25_000_000,
        }
    }
}

/// Reads the width and height from a PNG's IHDR chunk and checks them against `limits`,
/// without decoding anything else.
pub fn png_dimensions(bytes: &[u8], limits: &ImageLimits) -> Result<(u32, u32), SketchError> {
    if bytes.is_empty() {
        return Err(SketchError::EmptyData);
    }
    if bytes.len() < 24 || bytes[..8] != PNG_SIGNATURE || &bytes[12..16] != b"IHDR" {
        return Err(SketchError::NotPng);
    }
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    check_dimensions(be(16), be(20), bytes.len(), limits)?;
    Ok((be(16), be(20)))
}

fn check_dimensions(
    width: u32,
    height: u32,
    file_bytes: usize,
    limits: &ImageLimits,
) -> Result<(), SketchError> {
    if width == 0 || height == 0 {
        return Err(SketchError::EmptyImage { width, height });
    }
    let too_large = |limit: String| SketchError::ImageTooLarge {
        width,
        height,
        bytes: file_bytes,
        limit,
    };
    if file_bytes > limits.max_file_bytes {
        return Err(too_large(format!(
            "{} bytes per file",
            limits.max_file_bytes
        )));
    }
    if width > limits.max_side || height > limits.max_side {
        return Err(too_large(format!("{} px per side", limits.max_side)));
    }
    if u64::from(width) * u64::from(height) > limits.max_pixels {
        return Err(too_large(format!("{} pixels", limits.max_pixels)));
    }
    Ok(())
}

/// Decodes `bytes` (of `format`, or guessed from its signature when `None`) after checking the
/// header's size against `limits`, with the `image` crate's allocation limits as a second
/// guard.
fn decode_limited(
    bytes: &[u8],
    format: Option<image::ImageFormat>,
    limits: &ImageLimits,
) -> Result<DynamicImage, SketchError> {
    if bytes.is_empty() {
        return Err(SketchError::EmptyData);
    }
    let reader = |bytes| -> Result<ImageReader<Cursor<&[u8]>>, SketchError> {
        match format {
            Some(f) => Ok(ImageReader::with_format(Cursor::new(bytes), f)),
            None => ImageReader::new(Cursor::new(bytes))
                .with_guessed_format()
                .map_err(|e| SketchError::Decode(image::ImageError::IoError(e))),
        }
    };
    let (width, height) = reader(bytes)?
        .into_dimensions()
        .map_err(SketchError::Decode)?;
    check_dimensions(width, height, bytes.len(), limits)?;
    let mut reader = reader(bytes)?;
    let mut decode_limits = image::Limits::default();
    decode_limits.max_image_width = Some(width);
    decode_limits.max_image_height = Some(height);
    // RGBA at 16 bits per channel is the widest decoded form, plus the 8-bit copy.
    decode_limits.max_alloc = Some(u64::from(width) * u64::from(height) * 12 + (1 << 20));
    reader.limits(decode_limits);
    reader.decode().map_err(SketchError::Decode)
}

/// Decodes an image of any format the sketch crate reads (PNG, JPEG), its header checked
/// against `limits` before any pixel is decoded: the input of image conditioning
/// ([`crate::photo_to_sketch`]).
pub fn decode_image(bytes: &[u8], limits: &ImageLimits) -> Result<DynamicImage, SketchError> {
    decode_limited(bytes, None, limits)
}

impl StrokeSet {
    /// Reads a user sketch PNG (any colour type, bit depth, alpha, size, antialiasing) into a
    /// `size x size` stroke set: black (and any non-red ink) to `keep`, red to `edit`.
    pub fn from_png(
        bytes: &[u8],
        size: u32,
        limits: &ImageLimits,
    ) -> Result<StrokeSet, SketchError> {
        check_size(size)?;
        png_dimensions(bytes, limits)?;
        let img = decode_limited(bytes, Some(image::ImageFormat::Png), limits)?;
        Ok(StrokeSet::from_image(&img, size))
    }

    /// Normalises an already decoded sketch image (see [`StrokeSet::from_png`]).
    pub fn from_image(img: &DynamicImage, size: u32) -> StrokeSet {
        let size = size.clamp(1, crate::MAX_SIZE);
        let rgba = img.to_rgba8();
        let (w, h) = rgba.dimensions();
        if w == 0 || h == 0 {
            return StrokeSet::keep_only(Bitmap::new(size, size));
        }
        let mut ink = Vec::with_capacity(w as usize * h as usize);
        let mut red = Vec::with_capacity(ink.capacity());
        let mut dark = 0usize;
        for p in rgba.pixels() {
            let [r, g, b, a] = p.0.map(|c| f32::from(c) / 255.0);
            // Over white.
            let (r, g, b) = (r * a + 1.0 - a, g * a + 1.0 - a, b * a + 1.0 - a);
            let k = 1.0 - r.min(g).min(b);
            dark += usize::from(k >= 0.5);
            ink.push(k);
            red.push(r - g.max(b) >= RED_SHARE * k && k > 0.0);
        }
        // Light strokes on a dark canvas: read the lightness as ink instead; colour is not
        // meaningful there, so everything is a kept stroke.
        if dark * 2 > ink.len() {
            for (k, r) in ink.iter_mut().zip(red.iter_mut()) {
                *k = 1.0 - *k;
                *r = false;
            }
        }
        resample(&ink, &red, w as usize, h as usize, size)
    }
}

/// Fits the `w x h` ink image into a `size` square (centred, aspect kept) by max-pooling ink.
fn resample(ink: &[f32], red: &[bool], w: usize, h: usize, size: u32) -> StrokeSet {
    let n = size as usize;
    let scale = w.max(h) as f64 / n as f64; // source pixels per output pixel
    let off_x = (n as f64 - w as f64 / scale) * 0.5;
    let off_y = (n as f64 - h as f64 / scale) * 0.5;
    // Source index range covered by output cell i along one axis (at least one pixel: the
    // nearest, when upscaling).
    let span = |i: usize, off: f64, len: usize| -> Option<(usize, usize)> {
        let a = (i as f64 - off) * scale;
        let b = (i as f64 + 1.0 - off) * scale;
        if b <= 0.0 || a >= len as f64 {
            return None;
        }
        let lo = a.max(0.0).floor() as usize;
        let hi = (b.ceil() as usize).min(len).max(lo + 1);
        Some((lo.min(len - 1), hi))
    };
    let cols: Vec<_> = (0..n).map(|x| span(x, off_x, w)).collect();
    let mut stroke = vec![false; n * n];
    let mut is_red = vec![false; n * n];
    for y in 0..n {
        let Some((y0, y1)) = span(y, off_y, h) else {
            continue;
        };
        for (x, col) in cols.iter().enumerate() {
            let Some((x0, x1)) = *col else { continue };
            let (mut peak, mut red_ink, mut black_ink) = (0.0f32, 0.0f32, 0.0f32);
            for sy in y0..y1 {
                for sx in x0..x1 {
                    let i = sy * w + sx;
                    let k = ink[i];
                    if k < STROKE_INK {
                        continue;
                    }
                    peak = peak.max(k);
                    if red[i] {
                        red_ink += k;
                    } else {
                        black_ink += k;
                    }
                }
            }
            if peak >= STROKE_INK {
                stroke[y * n + x] = true;
                is_red[y * n + x] = red_ink > black_ink;
            }
        }
    }
    thin(&mut stroke, n);
    let keep: Vec<bool> = stroke.iter().zip(&is_red).map(|(&s, &r)| s && !r).collect();
    let edit: Vec<bool> = stroke.iter().zip(&is_red).map(|(&s, &r)| s && r).collect();
    let make = |p| Bitmap::from_pixels(size, size, p).unwrap_or_else(|_| Bitmap::new(size, size));
    StrokeSet {
        keep: make(keep),
        edit: make(edit),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayAlphaImage, GrayImage, LumaA, Rgb, RgbImage, Rgba, RgbaImage};

    fn png(img: DynamicImage) -> Vec<u8> {
        let mut out = Vec::new();
        img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png)
            .unwrap();
        out
    }

    fn limits() -> ImageLimits {
        ImageLimits::default()
    }

    /// A `w x h` white canvas with a black horizontal line at 1/3 height and a red vertical
    /// line at 2/3 width, each `thick` pixels wide.
    fn canvas(w: u32, h: u32, thick: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let hy = h / 3;
            let vx = 2 * w / 3;
            if x >= vx && x < vx + thick {
                Rgb([255, 0, 0])
            } else if y >= hy && y < hy + thick {
                Rgb([0, 0, 0])
            } else {
                Rgb([255, 255, 255])
            }
        })
    }

    #[test]
    fn large_rgb_canvas_downscales_with_thin_strokes_and_colours() {
        let s = StrokeSet::from_png(&png(canvas(1024, 1024, 6).into()), 128, &limits()).unwrap();
        // Black line: about one pixel per column across the width (less the red crossing).
        assert!((110..=140).contains(&s.keep.count()), "{}", s.keep.count());
        assert!((110..=140).contains(&s.edit.count()), "{}", s.edit.count());
        // The red line is near x = 85, the black near y = 42.
        assert!((84..=86).any(|x| s.edit.get(x, 100)));
        assert!((41..=44).any(|y| s.keep.get(20, y)));
    }

    #[test]
    fn one_pixel_lines_survive_8x_downscaling() {
        let s = StrokeSet::from_png(&png(canvas(1024, 1024, 1).into()), 128, &limits()).unwrap();
        assert!(s.keep.count() >= 110 && s.edit.count() >= 110);
    }

    #[test]
    fn aspect_ratio_is_kept_and_canvas_centred() {
        // 400x100 canvas: scaled to 128x32, centred vertically at rows 48..80.
        let s = StrokeSet::from_png(&png(canvas(400, 100, 2).into()), 128, &limits()).unwrap();
        let all = s.all();
        for y in 0..128 {
            for x in 0..128 {
                if all.get(x, y) {
                    assert!((48..80).contains(&y), "stroke at row {y}");
                }
            }
        }
        assert!(s.keep.count() > 90);
    }

    #[test]
    fn small_grey_and_alpha_images_upscale() {
        // 32x32 grey with antialiased (mid-grey) strokes.
        let g = GrayImage::from_fn(32, 32, |x, y| {
            image::Luma([if x == 10 {
                0
            } else if x == 11 || y == 20 {
                110
            } else {
                255
            }])
        });
        let s = StrokeSet::from_png(&png(g.into()), 128, &limits()).unwrap();
        assert!(s.edit.is_empty());
        assert!(s.keep.count() >= 200);
        // Black strokes on a transparent background (alpha only).
        let t = GrayAlphaImage::from_fn(64, 64, |x, _| LumaA([0, if x == 5 { 255 } else { 0 }]));
        let s = StrokeSet::from_png(&png(t.into()), 128, &limits()).unwrap();
        assert!(s.keep.count() >= 120 && s.edit.is_empty());
        // A fully transparent image has no strokes.
        let empty = RgbaImage::from_pixel(50, 70, Rgba([0, 0, 0, 0]));
        let s = StrokeSet::from_png(&png(empty.into()), 128, &limits()).unwrap();
        assert!(s.all().is_empty());
    }

    #[test]
    fn antialiased_red_reads_as_red_and_grey_as_black() {
        let img = RgbImage::from_fn(128, 128, |x, _| match x {
            20 => Rgb([255, 120, 120]), // pink fringe of a red stroke
            21 => Rgb([230, 10, 10]),
            60 => Rgb([120, 120, 120]), // grey fringe of a black stroke
            61 => Rgb([20, 20, 20]),
            100 => Rgb([150, 0, 0]), // dark red
            _ => Rgb([255, 255, 255]),
        });
        let s = StrokeSet::from_png(&png(img.into()), 128, &limits()).unwrap();
        // Two-pixel-wide strokes are thinned to one (their very ends may shorten by a pixel).
        assert!((1..127).all(|y| s.edit.get(20, y) || s.edit.get(21, y)));
        assert!((1..127).all(|y| s.keep.get(60, y) || s.keep.get(61, y)));
        assert!((0..128).all(|y| s.edit.get(100, y)));
        assert_eq!(s.keep.and(&s.edit).unwrap().count(), 0);
    }

    #[test]
    fn sixteen_bit_and_dark_canvas() {
        let img = image::ImageBuffer::<image::Rgb<u16>, _>::from_fn(64, 64, |_, y| {
            if y == 30 {
                image::Rgb([0, 0, 0])
            } else {
                image::Rgb([65535, 65535, 65535])
            }
        });
        let s = StrokeSet::from_png(&png(DynamicImage::ImageRgb16(img)), 64, &limits()).unwrap();
        assert_eq!(s.keep.count(), 64);
        // White chalk on a blackboard.
        let dark = GrayImage::from_fn(64, 64, |x, _| image::Luma([if x == 7 { 255 } else { 0 }]));
        let s = StrokeSet::from_png(&png(dark.into()), 64, &limits()).unwrap();
        assert_eq!(s.keep.count(), 64);
        assert!((0..64).all(|y| s.keep.get(7, y)));
    }

    #[test]
    fn zero_sized_decoded_image_is_blank() {
        let s = StrokeSet::from_image(&DynamicImage::new_rgb8(0, 5), 32);
        assert_eq!(s.dimensions(), (32, 32));
        assert!(s.all().is_empty());
    }

    #[test]
    fn round_trips_our_own_png() {
        let mut keep = Bitmap::new(128, 128);
        let mut edit = Bitmap::new(128, 128);
        for i in 10..100 {
            keep.set(i, 30, true);
            edit.set(70, i, true);
        }
        edit.set(70, 30, true);
        keep.set(70, 30, false);
        let s = StrokeSet { keep, edit };
        assert_eq!(StrokeSet::from_png(&s.to_png(), 128, &limits()).unwrap(), s);
    }

    #[test]
    fn bad_images_are_typed_errors() {
        let l = limits();
        assert!(matches!(
            StrokeSet::from_png(b"GIF89a....", 128, &l),
            Err(SketchError::NotPng)
        ));
        // An empty file says so, rather than "not a PNG image", as a drawing and a photo.
        let empty = StrokeSet::from_png(&[], 128, &l).unwrap_err();
        assert!(matches!(empty, SketchError::EmptyData), "{empty:?}");
        assert_eq!(empty.to_string(), "the image is empty (0 bytes)");
        assert!(matches!(decode_image(&[], &l), Err(SketchError::EmptyData)));
        assert!(matches!(
            png_dimensions(&[], &l),
            Err(SketchError::EmptyData)
        ));
        assert!(matches!(
            StrokeSet::from_png(&PNG_SIGNATURE, 128, &l),
            Err(SketchError::NotPng)
        ));
        let jpeg = {
            let mut out = Vec::new();
            DynamicImage::from(canvas(16, 16, 1))
                .write_to(&mut Cursor::new(&mut out), image::ImageFormat::Jpeg)
                .unwrap();
            out
        };
        assert!(matches!(
            StrokeSet::from_png(&jpeg, 128, &l),
            Err(SketchError::NotPng)
        ));
        // A valid PNG whose IHDR is patched to declare zero width.
        let mut zero = png(canvas(8, 8, 1).into());
        zero[16..20].copy_from_slice(&0u32.to_be_bytes());
        assert!(matches!(
            StrokeSet::from_png(&zero, 128, &l),
            Err(SketchError::EmptyImage { width: 0, .. })
        ));
        // Over the pixel limit, and a decompression bomb: a header declaring 100000^2 pixels
        // in a 70-byte file. Both refused from the header alone.
        let big = png(canvas(300, 300, 1).into());
        let tight = ImageLimits {
            max_pixels: 10_000,
            ..l
        };
        assert!(matches!(
            StrokeSet::from_png(&big, 128, &tight),
            Err(SketchError::ImageTooLarge { width: 300, .. })
        ));
        let mut bomb = png(canvas(8, 8, 1).into());
        bomb[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        bomb[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        assert!(matches!(
            StrokeSet::from_png(&bomb, 128, &l),
            Err(SketchError::ImageTooLarge { width: 100_000, .. })
        ));
        let small_file = ImageLimits {
            max_file_bytes: 10,
            ..l
        };
        assert!(matches!(
            StrokeSet::from_png(&big, 128, &small_file),
            Err(SketchError::ImageTooLarge { .. })
        ));
        // Truncated pixel data: header fine, decoding fails.
        let mut cut = png(canvas(64, 64, 1).into());
        cut.truncate(cut.len() / 2);
        assert!(matches!(
            StrokeSet::from_png(&cut, 128, &l),
            Err(SketchError::Decode(_))
        ));
        // A bad target size.
        assert!(matches!(
            StrokeSet::from_png(&big, 0, &l),
            Err(SketchError::InvalidSize { .. })
        ));
    }
}

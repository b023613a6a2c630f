//! Stroke sets: the kept strokes `I_k` (black) and the edit strokes `I_r` (red) of a sketch.

use image::{ImageEncoder, Rgb};

use crate::{Bitmap, RenderBuffers};

/// How far the visibility mask of `M_r` is grown before strokes are collected: Canny puts a
/// silhouette stroke up to one pixel outside the region it outlines (paper, appendix B).
pub const MASK_DILATION_PX: u32 = 1;

/// The PNG colour of kept strokes (`I_k`).
pub const KEEP_RGB: [u8; 3] = [0, 0, 0];
/// The PNG colour of edit strokes (`I_r`).
pub const EDIT_RGB: [u8; 3] = [255, 0, 0];

/// A sketch split into kept strokes `I_k` and edit strokes `I_r` (added or erased), two
/// same-sized, disjoint bitmaps.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct StrokeSet {
    /// `I_k`: strokes of the untouched part, black in PNGs.
    pub keep: Bitmap,
    /// `I_r`: strokes of the edited part, red in PNGs.
    pub edit: Bitmap,
}

/// Pixels whose visible face is in the set (`faces[id]` is true; ids past the end are not).
pub fn visibility_mask(buffers: &RenderBuffers, faces: &[bool]) -> Bitmap {
    let size = buffers.size();
    let pixels = buffers
        .face_id()
        .iter()
        .map(|f| f.is_some_and(|f| faces.get(f as usize).copied().unwrap_or(false)))
        .collect();
    Bitmap::from_pixels(size, size, pixels).unwrap_or_else(|_| Bitmap::new(size, size))
}

/// Splits an edge map: the strokes inside the visibility mask of the edited faces, dilated
/// by [`MASK_DILATION_PX`], are `I_r`; all other strokes are `I_k`.
///
/// `edges` must come from the same render as `buffers`; if the sizes differ every stroke is
/// kept (there is no mask to apply).
pub fn split_strokes(edges: &Bitmap, buffers: &RenderBuffers, edited_faces: &[bool]) -> StrokeSet {
    let mask = visibility_mask(buffers, edited_faces).dilate(MASK_DILATION_PX);
    match (edges.and(&mask), edges.and_not(&mask)) {
        (Ok(edit), Ok(keep)) => StrokeSet { keep, edit },
        _ => StrokeSet {
            keep: edges.clone(),
            edit: Bitmap::new(edges.width(), edges.height()),
        },
    }
}

impl StrokeSet {
    /// A stroke set with no edit strokes.
    pub fn keep_only(keep: Bitmap) -> StrokeSet {
        let edit = Bitmap::new(keep.width(), keep.height());
        StrokeSet { keep, edit }
    }

    /// Width and height of the sketch.
    pub fn dimensions(&self) -> (u32, u32) {
        (self.keep.width(), self.keep.height())
    }

    /// All strokes, kept and edit.
    pub fn all(&self) -> Bitmap {
        self.keep
            .or(&self.edit)
            .unwrap_or_else(|_| self.keep.clone())
    }

    /// The RGB image: white background, black `I_k`, red `I_r` (red wins where both are set).
    pub fn to_rgb(&self) -> image::RgbImage {
        let (w, h) = self.dimensions();
        image::RgbImage::from_fn(w, h, |x, y| {
            let (x, y) = (i64::from(x), i64::from(y));
            if self.edit.get(x, y) {
                Rgb(EDIT_RGB)
            } else if self.keep.get(x, y) {
                Rgb(KEEP_RGB)
            } else {
                Rgb([255, 255, 255])
            }
        })
    }

    /// The sketch as PNG bytes (see [`StrokeSet::to_rgb`]).
    pub fn to_png(&self) -> Vec<u8> {
        encode_png(&self.to_rgb())
    }

    /// The model input: `[2, h, w]` row-major `f32`, channel 0 = `I_k`, channel 1 = `I_r`,
    /// 1.0 on a stroke pixel and 0.0 elsewhere (engine/MODEL_SPEC.md).
    pub fn to_model_input(&self) -> Vec<f32> {
        self.keep
            .pixels()
            .iter()
            .chain(self.edit.pixels())
            .map(|&p| if p { 1.0 } else { 0.0 })
            .collect()
    }
}

/// Encodes an RGB image as PNG. Encoding into memory cannot fail for a valid `RgbImage`;
/// should the encoder ever refuse, the result is empty rather than a panic.
pub(crate) fn encode_png(img: &image::RgbImage) -> Vec<u8> {
    let mut out = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new(&mut out);
    match encoder.write_image(
        img.as_raw(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgb8,
    ) {
        Ok(()) => out,
        Err(_) => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{edge_map, shapes, Camera, CpuRenderer, Renderer, View};

    #[test]
    fn split_follows_the_rendered_face_mask() {
        let (v, f) = shapes::chair();
        // M_r = the backrest, the last box (12 faces).
        let edited: Vec<bool> = (0..f.len()).map(|i| i >= f.len() - 12).collect();
        for view in View::ALL {
            let b = CpuRenderer
                .render(&v, &f, &Camera::view(view), 128)
                .unwrap();
            let e = edge_map(&b);
            let s = split_strokes(&e, &b, &edited);
            // Disjoint and complete.
            assert_eq!(s.keep.and(&s.edit).unwrap().count(), 0);
            assert_eq!(s.keep.count() + s.edit.count(), e.count());
            assert!(s.edit.count() > 0, "{view}");
            // Every red stroke lies within 1 px of a backrest pixel, every black stroke is
            // outside the dilated backrest mask.
            let mask = visibility_mask(&b, &edited);
            assert_eq!(s.edit.and_not(&mask.dilate(1)).unwrap().count(), 0);
            assert_eq!(s.keep.and(&mask.dilate(1)).unwrap().count(), 0);
            // Pixels of the mask's interior are face pixels of the backrest.
            let ids = b.face_id();
            for (i, &m) in mask.pixels().iter().enumerate() {
                assert_eq!(m, ids[i].is_some_and(|id| id as usize >= f.len() - 12));
            }
        }
    }

    #[test]
    fn nothing_edited_keeps_everything() {
        let (v, f) = shapes::table();
        let b = CpuRenderer
            .render(&v, &f, &Camera::view(View::TopFront), 64)
            .unwrap();
        let e = edge_map(&b);
        let s = split_strokes(&e, &b, &[]);
        assert_eq!(s.keep, e);
        assert!(s.edit.is_empty());
        let all = split_strokes(&e, &b, &vec![true; f.len()]);
        assert_eq!(all.edit, e);
    }

    #[test]
    fn model_input_layout() {
        let mut keep = Bitmap::new(4, 2);
        keep.set(1, 0, true);
        let mut edit = Bitmap::new(4, 2);
        edit.set(3, 1, true);
        let s = StrokeSet { keep, edit };
        let t = s.to_model_input();
        assert_eq!(t.len(), 16);
        assert_eq!(t[1], 1.0);
        assert_eq!(t[8 + 7], 1.0);
        assert_eq!(t.iter().sum::<f32>(), 2.0);
    }

    #[test]
    fn png_colours() {
        let mut keep = Bitmap::new(3, 1);
        keep.set(0, 0, true);
        let mut edit = Bitmap::new(3, 1);
        edit.set(1, 0, true);
        let png = StrokeSet { keep, edit }.to_png();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(img.get_pixel(0, 0).0, KEEP_RGB);
        assert_eq!(img.get_pixel(1, 0).0, EDIT_RGB);
        assert_eq!(img.get_pixel(2, 0).0, [255, 255, 255]);
    }
}

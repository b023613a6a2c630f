//! One editing sample of the paper's Sec. 3.4 and appendix B, built in memory.
//!
//! [`build_sample`] turns `(split, dataset seed, index)` into an [`EditSample`], always the same
//! one for the same arguments and [`SampleConfig`]:
//!
//! 1. pick the category (round-robin over [`Category::ALL`], so every category gets an equal
//!    share) and a shape seed inside the split's seed range, generate `M_c`;
//! 2. scale each axis by an independent factor in `[0.9, 1.1]`, normalise to the unit cube and
//!    quantize on the 128 grid;
//! 3. draw a view (azimuth `[-90, 90]`, elevation `[0, 60]`) and decide generation from scratch
//!    (probability [`SampleConfig::scratch_fraction`]): then `M_k` is empty and `M = M_c`;
//! 4. otherwise draw `L_a`, `L_b` ([`crate::volume`]), crop `M = crop(M_c, L_a u L_b)` and
//!    `M_k = crop(M_c, L_a)`, `M_r = M \ M_k`. `L_b` becomes all of space when it nests in
//!    `L_a`, when the crop leaves `M_r` empty (nesting as far as this mesh's vertices can
//!    tell), or when the silhouette of `M` covers more than 95% of `M_c`'s in the view. With
//!    probability [`SampleConfig::part_fraction`] (0 by default) an editing sample is a part
//!    edit instead: `M = M_c` and `M_r` is one to four whole parts of it
//!    ([`meshpad_mesh::parts::Parts`]), with erased strokes to show for them;
//! 5. render `M`, extract its edge map, split the strokes by the dilated visibility mask of
//!    `M_r` into `I_k` and `I_r`, augment them;
//! 6. tokenize `M_k`, `M_r` and `M`, label every token of `M` (data/SHARDS.md) and compute
//!    its vertex features from the augmented sketch (`meshpad_sketch::vertex_features`).
//!
//! A draw whose `M_r` stays empty, or whose sequences exceed the length limits, is redrawn
//! (new volumes, then a new shape); the redraws come from the same seeded generator, so they
//! are deterministic too.

use std::collections::HashSet;

use glam::Vec3;
use meshpad_mesh::parts::Parts;
use meshpad_mesh::{ops, tokenizer, Mesh, QuantizedMesh};
use meshpad_sketch::camera::{TRAIN_AZIMUTH_DEG, TRAIN_ELEVATION_DEG};
use meshpad_sketch::{
    augment, edge_map, split_strokes, vertex_features, Camera, CpuRenderer, RenderBuffers,
    Renderer, StrokeSet, VERTEX_FEATURES,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::DataError;
use crate::shapes::{self, Category, Split};
use crate::shard::{ShardRecord, LABEL_DELETE, LABEL_KEEP, LABEL_SPLIT};
use crate::volume::{sample_pair, UnitBox, VolumePair};

/// Per-axis scale augmentation range (appendix B).
pub const SCALE_RANGE: (f32, f32) = (0.9, 1.1);
/// `L_b` is widened to all of space when `M`'s silhouette covers more than this fraction of
/// `M_c`'s (appendix B).
pub const COVERAGE_LIMIT: f64 = 0.95;
/// Volume draws per shape before the shape itself is redrawn.
const VOLUME_ATTEMPTS: u32 = 24;
/// Shapes drawn per sample before giving up with [`DataError::Exhausted`].
const SHAPE_ATTEMPTS: u32 = 16;
/// Most parts one part edit erases (four legs of a table).
const PART_EDIT_MAX_PARTS: usize = 4;
/// Probability that a part edit's next part is one touching those already drawn (a backrest
/// and its frame) rather than any other.
const PART_EDIT_TOUCHING: f64 = 0.7;
/// Largest share of `M_c`'s faces one part edit erases, so something substantial is kept.
const PART_EDIT_MAX_SHARE: f64 = 0.7;
/// Fewest erased-stroke pixels a part edit's sketch must show.
const PART_EDIT_MIN_PIXELS: usize = 8;

/// Knobs of sample generation; [`SampleConfig::default`] is what training uses.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleConfig {
    /// Probability that a sample is generation from scratch (`M_k` empty, `M = M_c`). The
    /// evaluation's main task is generation from scratch, so the corpus must teach it.
    pub scratch_fraction: f64,
    /// Side of the square sketch in pixels (the model's `image_size`).
    pub image_size: u32,
    /// Longest sequence a model sees (`max_seq_len`): kept + generated + bos + eos for
    /// addition, and the sequence of `M` + bos + eos for deletion, must both fit.
    pub max_seq_len: usize,
    /// Whether the sketch is augmented (affine, elastic, stroke width, jitter). Evaluation can
    /// turn it off to get the clean sketch of the mesh.
    pub augment: bool,
    /// Probability that an editing sample erases whole parts instead of cropping by volumes:
    /// `M = M_c`, `M_r` one to four parts of `M_c` ([`Parts`], preferring parts that touch the
    /// ones already drawn), `M_k` the rest. Artists erase a backrest or the legs, not a slab
    /// through the seat, and the kept parts that touch an erased one are the hard negatives
    /// the deletion model must learn to keep. `0` (the default) draws nothing for it, so every
    /// sample of a default dataset is the crop edit it always was.
    pub part_fraction: f64,
}

impl Default for SampleConfig {
    fn default() -> Self {
        SampleConfig {
            scratch_fraction: 0.3,
            image_size: 128,
            max_seq_len: 2048,
            augment: true,
            part_fraction: 0.0,
        }
    }
}

impl SampleConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), DataError> {
        if !(0.0..=1.0).contains(&self.scratch_fraction) {
            return Err(DataError::InvalidConfig {
                field: "scratch_fraction",
                reason: format!("{} is outside [0, 1]", self.scratch_fraction),
            });
        }
        if !(0.0..=1.0).contains(&self.part_fraction) {
            return Err(DataError::InvalidConfig {
                field: "part_fraction",
                reason: format!("{} is outside [0, 1]", self.part_fraction),
            });
        }
        if self.image_size == 0 || !self.image_size.is_multiple_of(8) || self.image_size > 1024 {
            return Err(DataError::InvalidConfig {
                field: "image_size",
                reason: format!("{} is not a multiple of 8 in [8, 1024]", self.image_size),
            });
        }
        // A sample needs at least one face (9 tokens) plus bos and eos.
        if self.max_seq_len < 11 {
            return Err(DataError::InvalidConfig {
                field: "max_seq_len",
                reason: format!("{} cannot hold a single face", self.max_seq_len),
            });
        }
        Ok(())
    }
}

/// One editing sample: the meshes, the view, the sketch and the token sequences.
#[derive(Debug, Clone, PartialEq)]
pub struct EditSample {
    /// The split the shape comes from.
    pub split: Split,
    /// The sample's index in its dataset.
    pub index: u64,
    /// The shape's category.
    pub category: Category,
    /// Seed of the complete shape (inside the split's seed range).
    pub shape_seed: u64,
    /// Per-axis scale applied before normalisation.
    pub scale: Vec3,
    /// `M_c`: the complete mesh, scaled, normalised and quantized.
    pub complete: QuantizedMesh,
    /// `M`: the crop by `L = L_a u L_b`.
    pub mesh: QuantizedMesh,
    /// `M_k`: the crop by `L_k = L_a` (empty for generation from scratch).
    pub kept: QuantizedMesh,
    /// `M_r = M \ M_k`: never empty.
    pub edited: QuantizedMesh,
    /// The volumes after the rules ([`VolumePair::SCRATCH`] for generation from scratch and for
    /// part edits, whose `M` is all of `M_c`).
    pub volumes: VolumePair,
    /// Whether `M_r` is whole parts of `M_c` ([`SampleConfig::part_fraction`]).
    pub part_edit: bool,
    /// Azimuth of the view in degrees.
    pub azimuth_deg: f32,
    /// Elevation of the view in degrees.
    pub elevation_deg: f32,
    /// The sketch of `M`: `I_k` (strokes of `M_k`) and `I_r` (strokes of `M_r`).
    pub strokes: StrokeSet,
    /// `tokenize(M_k)`, without bos/eos.
    pub kept_tokens: Vec<u16>,
    /// `tokenize(M_r)`, without bos/eos.
    pub target_tokens: Vec<u16>,
    /// `tokenize(M)`, without bos/eos.
    pub del_tokens: Vec<u16>,
    /// Per `del_tokens` entry: 1 on a vertex of an `M_r` face, 0 on another vertex, 2 on `&`.
    pub del_labels: Vec<u8>,
    /// Per `del_tokens` entry: the deletion model's vertex features,
    /// [`vertex_features`] of `strokes` (the augmented sketch the model sees) and of `mesh`'s
    /// render in the sample's view.
    pub del_features: Vec<[u8; VERTEX_FEATURES]>,
}

impl EditSample {
    /// Whether `M_k` is empty (generation from scratch).
    pub fn is_scratch(&self) -> bool {
        self.kept.is_empty()
    }

    /// Tokens of the addition sequence: kept + bos + generated + eos.
    pub fn addition_len(&self) -> usize {
        self.kept_tokens.len() + self.target_tokens.len() + 2
    }

    /// Tokens of the deletion sequence: bos + `M` + eos.
    pub fn deletion_len(&self) -> usize {
        self.del_tokens.len() + 2
    }

    /// The sample as a shard stores it.
    pub fn to_record(&self) -> ShardRecord {
        let mut sketch = self.strokes.keep.pack_bits();
        sketch.extend(self.strokes.edit.pack_bits());
        ShardRecord {
            kept_tokens: self.kept_tokens.clone(),
            target_tokens: self.target_tokens.clone(),
            del_tokens: self.del_tokens.clone(),
            del_labels: self.del_labels.clone(),
            del_features: Some(self.del_features.clone()),
            sketch,
            // Category::ALL has far fewer than 256 entries; saturate rather than wrap.
            category: u8::try_from(self.category.index()).unwrap_or(u8::MAX),
            shape_seed: self.shape_seed,
            view: [self.azimuth_deg, self.elevation_deg],
            scratch: self.is_scratch(),
        }
    }
}

/// The generator of one sample: ChaCha8 keyed by the dataset seed, the index and the split,
/// so no two `(split, seed, index)` triples share a stream.
pub fn sample_rng(split: Split, seed: u64, index: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&index.to_le_bytes());
    key[16] = match split {
        Split::Train => 1,
        Split::Val => 2,
        Split::Test => 3,
        Split::TestNovel => 4,
    };
    // A domain tag, so these streams never coincide with another use of ChaCha8 in the crate.
    key[24..32].copy_from_slice(b"mpsample");
    ChaCha8Rng::from_seed(key)
}

/// The category of sample `index`: round-robin over [`Category::ALL`].
pub fn category_of(index: u64) -> Category {
    let all = Category::ALL;
    // `all` is never empty; the fallback keeps the function total.
    all.get((index % all.len() as u64) as usize)
        .copied()
        .unwrap_or(Category::Chair)
}

/// Builds sample `index` of the dataset `(split, seed)`.
///
/// This is the in-memory entry point the evaluation uses for the test split, and the one the
/// shard writer calls for every sample.
pub fn build_sample(
    split: Split,
    seed: u64,
    index: u64,
    config: &SampleConfig,
) -> Result<EditSample, DataError> {
    config.validate()?;
    let mut rng = sample_rng(split, seed, index);
    let category = category_of(index);
    // Drawn once, before any retry, so redraws do not bias the scratch fraction.
    let scratch = rng.random_bool(config.scratch_fraction);
    // Drawn only when asked for, so a dataset without part edits keeps its old streams.
    let part_edit = !scratch && config.part_fraction > 0.0 && rng.random_bool(config.part_fraction);
    let range = shapes::seed_range(split);
    for _ in 0..SHAPE_ATTEMPTS {
        let shape_seed = rng.random_range(range.clone());
        let raw = shapes::generate(category, shape_seed, split)?;
        let scale = Vec3::new(
            rng.random_range(SCALE_RANGE.0..=SCALE_RANGE.1),
            rng.random_range(SCALE_RANGE.0..=SCALE_RANGE.1),
            rng.random_range(SCALE_RANGE.0..=SCALE_RANGE.1),
        );
        let complete = QuantizedMesh::from_mesh(&scaled(&raw, scale)?);
        let azimuth_deg = rng.random_range(TRAIN_AZIMUTH_DEG.0..=TRAIN_AZIMUTH_DEG.1);
        let elevation_deg = rng.random_range(TRAIN_ELEVATION_DEG.0..=TRAIN_ELEVATION_DEG.1);
        let augment_seed: u64 = rng.random();
        if complete.is_empty() {
            continue;
        }
        let ctx = ShapeContext::new(&complete, azimuth_deg, elevation_deg)?;
        let (crop, part_edit) = if scratch {
            (ctx.scratch_crop(config)?, false)
        } else if part_edit {
            // A shape of one part (or whose parts the view hides) still makes a crop edit
            // rather than spending the redraws.
            match ctx.part_crop(&mut rng, config)? {
                Some(c) => (Some(c), true),
                None => (ctx.edit_crop(&mut rng, config)?, false),
            }
        } else {
            (ctx.edit_crop(&mut rng, config)?, false)
        };
        let Some(crop) = crop else {
            continue;
        };
        let strokes = if config.augment {
            augment::Augmentation::default().apply(&crop.strokes, augment_seed)
        } else {
            crop.strokes
        };
        let del_labels = deletion_labels(&crop.mesh, &crop.mesh_tokens, &crop.edited);
        // Derived from the final sketch, the view and M's render alone: no draw from `rng`, so
        // adding the features left every earlier field of every sample unchanged.
        let del_features = vertex_features(
            &strokes,
            &ctx.camera,
            &crop.mesh_tokens.tokens,
            &crop.render,
        )?;
        return Ok(EditSample {
            split,
            index,
            category,
            shape_seed,
            scale,
            complete,
            mesh: crop.mesh,
            kept: crop.kept,
            edited: crop.edited,
            volumes: crop.volumes,
            part_edit,
            azimuth_deg,
            elevation_deg,
            strokes,
            kept_tokens: crop.kept_tokens,
            target_tokens: crop.target_tokens,
            del_tokens: crop.mesh_tokens.tokens,
            del_labels,
            del_features,
        });
    }
    Err(DataError::Exhausted {
        split: split.name(),
        seed,
        index,
        attempts: SHAPE_ATTEMPTS,
    })
}

/// The raw mesh with each axis scaled.
fn scaled(mesh: &Mesh, scale: Vec3) -> Result<Mesh, DataError> {
    let vertices = mesh.vertices().iter().map(|&v| v * scale).collect();
    Ok(Mesh::new(vertices, mesh.faces().to_vec())?)
}

/// What a successful crop hands to the last stage.
struct Crop {
    volumes: VolumePair,
    mesh: QuantizedMesh,
    kept: QuantizedMesh,
    edited: QuantizedMesh,
    mesh_tokens: tokenizer::Tokens,
    kept_tokens: Vec<u16>,
    target_tokens: Vec<u16>,
    strokes: StrokeSet,
    /// The render of `mesh` the strokes come from (the vertex features' visibility test).
    render: RenderBuffers,
}

/// Everything about one complete shape in one view that the volume redraws share.
struct ShapeContext<'a> {
    complete: &'a QuantizedMesh,
    /// Dequantized vertex positions of `M_c` (the render input).
    positions: Vec<Vec3>,
    unit: UnitBox,
    camera: Camera,
    /// Silhouette pixel count of `M_c` in the view, rendered on first need.
    complete_coverage: std::cell::OnceCell<usize>,
}

impl<'a> ShapeContext<'a> {
    fn new(
        complete: &'a QuantizedMesh,
        azimuth_deg: f32,
        elevation_deg: f32,
    ) -> Result<ShapeContext<'a>, DataError> {
        let positions: Vec<Vec3> = (0..complete.vertices().len() as u32)
            .map(|i| complete.vertex_position(i))
            .collect();
        let unit = UnitBox::of_points(positions.iter().copied()).ok_or(DataError::Degenerate)?;
        Ok(ShapeContext {
            complete,
            positions,
            unit,
            camera: Camera::new(azimuth_deg, elevation_deg)?,
            complete_coverage: std::cell::OnceCell::new(),
        })
    }

    /// Generation from scratch: `M = M_r = M_c`, nothing kept. `None` when `M_c` is too long.
    fn scratch_crop(&self, config: &SampleConfig) -> Result<Option<Crop>, DataError> {
        let tokens = tokenizer::tokenize(self.complete);
        if tokens.tokens.len() + 2 > config.max_seq_len {
            return Ok(None);
        }
        let all = vec![true; self.complete.faces().len()];
        let (strokes, render) = self.strokes(&all, &all, config)?;
        Ok(Some(Crop {
            volumes: VolumePair::SCRATCH,
            mesh: self.complete.clone(),
            kept: QuantizedMesh::empty(),
            edited: self.complete.clone(),
            kept_tokens: Vec::new(),
            target_tokens: tokens.tokens.clone(),
            mesh_tokens: tokens,
            strokes,
            render,
        }))
    }

    /// An editing crop from random volumes; `None` when no draw gives a usable sample.
    fn edit_crop(
        &self,
        rng: &mut ChaCha8Rng,
        config: &SampleConfig,
    ) -> Result<Option<Crop>, DataError> {
        for _ in 0..VOLUME_ATTEMPTS {
            let mut volumes = sample_pair(rng);
            let kept_mask = self.mask(|p| volumes.in_kept(p));
            let mut crop_mask = self.mask(|p| volumes.in_crop(p));
            if !edits_something(&crop_mask, &kept_mask) {
                // L_b adds no vertex outside L_a: it nests in L_a as far as this mesh can
                // tell, so widen it as the paper does for nesting volumes.
                volumes = volumes.widened();
                crop_mask = vec![true; crop_mask.len()];
                if !edits_something(&crop_mask, &kept_mask) {
                    // L_a already holds the whole mesh: no edit is possible with this L_a.
                    continue;
                }
            }
            let edited_mask: Vec<bool> = crop_mask
                .iter()
                .zip(&kept_mask)
                .map(|(&c, &k)| c && !k)
                .collect();
            let mut strokes = None;
            if crop_mask.iter().any(|&c| !c) {
                let (coverage, s) = self.coverage_and_strokes(&crop_mask, &edited_mask, config)?;
                if coverage > COVERAGE_LIMIT {
                    // M is nearly M_c: training on it would teach the model to leave holes in
                    // complete sketches. Widen L_b so the target is the whole remainder.
                    volumes = volumes.widened();
                    crop_mask = vec![true; crop_mask.len()];
                } else {
                    strokes = Some(s);
                }
            }
            let edited_mask: Vec<bool> = crop_mask
                .iter()
                .zip(&kept_mask)
                .map(|(&c, &k)| c && !k)
                .collect();
            let mesh = self.complete.select_faces(&crop_mask);
            let kept = self.complete.select_faces(&kept_mask);
            let edited = self.complete.select_faces(&edited_mask);
            if edited.is_empty() {
                // Every M_r face was degenerate after clean-up (cannot happen on a cleaned
                // M_c, but a sample without a target must never be emitted).
                continue;
            }
            let mesh_tokens = tokenizer::tokenize(&mesh);
            let kept_tokens = tokenizer::tokenize(&kept).tokens;
            let target_tokens = tokenizer::tokenize(&edited).tokens;
            if kept_tokens.len() + target_tokens.len() + 2 > config.max_seq_len
                || mesh_tokens.tokens.len() + 2 > config.max_seq_len
            {
                continue;
            }
            let (strokes, render) = match strokes {
                Some(s) => s,
                None => self.strokes(&crop_mask, &edited_mask, config)?,
            };
            return Ok(Some(Crop {
                volumes,
                mesh,
                kept,
                edited,
                mesh_tokens,
                kept_tokens,
                target_tokens,
                strokes,
                render,
            }));
        }
        Ok(None)
    }

    /// A part edit: `M = M_c`, `M_r` whole parts; `None` when no draw gives a usable sample
    /// (fewer than two parts, or every draw erases too much or nothing visible).
    fn part_crop(
        &self,
        rng: &mut ChaCha8Rng,
        config: &SampleConfig,
    ) -> Result<Option<Crop>, DataError> {
        let parts = Parts::of_faces(self.complete.faces());
        if parts.count < 2 {
            return Ok(None);
        }
        let by_part = parts.faces_by_part();
        // Parts that share a grid vertex touch: a backrest and the seat it stands on.
        let mut part_vertices: Vec<HashSet<u32>> = vec![HashSet::new(); parts.count];
        for (f, &p) in self.complete.faces().iter().zip(&parts.face_part) {
            part_vertices[p as usize].extend(f.iter().copied());
        }
        let faces = self.complete.faces().len();
        let mesh_tokens = tokenizer::tokenize(self.complete);
        if mesh_tokens.tokens.len() + 2 > config.max_seq_len {
            return Ok(None);
        }
        for _ in 0..VOLUME_ATTEMPTS {
            let want = rng.random_range(1..=PART_EDIT_MAX_PARTS.min(parts.count - 1));
            let mut chosen = vec![rng.random_range(0..parts.count)];
            while chosen.len() < want {
                let touching: Vec<usize> = (0..parts.count)
                    .filter(|p| !chosen.contains(p))
                    .filter(|&p| {
                        chosen
                            .iter()
                            .any(|&c| !part_vertices[c].is_disjoint(&part_vertices[p]))
                    })
                    .collect();
                let next = if !touching.is_empty() && rng.random_bool(PART_EDIT_TOUCHING) {
                    touching[rng.random_range(0..touching.len())]
                } else {
                    let rest: Vec<usize> =
                        (0..parts.count).filter(|p| !chosen.contains(p)).collect();
                    rest[rng.random_range(0..rest.len())]
                };
                chosen.push(next);
            }
            let mut edited_mask = vec![false; faces];
            for &p in &chosen {
                for &f in &by_part[p] {
                    edited_mask[f] = true;
                }
            }
            let erased = edited_mask.iter().filter(|&&e| e).count();
            if erased as f64 > PART_EDIT_MAX_SHARE * faces as f64 {
                continue;
            }
            let kept_mask: Vec<bool> = edited_mask.iter().map(|&e| !e).collect();
            let kept = self.complete.select_faces(&kept_mask);
            let edited = self.complete.select_faces(&edited_mask);
            if edited.is_empty() || kept.is_empty() {
                continue;
            }
            let kept_tokens = tokenizer::tokenize(&kept).tokens;
            let target_tokens = tokenizer::tokenize(&edited).tokens;
            if kept_tokens.len() + target_tokens.len() + 2 > config.max_seq_len {
                continue;
            }
            let all = vec![true; faces];
            let (strokes, render) = self.strokes(&all, &edited_mask, config)?;
            // An erased part the view does not show has no stroke to erase: not an edit a
            // user can make.
            if strokes.edit.count() < PART_EDIT_MIN_PIXELS {
                continue;
            }
            return Ok(Some(Crop {
                volumes: VolumePair::SCRATCH,
                mesh: self.complete.clone(),
                kept,
                edited,
                mesh_tokens: mesh_tokens.clone(),
                kept_tokens,
                target_tokens,
                strokes,
                render,
            }));
        }
        Ok(None)
    }

    /// Per face of `M_c`, whether the face has a vertex in the unit-cube volume.
    fn mask(&self, inside: impl Fn(Vec3) -> bool) -> Vec<bool> {
        ops::crop_mask(self.complete, |p| inside(self.unit.to_unit(p)))
    }

    /// The faces of `M_c` selected by `crop`, and per selected face whether it is edited.
    fn selected(&self, crop: &[bool], edited: &[bool]) -> (Vec<[u32; 3]>, Vec<bool>) {
        let mut faces = Vec::new();
        let mut flags = Vec::new();
        for ((f, &c), &e) in self.complete.faces().iter().zip(crop).zip(edited) {
            if c {
                faces.push(*f);
                flags.push(e);
            }
        }
        (faces, flags)
    }

    /// Renders `M` (the faces in `crop`) and splits its edge map by the `edited` faces.
    fn strokes(
        &self,
        crop: &[bool],
        edited: &[bool],
        config: &SampleConfig,
    ) -> Result<(StrokeSet, RenderBuffers), DataError> {
        let (faces, flags) = self.selected(crop, edited);
        let buffers =
            CpuRenderer.render(&self.positions, &faces, &self.camera, config.image_size)?;
        Ok((
            split_strokes(&edge_map(&buffers), &buffers, &flags),
            buffers,
        ))
    }

    /// The silhouette coverage of `M` over `M_c` in the view, with `M`'s strokes from the same
    /// render.
    fn coverage_and_strokes(
        &self,
        crop: &[bool],
        edited: &[bool],
        config: &SampleConfig,
    ) -> Result<(f64, (StrokeSet, RenderBuffers)), DataError> {
        let (faces, flags) = self.selected(crop, edited);
        let buffers =
            CpuRenderer.render(&self.positions, &faces, &self.camera, config.image_size)?;
        let full = match self.complete_coverage.get() {
            Some(&c) => c,
            None => {
                let b = CpuRenderer.render(
                    &self.positions,
                    self.complete.faces(),
                    &self.camera,
                    config.image_size,
                )?;
                *self.complete_coverage.get_or_init(|| b.coverage())
            }
        };
        let coverage = if full == 0 {
            // M_c invisible in this view (cannot happen for the unit cube in view); treat as
            // full coverage so the sample falls back to the complete remainder.
            1.0
        } else {
            buffers.coverage() as f64 / full as f64
        };
        let strokes = split_strokes(&edge_map(&buffers), &buffers, &flags);
        Ok((coverage, (strokes, buffers)))
    }
}

/// Whether the crop has a face outside the kept crop (a non-empty `M_r`).
fn edits_something(crop: &[bool], kept: &[bool]) -> bool {
    crop.iter().zip(kept).any(|(&c, &k)| c && !k)
}

/// Deletion labels for `tokenize(M)`: 1 on tokens of vertices of `M_r` faces, 0 on other
/// vertices, 2 on `&` (data/SHARDS.md).
///
/// Vertices are matched by grid position: both meshes are cleaned on the same grid, where
/// positions are unique, so a position names exactly one vertex of `M`.
pub fn deletion_labels(
    mesh: &QuantizedMesh,
    tokens: &tokenizer::Tokens,
    edited: &QuantizedMesh,
) -> Vec<u8> {
    let edited_positions: HashSet<[u8; 3]> = edited.vertices().iter().copied().collect();
    tokens
        .vertex_of_token
        .iter()
        .map(|v| match v {
            None => LABEL_SPLIT,
            Some(v) => match mesh.vertices().get(*v as usize) {
                Some(p) if edited_positions.contains(p) => LABEL_DELETE,
                _ => LABEL_KEEP,
            },
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// Two triangles sharing the edge (1, 2): a 4-vertex strip.
    fn strip() -> QuantizedMesh {
        QuantizedMesh::from_grid(
            vec![[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0]],
            vec![[0, 1, 2], [1, 2, 3]],
        )
        .expect("valid strip")
    }

    #[test]
    fn labels_mark_shared_vertices_of_edited_faces_as_deleted() {
        let mesh = strip();
        // M_r = the face holding [10,10,0]; it shares two vertices with the kept face.
        let far = mesh
            .vertices()
            .iter()
            .position(|&v| v == [10, 10, 0])
            .expect("vertex") as u32;
        let keep: Vec<bool> = mesh.faces().iter().map(|f| f.contains(&far)).collect();
        let edited = mesh.select_faces(&keep);
        let tokens = tokenizer::tokenize(&mesh);
        let labels = deletion_labels(&mesh, &tokens, &edited);
        assert_eq!(labels.len(), tokens.tokens.len());
        for (t, l) in tokens.vertex_of_token.iter().zip(&labels) {
            let v = mesh.vertices()[t.expect("a strip has no split") as usize];
            let want = if v == [0, 0, 0] {
                LABEL_KEEP
            } else {
                LABEL_DELETE
            };
            assert_eq!(*l, want, "vertex {v:?}");
        }
    }

    #[test]
    fn split_tokens_are_labelled_two() {
        // Two separate triangles tokenize into two runs joined by `&`.
        let mesh = QuantizedMesh::from_grid(
            vec![
                [0, 0, 0],
                [5, 0, 0],
                [0, 5, 0],
                [50, 50, 50],
                [60, 50, 50],
                [50, 60, 50],
            ],
            vec![[0, 1, 2], [3, 4, 5]],
        )
        .expect("valid");
        let tokens = tokenizer::tokenize(&mesh);
        let labels = deletion_labels(&mesh, &tokens, &QuantizedMesh::empty());
        assert_eq!(labels.iter().filter(|&&l| l == LABEL_SPLIT).count(), 1);
        assert!(labels.iter().all(|&l| l != LABEL_DELETE));
        for (t, l) in tokens.tokens.iter().zip(&labels) {
            assert_eq!(*t == tokenizer::SPLIT, *l == LABEL_SPLIT);
        }
    }

    #[test]
    fn sample_streams_differ_by_split_seed_and_index() {
        let first = |split, seed, index| sample_rng(split, seed, index).next_u64();
        let base = first(Split::Train, 1, 2);
        assert_eq!(base, first(Split::Train, 1, 2));
        assert_ne!(base, first(Split::Val, 1, 2));
        assert_ne!(base, first(Split::Train, 2, 2));
        assert_ne!(base, first(Split::Train, 1, 3));
        // Seed and index are not interchangeable.
        assert_ne!(first(Split::Train, 1, 2), first(Split::Train, 2, 1));
    }

    #[test]
    fn categories_are_round_robin() {
        let n = Category::ALL.len() as u64;
        for i in 0..3 * n {
            assert_eq!(category_of(i), Category::ALL[(i % n) as usize]);
        }
    }

    #[test]
    fn config_validation_names_the_field() {
        let bad = SampleConfig {
            max_seq_len: 3,
            ..SampleConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(DataError::InvalidConfig {
                field: "max_seq_len",
                ..
            })
        ));
        assert!(SampleConfig::default().validate().is_ok());
    }
}

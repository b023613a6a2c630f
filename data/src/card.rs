//! The dataset card: `CARD.md` (counts, histograms, how the corpus is made) and `card.png`
//! (a grid of example meshes with their sketches), generated from freshly built samples so
//! the card always describes what the code produces.
//!
//! `meshpad dataset --card --count N --out data/` regenerates both files.

use std::collections::{BTreeMap, HashSet};
use std::fmt::Write as _;
use std::path::Path;

use glam::Vec3;
use image::{Rgb, RgbImage};
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::{Camera, CpuRenderer, Renderer};

use crate::dataset::build_samples;
use crate::error::DataError;
use crate::sample::{EditSample, SampleConfig};
use crate::shapes::{Category, Split};
use crate::volume::VolumePair;

/// File name of the card's markdown.
pub const CARD_FILE: &str = "CARD.md";
/// File name of the card's picture.
pub const PICTURE_FILE: &str = "card.png";

/// Columns of the example grid.
const GRID_COLUMNS: usize = 6;
/// Side of one pane (shaded mesh or sketch) in the picture.
const PANE: u32 = 128;
/// Gap between grid cells.
const GAP: u32 = 8;

/// What the card summarises.
#[derive(Debug, Clone, PartialEq)]
pub struct CardConfig {
    /// Samples built per split (train, val, test, test-novel).
    pub count_per_split: usize,
    /// Dataset seed of every split.
    pub seed: u64,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Per-sample settings.
    pub sample: SampleConfig,
}

/// Statistics of one split's samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SplitStats {
    /// Samples per category name.
    pub per_category: BTreeMap<&'static str, usize>,
    /// Number of samples.
    pub count: usize,
    /// Samples with `M_k` empty (drawn from scratch, or an `L_a` that held no vertex).
    pub scratch: usize,
    /// Samples drawn as generation from scratch (`M = M_c`).
    pub drawn_scratch: usize,
    /// Face count of each sample's complete mesh `M_c`.
    pub complete_faces: Vec<usize>,
    /// Addition sequence length (kept + generated + bos + eos) of each sample.
    pub addition_tokens: Vec<usize>,
    /// Deletion sequence length (bos + `M` + eos) of each sample.
    pub deletion_tokens: Vec<usize>,
    /// Faces of `M_r` of each sample.
    pub edited_faces: Vec<usize>,
}

impl SplitStats {
    /// Accumulates the statistics of `samples`.
    pub fn of(samples: &[EditSample]) -> SplitStats {
        let mut s = SplitStats::default();
        for c in Category::ALL {
            s.per_category.insert(c.name(), 0);
        }
        for x in samples {
            *s.per_category.entry(x.category.name()).or_default() += 1;
            s.count += 1;
            s.scratch += usize::from(x.is_scratch());
            s.drawn_scratch += usize::from(x.volumes == VolumePair::SCRATCH && !x.part_edit);
            s.complete_faces.push(x.complete.faces().len());
            s.addition_tokens.push(x.addition_len());
            s.deletion_tokens.push(x.deletion_len());
            s.edited_faces.push(x.edited.faces().len());
        }
        s
    }
}

/// Builds the samples of every split, writes `CARD.md` and `card.png` into `dir`, and returns
/// a one-line summary.
pub fn write_card(
    config: &CardConfig,
    dir: &Path,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<String, DataError> {
    config.sample.validate()?;
    std::fs::create_dir_all(dir).map_err(|source| DataError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut stats = Vec::new();
    let mut examples = Vec::new();
    for &split in Split::ALL {
        let samples = build_samples(
            split,
            config.seed,
            0..config.count_per_split as u64,
            &config.sample,
            config.threads,
            progress,
        )?;
        if split == Split::Train {
            examples = pick_examples(&samples);
        }
        stats.push((split, SplitStats::of(&samples)));
    }
    let picture = render_grid(&examples, config.sample.image_size)?;
    let png_path = dir.join(PICTURE_FILE);
    picture.save(&png_path).map_err(DataError::Image)?;
    let md = card_markdown(config, &stats, &examples);
    let md_path = dir.join(CARD_FILE);
    std::fs::write(&md_path, md).map_err(|source| DataError::Io {
        path: md_path.clone(),
        source,
    })?;
    Ok(format!(
        "wrote {} and {} ({} samples per split)",
        md_path.display(),
        png_path.display(),
        config.count_per_split
    ))
}

/// One example per category (its first editing sample, else its first sample), then the first
/// generation-from-scratch sample, so the grid shows every category and both tasks.
fn pick_examples(samples: &[EditSample]) -> Vec<EditSample> {
    let mut out = Vec::new();
    for &c in Category::ALL {
        let of_c = || samples.iter().filter(move |s| s.category == c);
        if let Some(s) = of_c().find(|s| !s.is_scratch()).or_else(|| of_c().next()) {
            out.push(s.clone());
        }
    }
    if let Some(s) = samples.iter().find(|s| s.is_scratch()) {
        out.push(s.clone());
    }
    out
}

/// The example grid: per sample, `M_c` shaded (kept faces grey, edited red, faces outside the
/// crop pale) next to its sketch (black `I_k`, red `I_r`).
fn render_grid(examples: &[EditSample], image_size: u32) -> Result<RgbImage, DataError> {
    let rows = examples.len().div_ceil(GRID_COLUMNS).max(1) as u32;
    let cell_w = 2 * PANE + GAP;
    let width = GRID_COLUMNS as u32 * cell_w + GAP;
    let height = rows * (PANE + GAP) + GAP;
    let mut img = RgbImage::from_pixel(width, height, Rgb([236, 236, 236]));
    for (i, s) in examples.iter().enumerate() {
        let (col, row) = ((i % GRID_COLUMNS) as u32, (i / GRID_COLUMNS) as u32);
        let x0 = GAP + col * cell_w;
        let y0 = GAP + row * (PANE + GAP);
        let shaded = shade(s)?;
        blit(&mut img, &shaded, x0, y0);
        let mut sketch = s.strokes.to_rgb();
        if image_size != PANE {
            sketch = image::imageops::resize(&sketch, PANE, PANE, image::imageops::Nearest);
        }
        blit(&mut img, &sketch, x0 + PANE, y0);
    }
    Ok(img)
}

fn blit(dst: &mut RgbImage, src: &RgbImage, x0: u32, y0: u32) {
    for (x, y, p) in src.enumerate_pixels() {
        if x0 + x < dst.width() && y0 + y < dst.height() {
            dst.put_pixel(x0 + x, y0 + y, *p);
        }
    }
}

/// Faces as sorted position triples, to match faces across differently indexed meshes.
fn face_keys(m: &QuantizedMesh) -> HashSet<[[u8; 3]; 3]> {
    m.faces()
        .iter()
        .filter_map(|f| {
            let mut k = [
                *m.vertices().get(f[0] as usize)?,
                *m.vertices().get(f[1] as usize)?,
                *m.vertices().get(f[2] as usize)?,
            ];
            k.sort_unstable();
            Some(k)
        })
        .collect()
}

/// A flat-shaded render of `M_c` in the sample's view, coloured by the face's role.
fn shade(s: &EditSample) -> Result<RgbImage, DataError> {
    let kept = face_keys(&s.kept);
    let edited = face_keys(&s.edited);
    let role: Vec<u8> = s
        .complete
        .faces()
        .iter()
        .map(|f| {
            let mut k = f.map(|i| {
                s.complete
                    .vertices()
                    .get(i as usize)
                    .copied()
                    .unwrap_or_default()
            });
            k.sort_unstable();
            if edited.contains(&k) {
                2
            } else if kept.contains(&k) {
                1
            } else {
                0
            }
        })
        .collect();
    let positions: Vec<Vec3> = (0..s.complete.vertices().len() as u32)
        .map(|i| s.complete.vertex_position(i))
        .collect();
    let camera = Camera::new(s.azimuth_deg, s.elevation_deg)?;
    let buffers = CpuRenderer.render(&positions, s.complete.faces(), &camera, PANE)?;
    let light = Vec3::new(0.4, 0.8, 0.45).normalize();
    let mut img = RgbImage::from_pixel(PANE, PANE, Rgb([255, 255, 255]));
    for (i, (fid, n)) in buffers.face_id().iter().zip(buffers.normal()).enumerate() {
        let Some(fid) = fid else { continue };
        let lit = 0.35 + 0.65 * n.dot(light).abs();
        let base: [f32; 3] = match role.get(*fid as usize) {
            Some(2) => [235.0, 70.0, 60.0],
            Some(1) => [190.0, 190.0, 195.0],
            // Outside the crop M: drawn pale, so the crop reads against the complete shape.
            _ => [225.0, 232.0, 245.0],
        };
        let px = base.map(|c| (c * lit).clamp(0.0, 255.0) as u8);
        let (x, y) = ((i as u32) % PANE, (i as u32) / PANE);
        img.put_pixel(x, y, Rgb(px));
    }
    Ok(img)
}

/// A text histogram as a markdown table: bins of `width` from 0, up to `max`.
fn histogram(values: &[usize], width: usize, max: usize) -> String {
    let bins = max.div_ceil(width).max(1);
    let mut counts = vec![0usize; bins];
    for &v in values {
        counts[(v / width).min(bins - 1)] += 1;
    }
    let peak = counts.iter().copied().max().unwrap_or(0).max(1);
    let mut out = String::from("| range | count | |\n| --- | ---: | --- |\n");
    for (i, &c) in counts.iter().enumerate() {
        let lo = i * width;
        let hi = if i + 1 == bins {
            "+".to_string()
        } else {
            format!("-{}", lo + width - 1)
        };
        let bar = "#".repeat((c * 40).div_ceil(peak).min(40) * usize::from(c > 0));
        let _ = writeln!(out, "| {lo}{hi} | {c} | `{bar}` |");
    }
    out
}

fn median(values: &[usize]) -> usize {
    let mut v = values.to_vec();
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

fn card_markdown(
    config: &CardConfig,
    stats: &[(Split, SplitStats)],
    examples: &[EditSample],
) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Dataset card: the procedural MeshPad corpus\n\n\
         Generated by `meshpad dataset --card --count {n} --seed {seed} --out data/` \
         ({n} samples per split, dataset seed {seed}, scratch fraction {sf}, sketch \
         augmentation {aug}). Regenerate it with the same command after changing the \
         generator; every number and the picture below come from that run.\n",
        n = config.count_per_split,
        seed = config.seed,
        sf = config.sample.scratch_fraction,
        aug = if config.sample.augment { "on" } else { "off" },
    );
    md.push_str(
        "## What a sample is\n\n\
         One editing sample of the MeshPad paper (Sec. 3.4, appendix B), built by \
         `meshpad_data::sample::build_sample(split, seed, index, &config)`:\n\n\
         - a complete procedural low-poly shape `M_c` (category round-robin over the index, shape \
           seed drawn inside the split's seed range), scaled per axis by a factor in [0.9, 1.1], \
           normalised to the unit cube and quantized on the 128 grid;\n\
         - a random view: azimuth in [-90, 90] deg, elevation in [0, 60] deg;\n\
         - with probability `scratch_fraction`, generation from scratch: `M_k` empty, `M = M_r = M_c`;\n\
         - otherwise two volumes `L_a`, `L_b` (axis, one of four region forms, `a` in [0.2, 0.8], \
           `b` in [0.4, 0.6], `c` in [0.1, 0.4] on the unit bounding box), `M = crop(M_c, L_a u L_b)`, \
           `M_k = crop(M_c, L_a)`, `M_r = M \\ M_k`; `L_b` becomes all of space when it nests in \
           `L_a`, when `M_r` would be empty, or when `M`'s silhouette covers more than 95% of \
           `M_c`'s in the view;\n\
         - the sketch of `M` (Canny on depth and normals, 128x128), split by the 1-pixel dilated \
           visibility mask of `M_r` into `I_k` and `I_r`, then augmented;\n\
         - tokens of `M_k`, `M_r` and `M` (AMT, layout `amt-v1`) and one deletion label per token \
           of `M` (1 on vertices of `M_r` faces, 0 on other vertices, 2 on `&`).\n\n\
         Samples are redrawn (new volumes, then a new shape) until `M_r` is non-empty, the \
         addition sequence (kept + generated + 2) and the deletion sequence (`M` + 2) fit in 2048 \
         tokens. Splits never share a shape: disjoint seed ranges and held-out key-parameter \
         bands per category (see `data/src/shapes/mod.rs`); test-novel holds the one structural \
         variant per category that no other split has (`data/src/shapes/novel.rs`). The shard format is data/SHARDS.md.\n\n",
    );
    md.push_str("## Counts per split and category\n\n| category |");
    for (split, _) in stats {
        let _ = write!(md, " {} |", split.name());
    }
    md.push_str("\n| --- |");
    for _ in stats {
        md.push_str(" ---: |");
    }
    md.push('\n');
    for c in Category::ALL {
        let _ = write!(md, "| {} |", c.name());
        for (_, s) in stats {
            let _ = write!(
                md,
                " {} |",
                s.per_category.get(c.name()).copied().unwrap_or(0)
            );
        }
        md.push('\n');
    }
    md.push_str("| **all** |");
    for (_, s) in stats {
        let _ = write!(md, " **{}** |", s.count);
    }
    md.push_str("\n| drawn from scratch (`M = M_c`) |");
    for (_, s) in stats {
        let _ = write!(md, " {} |", s.drawn_scratch);
    }
    md.push_str("\n| `M_k` empty (`scratch` = 1) |");
    for (_, s) in stats {
        let _ = write!(md, " {} |", s.scratch);
    }
    md.push_str("\n\n");
    let _ = writeln!(
        md,
        "| split | median faces of `M_c` | max faces of `M_c` | median `M_r` faces | median addition tokens | max addition tokens | median deletion tokens |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for (split, s) in stats {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            split.name(),
            median(&s.complete_faces),
            s.complete_faces.iter().max().copied().unwrap_or(0),
            median(&s.edited_faces),
            median(&s.addition_tokens),
            s.addition_tokens.iter().max().copied().unwrap_or(0),
            median(&s.deletion_tokens),
        );
    }
    let all = |f: fn(&SplitStats) -> &Vec<usize>| -> Vec<usize> {
        stats
            .iter()
            .flat_map(|(_, s)| f(s).iter().copied())
            .collect()
    };
    let _ = writeln!(
        md,
        "\n## Face-count histogram (complete meshes `M_c`, all splits)\n\n{}",
        histogram(&all(|s| &s.complete_faces), 50, 800)
    );
    let _ = writeln!(
        md,
        "## Tokens per sample (addition sequence: kept + bos + generated + eos, all splits)\n\n{}",
        histogram(&all(|s| &s.addition_tokens), 128, 2048)
    );
    let _ = writeln!(
        md,
        "## Tokens per sample (deletion sequence: bos + `M` + eos, all splits)\n\n{}",
        histogram(&all(|s| &s.deletion_tokens), 128, 2048)
    );
    md.push_str(
        "## Examples\n\n![examples](card.png)\n\n\
         Training-split samples, left to right and top to bottom. Each cell: the complete mesh \
         `M_c` in the sample's view, with `M_k` grey, `M_r` red and faces outside the crop `M` \
         pale blue; next to it the (augmented) sketch of `M` with `I_k` black and `I_r` red.\n\n\
         | cell | category | task | `M_c` faces | `M_k` faces | `M_r` faces | view (az, el) |\n\
         | ---: | --- | --- | ---: | ---: | ---: | --- |\n",
    );
    for (i, s) in examples.iter().enumerate() {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {:.0}, {:.0} |",
            i + 1,
            s.category.name(),
            if s.is_scratch() {
                "from scratch"
            } else {
                "edit"
            },
            s.complete.faces().len(),
            s.kept.faces().len(),
            s.edited.faces().len(),
            s.azimuth_deg,
            s.elevation_deg
        );
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_every_value_once_and_clamps_the_tail() {
        let h = histogram(&[0, 49, 50, 799, 5000], 50, 800);
        assert!(h.contains("| 0-49 | 2 |"), "{h}");
        assert!(h.contains("| 50-99 | 1 |"), "{h}");
        assert!(h.contains("| 750+ | 2 |"), "{h}");
    }

    #[test]
    fn median_of_empty_is_zero() {
        assert_eq!(median(&[]), 0);
        assert_eq!(median(&[3, 1, 2]), 2);
    }
}

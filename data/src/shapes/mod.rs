//! Procedural, artist-style low-poly meshes: the corpus that replaces ShapeNet here.
//!
//! [`generate`] builds one mesh of a [`Category`] from a seed. Each category has many
//! *structural* variants (a chair with or without arms, with a slatted, railed, spindle or solid
//! back, on four legs, a pedestal or sled runners; a house with a gable, hip, pyramid, gambrel,
//! shed or flat roof, a chimney, a porch ...), not only different sizes. Shapes are assembled
//! from the low-poly primitives of `primitives.rs` (boxes, bevelled boxes, prisms, lathes with 4
//! to 12 sides, cones, frusta, icospheres, swept tubes). Vertices are shared inside a part, where
//! an artist welds (a bevel ring, a chair's seat and back extruded from one L profile, a bottle's
//! body and neck), and parts stay separate components where an artist leaves them (legs, handles,
//! wheels). Every triangle is wound counter-clockwise seen from outside.
//!
//! Conventions: Y is up, +Z is the object's front, X its right; units are roughly metres (the
//! tokenizer normalises every mesh to its bounding box anyway). Every output has fewer than
//! [`MAX_FACES`] faces; most have 40 to 400, with a median of about 100 to 200 per category.
//!
//! # Splits
//!
//! Train, validation and test never share a shape, for two independent reasons:
//!
//! 1. **Seed ranges.** [`seed_range`] gives each split a disjoint range (train `0..2^48`,
//!    validation `2^48..2^48 + 2^32`, test `2^49..2^49 + 2^32`); [`generate`] refuses a seed
//!    outside its split's range.
//! 2. **Held-out parameter bands.** Every category draws one prominent proportion, its *key
//!    parameter* (a chair's back height, a table's height, a car's roof-to-length ratio, a
//!    house's wall-height-to-width ratio, a rocket's diameter-to-length ratio ...), through a
//!    unit position `t` in `[0, 1)` mapped linearly onto the category's range. Validation
//!    shapes take `t` only in `[0.3, 0.4)`, test shapes only in `[0.7, 0.8)`, training shapes
//!    only in `[0, 0.25) ∪ [0.45, 0.65) ∪ [0.85, 1)`: a guard of 0.05 on each side of a
//!    held-out band keeps a training shape at least 5% of the key range away from every
//!    held-out one, a difference that survives the tokenizer's 128-bin quantization. Two
//!    shapes from different splits therefore differ in that proportion, whatever their seeds,
//!    and val/test measure interpolation to proportions the training set never saw. Key
//!    parameters are chosen as proportions that move normalised coordinates (the tokenizer
//!    rescales every mesh to its longest side, so an absolute size would cancel out).
//!
//! [`GeneratedShape::key_unit`] reports `t`, so the property can be checked.
//!
//! A fourth split, [`Split::TestNovel`], measures structural generalisation: every category
//! holds out one structural variant ([`novel::HELD_OUT`]: a composition of parts, a part
//! count or a profile) that train, validation and test never produce and the novel split
//! always does. It draws its key parameter from the test band, so the two test splits differ
//! only in structure, and it has its own seed range.
//!
//! # Determinism
//!
//! All choices come from ChaCha8 seeded by the category and the seed, never from a thread or OS
//! generator: the same `(category, seed, split)` gives the same mesh, bit for bit, everywhere.
//!
//! ```
//! use meshpad_data::shapes::{generate, seed_range, Category, Split};
//!
//! let seed = seed_range(Split::Train).start + 42;
//! let chair = generate(Category::Chair, seed, Split::Train)?;
//! assert!(chair.faces().len() < meshpad_data::shapes::MAX_FACES);
//! # Ok::<(), meshpad_data::shapes::ShapeError>(())
//! ```

mod furniture;
mod household;
pub mod novel;
mod primitives;
mod sampler;
mod scenery;
mod vehicles;

use std::fmt;
use std::ops::Range;
use std::str::FromStr;

use meshpad_mesh::{Mesh, MeshError, QuantizedMesh};

use primitives::MeshBuilder;
use sampler::Sampler;

/// Every generated mesh has strictly fewer faces than this (the paper's ShapeNet filter).
pub const MAX_FACES: usize = 768;

/// A shape category of the procedural corpus.
///
/// The order of [`Category::ALL`] is stable: shard manifests store a category as its index.
/// New categories are only ever appended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Category {
    /// Chairs: arms, back styles, leg styles, cushions.
    Chair,
    /// Tables: rectangular, round, oval or square tops on legs, trestles or a pedestal.
    Table,
    /// Stools: round or square seats, three or four legs, rungs, bar-stool pedestals.
    Stool,
    /// Benches: solid or slatted seats, slab, leg or A-frame supports, optional back.
    Bench,
    /// Shelves and bookcases: panels or open frames, back panels, books, leaning ladders.
    Shelf,
    /// Cabinets: doors, drawer stacks, plinths or legs, wardrobes to nightstands.
    Cabinet,
    /// Beds: frames, mattresses, head- and footboards, pillows, canopies.
    Bed,
    /// Sofas: one to three seats, arm styles, welded or separate backs, chaises.
    Sofa,
    /// Lamps: floor, table and desk lamps with various bases and shades.
    Lamp,
    /// Airplanes: wing plans and mounts, tail layouts, jet or propeller engines.
    Airplane,
    /// Cars: sedan, hatchback, wagon, pickup, van, SUV and coupe bodies on low-sided wheels.
    Car,
    /// Rockets: stages, nose shapes, fins, nozzles, boosters.
    Rocket,
    /// Mugs and cups: body profiles with a cavity, handle shapes, saucers.
    Mug,
    /// Bottles: wine, beer, jug, flask and potion profiles, caps.
    Bottle,
    /// Houses: footprints, six roof types, chimneys, porches, windows.
    House,
    /// Towers: castle towers, lighthouses, watchtowers, stepped high-rises, pagodas, spires.
    Tower,
    /// Trees: conifers, round-crowned and palm trees.
    Tree,
}

impl Category {
    /// All categories, in their stable order.
    pub const ALL: &'static [Category] = &[
        Category::Chair,
        Category::Table,
        Category::Stool,
        Category::Bench,
        Category::Shelf,
        Category::Cabinet,
        Category::Bed,
        Category::Sofa,
        Category::Lamp,
        Category::Airplane,
        Category::Car,
        Category::Rocket,
        Category::Mug,
        Category::Bottle,
        Category::House,
        Category::Tower,
        Category::Tree,
    ];

    /// The lower-case name (`"chair"`), as used on the command line and in manifests.
    pub fn name(self) -> &'static str {
        match self {
            Category::Chair => "chair",
            Category::Table => "table",
            Category::Stool => "stool",
            Category::Bench => "bench",
            Category::Shelf => "shelf",
            Category::Cabinet => "cabinet",
            Category::Bed => "bed",
            Category::Sofa => "sofa",
            Category::Lamp => "lamp",
            Category::Airplane => "airplane",
            Category::Car => "car",
            Category::Rocket => "rocket",
            Category::Mug => "mug",
            Category::Bottle => "bottle",
            Category::House => "house",
            Category::Tower => "tower",
            Category::Tree => "tree",
        }
    }

    /// The position in [`Category::ALL`].
    pub fn index(self) -> usize {
        // ALL lists every variant in declaration order.
        self as usize
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Category {
    type Err = ShapeError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let wanted = s.trim();
        Category::ALL
            .iter()
            .copied()
            .find(|c| c.name().eq_ignore_ascii_case(wanted))
            .ok_or_else(|| ShapeError::UnknownCategory { name: s.to_owned() })
    }
}

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Split {
    /// Training shapes.
    Train,
    /// Validation shapes.
    Val,
    /// Test shapes.
    Test,
    /// Test shapes of the structural variants no other split produces ([`novel`]).
    TestNovel,
}

impl Split {
    /// All splits.
    pub const ALL: &'static [Split] = &[Split::Train, Split::Val, Split::Test, Split::TestNovel];

    /// The lower-case name: `"train"`, `"val"`, `"test"` or `"test-novel"`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
            Split::TestNovel => "test-novel",
        }
    }

    /// The split whose key-parameter band this split draws from: its own, except for
    /// [`Split::TestNovel`], which shares [`Split::Test`]'s.
    pub fn key_band(self) -> Split {
        match self {
            Split::TestNovel => Split::Test,
            other => other,
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Split {
    type Err = ShapeError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "train" => Ok(Split::Train),
            "val" | "validation" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            "test-novel" | "test_novel" => Ok(Split::TestNovel),
            _ => Err(ShapeError::UnknownSplit { name: s.to_owned() }),
        }
    }
}

/// Identifies one shape of the corpus within a split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ShapeSpec {
    /// The category.
    pub category: Category,
    /// The seed, inside [`seed_range`] of the split it is generated for.
    pub seed: u64,
}

impl ShapeSpec {
    /// Generates this shape's mesh; see [`generate`].
    pub fn generate(&self, split: Split) -> Result<Mesh, ShapeError> {
        generate(self.category, self.seed, split)
    }
}

/// A generated mesh with the choices that produced it.
#[derive(Debug, Clone)]
pub struct GeneratedShape {
    /// The mesh.
    pub mesh: Mesh,
    /// The structural variant choices, in the order they were made (`"arms"`, `"slat_back"`,
    /// `"pedestal"` ...): for variety checks and dataset statistics.
    pub tags: Vec<&'static str>,
    /// The key parameter's position `t` on the unit interval (see the module docs on splits).
    pub key_unit: f32,
}

/// Errors of the shape generator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ShapeError {
    /// The seed lies outside the split's seed range, so the shape could leak across splits.
    #[error("seed {seed} is outside the {split} seed range {range:?}")]
    SeedOutsideSplit {
        /// The seed given.
        seed: u64,
        /// The split asked for.
        split: Split,
        /// The split's seed range.
        range: Range<u64>,
    },
    /// A generator produced too many faces (a bug in this crate, reported rather than hidden).
    #[error("{category} seed {seed} produced {faces} faces, the limit is below {MAX_FACES}")]
    TooManyFaces {
        /// The category.
        category: Category,
        /// The seed.
        seed: u64,
        /// The face count produced.
        faces: usize,
    },
    /// No redraw of the seed landed on the split's side of the held-out variants ([`novel`]).
    #[error("{category} seed {seed}: no draw in {attempts} fits the {split} split's structural variants")]
    NoVariant {
        /// The category.
        category: Category,
        /// The seed.
        seed: u64,
        /// The split asked for.
        split: Split,
        /// Draws tried.
        attempts: u32,
    },
    /// A generator produced nothing (a bug in this crate, reported rather than hidden).
    #[error("{category} seed {seed} produced an empty mesh")]
    Empty {
        /// The category.
        category: Category,
        /// The seed.
        seed: u64,
    },
    /// The mesh core rejected the generated geometry.
    #[error("invalid generated mesh: {0}")]
    Mesh(#[from] MeshError),
    /// A category name that is not in [`Category::ALL`].
    #[error("unknown shape category {name:?}")]
    UnknownCategory {
        /// The name given.
        name: String,
    },
    /// A split name other than train, val, test or test-novel.
    #[error("unknown split {name:?} (expected train, val, test or test-novel)")]
    UnknownSplit {
        /// The name given.
        name: String,
    },
}

/// The seeds of a split; the ranges of different splits are disjoint.
pub fn seed_range(split: Split) -> Range<u64> {
    const TRAIN_END: u64 = 1 << 48;
    const VAL_START: u64 = 1 << 48;
    const TEST_START: u64 = 1 << 49;
    const HELD_OUT_LEN: u64 = 1 << 32;
    const NOVEL_START: u64 = TEST_START + HELD_OUT_LEN;
    match split {
        Split::Train => 0..TRAIN_END,
        Split::Val => VAL_START..VAL_START + HELD_OUT_LEN,
        Split::Test => TEST_START..TEST_START + HELD_OUT_LEN,
        Split::TestNovel => NOVEL_START..NOVEL_START + HELD_OUT_LEN,
    }
}

/// Draws of one seed tried before [`ShapeError::NoVariant`]. The rarest held-out variant
/// comes up in about one draw in 30, so failing is a chance below 1e-14.
const VARIANT_ATTEMPTS: u32 = 1024;

/// The split whose key-parameter band contains the unit position `key_unit` (see the module
/// docs): lets callers check that a shape's [`GeneratedShape::key_unit`] belongs to its split.
pub fn split_of_key_unit(key_unit: f32) -> Split {
    sampler::split_of_unit(key_unit)
}

/// Generates the mesh of `category` for `seed` in `split`.
///
/// Fails when the seed is outside [`seed_range`] of the split; the other errors would be bugs of
/// this crate and are returned rather than hidden.
pub fn generate(category: Category, seed: u64, split: Split) -> Result<Mesh, ShapeError> {
    generate_shape(category, seed, split).map(|s| s.mesh)
}

/// Like [`generate`], also returning the structural choices and the key parameter.
pub fn generate_shape(
    category: Category,
    seed: u64,
    split: Split,
) -> Result<GeneratedShape, ShapeError> {
    let range = seed_range(split);
    if !range.contains(&seed) {
        return Err(ShapeError::SeedOutsideSplit { seed, split, range });
    }
    let want_novel = split == Split::TestNovel;
    let Some((attempt, first)) = (0..VARIANT_ATTEMPTS).find_map(|attempt| {
        let (first, s) = build(category, seed, split, attempt, MeshBuilder::new());
        (novel::is_novel(category, s.tags()) == want_novel).then_some((attempt, first))
    }) else {
        return Err(ShapeError::NoVariant {
            category,
            seed,
            split,
            attempts: VARIANT_ATTEMPTS,
        });
    };
    // Two passes: the first measures the shape's size, the second builds it with features of at
    // least two grid bins, so nothing collapses on the tokenizer's 128-bin grid. Both passes
    // draw the same stream, so the choices are the same.
    let min_feature = first.extent() * MIN_FEATURE_BINS / QuantizedMesh::BINS as f32;
    let (b, s) = build(
        category,
        seed,
        split,
        attempt,
        MeshBuilder::with_min_feature(min_feature),
    );
    let faces = b.face_count();
    if faces == 0 {
        return Err(ShapeError::Empty { category, seed });
    }
    if faces >= MAX_FACES {
        return Err(ShapeError::TooManyFaces {
            category,
            seed,
            faces,
        });
    }
    // Every generator draws its key parameter; a missing one would be a generator bug, and the
    // split's band centre keeps the reported value inside the split regardless.
    let key_unit = s
        .key_unit()
        .unwrap_or_else(|| sampler::split_unit(split, 0.5));
    let tags = s.into_tags();
    let mesh = Mesh::new(b.positions, b.faces)?;
    Ok(GeneratedShape {
        mesh,
        tags,
        key_unit,
    })
}

/// Thinnest feature, in bins of the normalised 128-bin grid.
const MIN_FEATURE_BINS: f32 = 2.0;

/// Runs the category's generator into `b`, drawing from the seed's stream number `attempt`.
fn build(
    category: Category,
    seed: u64,
    split: Split,
    attempt: u32,
    mut b: MeshBuilder,
) -> (MeshBuilder, Sampler) {
    let mut s = Sampler::new(category, seed, split, attempt);
    match category {
        Category::Chair => furniture::chair(&mut s, &mut b),
        Category::Table => furniture::table(&mut s, &mut b),
        Category::Stool => furniture::stool(&mut s, &mut b),
        Category::Bench => furniture::bench(&mut s, &mut b),
        Category::Shelf => furniture::shelf(&mut s, &mut b),
        Category::Cabinet => furniture::cabinet(&mut s, &mut b),
        Category::Bed => furniture::bed(&mut s, &mut b),
        Category::Sofa => furniture::sofa(&mut s, &mut b),
        Category::Lamp => household::lamp(&mut s, &mut b),
        Category::Mug => household::mug(&mut s, &mut b),
        Category::Bottle => household::bottle(&mut s, &mut b),
        Category::Airplane => vehicles::airplane(&mut s, &mut b),
        Category::Car => vehicles::car(&mut s, &mut b),
        Category::Rocket => vehicles::rocket(&mut s, &mut b),
        Category::House => scenery::house(&mut s, &mut b),
        Category::Tower => scenery::tower(&mut s, &mut b),
        Category::Tree => scenery::tree(&mut s, &mut b),
    }
    (b, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for (i, &c) in Category::ALL.iter().enumerate() {
            assert_eq!(c.index(), i);
            assert_eq!(c.name().parse::<Category>(), Ok(c));
            assert_eq!(c.to_string().to_uppercase().parse::<Category>(), Ok(c));
        }
        for &s in Split::ALL {
            assert_eq!(s.name().parse::<Split>(), Ok(s));
        }
        assert!(matches!(
            "sofa-bed".parse::<Category>(),
            Err(ShapeError::UnknownCategory { .. })
        ));
        assert!(matches!(
            "dev".parse::<Split>(),
            Err(ShapeError::UnknownSplit { .. })
        ));
    }

    #[test]
    fn seed_outside_split_is_refused() {
        let val = seed_range(Split::Val).start;
        let err = generate(Category::Chair, val, Split::Train).unwrap_err();
        assert!(matches!(err, ShapeError::SeedOutsideSplit { .. }));
        assert!(generate(Category::Chair, val, Split::Val).is_ok());
        assert!(generate(Category::Chair, u64::MAX, Split::Test).is_err());
    }

    #[test]
    fn seed_ranges_are_disjoint() {
        for (i, &a) in Split::ALL.iter().enumerate() {
            for &b in &Split::ALL[i + 1..] {
                let (ra, rb) = (seed_range(a), seed_range(b));
                assert!(
                    ra.end <= rb.start || rb.end <= ra.start,
                    "{a} and {b} overlap"
                );
            }
        }
    }

    #[test]
    fn key_parameter_lies_in_the_split_band() {
        for &c in Category::ALL {
            for &split in Split::ALL {
                let start = seed_range(split).start;
                for seed in start..start + 20 {
                    let shape = generate_shape(c, seed, split).unwrap();
                    assert_eq!(
                        sampler::split_of_unit(shape.key_unit),
                        split.key_band(),
                        "{c} {seed}"
                    );
                }
            }
        }
    }
}

//! Properties of the procedural shape corpus: validity, face limits, determinism, structural
//! variety and split disjointness, over many seeds of every category.

use std::collections::{BTreeSet, HashMap, HashSet};

use meshpad_data::shapes::novel::{held_out, is_novel};
use meshpad_data::shapes::{
    generate, generate_shape, seed_range, split_of_key_unit, Category, ShapeError, ShapeSpec,
    Split, MAX_FACES,
};
use meshpad_mesh::{Mesh, QuantizedMesh};

const SEEDS_PER_SPLIT: u64 = 200;

fn seeds(split: Split) -> std::ops::Range<u64> {
    let start = seed_range(split).start;
    start..start + SEEDS_PER_SPLIT
}

/// Counts of directed edges: in a closed, consistently wound component every directed edge has
/// its reverse. Returns the fraction of directed edges without a reverse twin.
fn unmatched_edge_fraction(mesh: &Mesh) -> f64 {
    let mut directed: HashSet<(u32, u32)> = HashSet::new();
    for f in mesh.faces() {
        for k in 0..3 {
            directed.insert((f[k], f[(k + 1) % 3]));
        }
    }
    let unmatched = directed
        .iter()
        .filter(|&&(a, b)| !directed.contains(&(b, a)))
        .count();
    unmatched as f64 / directed.len().max(1) as f64
}

fn signed_volume(mesh: &Mesh) -> f64 {
    let v = mesh.vertices();
    mesh.faces()
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| v[i as usize].as_dvec3());
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

#[test]
fn every_category_gives_valid_meshes_under_the_face_limit() {
    for &category in Category::ALL {
        for &split in Split::ALL {
            for seed in seeds(split) {
                let mesh = generate(category, seed, split)
                    .unwrap_or_else(|e| panic!("{category} {split} {seed}: {e}"));
                let faces = mesh.faces().len();
                assert!(
                    faces > 0 && faces < MAX_FACES,
                    "{category} {seed}: {faces} faces"
                );
                // Closed parts with outward winding: no open edges and a positive volume.
                let open = unmatched_edge_fraction(&mesh);
                assert!(open == 0.0, "{category} {seed}: {open} of edges unmatched");
                assert!(
                    signed_volume(&mesh) > 0.0,
                    "{category} {seed}: inward winding"
                );
                let q = QuantizedMesh::from_mesh(&mesh);
                assert!(!q.is_empty(), "{category} {seed}: empty after quantization");
                // Parts are sized for the 128-bin grid: quantization keeps most faces.
                let kept = q.faces().len() as f64 / faces as f64;
                assert!(
                    kept > 0.75,
                    "{category} {seed}: quantization kept only {kept:.2}"
                );
            }
        }
    }
}

#[test]
fn generation_is_deterministic() {
    for &category in Category::ALL {
        for seed in seeds(Split::Train).take(20) {
            let a = generate_shape(category, seed, Split::Train).unwrap();
            let b = generate_shape(category, seed, Split::Train).unwrap();
            assert_eq!(a.mesh, b.mesh, "{category} {seed}");
            assert_eq!(a.tags, b.tags);
            assert_eq!(a.key_unit.to_bits(), b.key_unit.to_bits());
            let spec = ShapeSpec { category, seed };
            assert_eq!(spec.generate(Split::Train).unwrap(), a.mesh);
        }
    }
}

#[test]
fn every_category_has_structural_variety() {
    for &category in Category::ALL {
        let mut face_counts = BTreeSet::new();
        let mut variants = BTreeSet::new();
        let mut tags = BTreeSet::new();
        for seed in seeds(Split::Train) {
            let shape = generate_shape(category, seed, Split::Train).unwrap();
            face_counts.insert(shape.mesh.faces().len());
            tags.extend(shape.tags.iter().copied());
            variants.insert(shape.tags.join("+"));
        }
        assert!(
            face_counts.len() >= 15,
            "{category}: only {} face counts",
            face_counts.len()
        );
        assert!(
            tags.len() >= 6,
            "{category}: only {} structural tags: {tags:?}",
            tags.len()
        );
        assert!(
            variants.len() >= 20,
            "{category}: only {} variant combinations",
            variants.len()
        );
    }
}

#[test]
fn face_counts_suit_training() {
    // Most shapes in 40..400 faces and a per-category median in the compact range the
    // CPU training budget wants.
    let mut all = Vec::new();
    for &category in Category::ALL {
        let mut faces: Vec<usize> = seeds(Split::Train)
            .map(|seed| {
                generate(category, seed, Split::Train)
                    .unwrap()
                    .faces()
                    .len()
            })
            .collect();
        faces.sort_unstable();
        let median = faces[faces.len() / 2];
        assert!(
            (40..=320).contains(&median),
            "{category}: median {median} faces"
        );
        all.extend(faces);
    }
    let in_range = all.iter().filter(|&&f| (40..=400).contains(&f)).count();
    assert!(
        in_range * 10 >= all.len() * 9,
        "only {in_range} of {} in 40..=400",
        all.len()
    );
}

#[test]
fn splits_never_share_a_shape() {
    // Disjoint seed ranges...
    for (i, &a) in Split::ALL.iter().enumerate() {
        for &b in &Split::ALL[i + 1..] {
            let (ra, rb) = (seed_range(a), seed_range(b));
            assert!(ra.end <= rb.start || rb.end <= ra.start);
        }
    }
    // ...and held-out key-parameter bands, so no mesh appears in two splits.
    for &category in Category::ALL {
        let mut owner: HashMap<Vec<[u8; 3]>, Split> = HashMap::new();
        for &split in Split::ALL {
            for seed in seeds(split).take(100) {
                let shape = generate_shape(category, seed, split).unwrap();
                assert_eq!(
                    split_of_key_unit(shape.key_unit),
                    split.key_band(),
                    "{category} {seed}"
                );
                let q = QuantizedMesh::from_mesh(&shape.mesh);
                if let Some(&other) = owner.get(q.vertices()) {
                    assert_eq!(
                        other, split,
                        "{category} {seed}: same shape in {other} and {split}"
                    );
                }
                owner.insert(q.vertices().to_vec(), split);
            }
        }
    }
}

#[test]
fn seeds_outside_the_split_are_refused() {
    let test_seed = seed_range(Split::Test).start;
    for &split in &[Split::Train, Split::Val] {
        let err = generate(Category::House, test_seed, split).unwrap_err();
        assert!(matches!(err, ShapeError::SeedOutsideSplit { .. }), "{err}");
    }
}

#[test]
fn seeds_give_distinct_shapes() {
    for &category in Category::ALL {
        let distinct: HashSet<Vec<[u8; 3]>> = seeds(Split::Train)
            .take(100)
            .map(|seed| {
                QuantizedMesh::from_mesh(&generate(category, seed, Split::Train).unwrap())
                    .vertices()
                    .to_vec()
            })
            .collect();
        assert!(
            distinct.len() >= 95,
            "{category}: only {} distinct of 100",
            distinct.len()
        );
    }
}

#[test]
fn held_out_variants_appear_only_in_the_novel_split() {
    for &category in Category::ALL {
        let variant = held_out(category).unwrap_or_else(|| panic!("{category}: no variant"));
        for split in [Split::Train, Split::Val, Split::Test] {
            let seeds = if split == Split::Train { 400 } else { 100 };
            let start = seed_range(split).start;
            for seed in start..start + seeds {
                let shape = generate_shape(category, seed, split).unwrap();
                assert!(
                    !is_novel(category, &shape.tags),
                    "{category} {split} {seed} has {:?}: {:?}",
                    variant.tags,
                    shape.tags
                );
            }
        }
        for seed in seeds(Split::TestNovel).take(100) {
            let shape = generate_shape(category, seed, Split::TestNovel).unwrap();
            assert!(
                variant.matches(&shape.tags),
                "{category} test-novel {seed} lacks {:?}: {:?}",
                variant.tags,
                shape.tags
            );
        }
    }
}

#[test]
fn samples_carry_their_split_side_of_the_held_out_variants() {
    use meshpad_data::sample::{build_sample, SampleConfig};
    let config = SampleConfig {
        scratch_fraction: 1.0,
        augment: false,
        ..SampleConfig::default()
    };
    let per_category = Category::ALL.len() as u64;
    for (split, count) in [
        (Split::Train, 8 * per_category),
        (Split::TestNovel, 2 * per_category),
    ] {
        for index in 0..count {
            let sample = build_sample(split, 1, index, &config).unwrap();
            let shape = generate_shape(sample.category, sample.shape_seed, split).unwrap();
            assert_eq!(
                is_novel(sample.category, &shape.tags),
                split == Split::TestNovel,
                "{split} sample {index} ({}): {:?}",
                sample.category,
                shape.tags
            );
        }
    }
}

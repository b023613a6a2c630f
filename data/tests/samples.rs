//! Editing samples: the volume and crop rules on real shapes, deletion labels, lengths,
//! determinism and split disjointness.

use std::collections::HashSet;

use meshpad_data::sample::{build_sample, EditSample, SampleConfig};
use meshpad_data::shapes::{seed_range, Category, Split};
use meshpad_data::shard::{LABEL_DELETE, LABEL_KEEP, LABEL_SPLIT};
use meshpad_data::volume::{UnitBox, VolumePair};
use meshpad_mesh::tokenizer::{COORD_OFFSET, SPLIT};
use meshpad_mesh::QuantizedMesh;
use proptest::prelude::*;

fn config() -> SampleConfig {
    SampleConfig::default()
}

/// Faces as sorted position triples, comparable across differently indexed meshes.
fn face_keys(m: &QuantizedMesh) -> HashSet<[[u8; 3]; 3]> {
    m.faces()
        .iter()
        .map(|f| {
            let mut k = f.map(|i| m.vertices()[i as usize]);
            k.sort_unstable();
            k
        })
        .collect()
}

/// Whether a face of `M_c` (as positions) has a vertex inside the volume test `inside`.
fn any_vertex(unit: &UnitBox, face: &[[u8; 3]; 3], inside: impl Fn(glam::Vec3) -> bool) -> bool {
    face.iter()
        .any(|&q| inside(unit.to_unit(meshpad_mesh::dequantize(q))))
}

/// Checks every rule of Sec. 3.4 / appendix B that can be checked from the sample alone.
fn check_rules(s: &EditSample) -> Result<(), TestCaseError> {
    let complete = face_keys(&s.complete);
    let mesh = face_keys(&s.mesh);
    let kept = face_keys(&s.kept);
    let edited = face_keys(&s.edited);
    prop_assert!(!edited.is_empty(), "M_r must never be empty");
    prop_assert!(kept.is_disjoint(&edited), "M_k and M_r must be disjoint");
    let union: HashSet<_> = kept.union(&edited).copied().collect();
    prop_assert_eq!(&union, &mesh, "M = M_k u M_r");
    prop_assert!(mesh.is_subset(&complete), "M is a crop of M_c");
    let unit = UnitBox::of_points(
        (0..s.complete.vertices().len() as u32).map(|i| s.complete.vertex_position(i)),
    )
    .ok_or_else(|| TestCaseError::fail("no bounding box"))?;
    let v = s.volumes;
    for f in &complete {
        // crop(M_c, L): a face is in M exactly when one of its vertices is in L.
        prop_assert_eq!(mesh.contains(f), any_vertex(&unit, f, |p| v.in_crop(p)));
        prop_assert_eq!(kept.contains(f), any_vertex(&unit, f, |p| v.in_kept(p)));
    }
    if s.volumes == VolumePair::SCRATCH {
        prop_assert!(s.kept.is_empty());
        prop_assert_eq!(&s.mesh, &s.complete);
    }
    prop_assert!(s.addition_len() <= 2048);
    prop_assert!(s.deletion_len() <= 2048);
    prop_assert_eq!(
        s.scale.min_element() >= 0.9 && s.scale.max_element() <= 1.1,
        true
    );
    prop_assert!((-90.0..=90.0).contains(&s.azimuth_deg));
    prop_assert!((0.0..=60.0).contains(&s.elevation_deg));
    Ok(())
}

/// Labels read straight off the token stream: `&` is 2, and a vertex's three tokens are 1
/// exactly when its position is a vertex of a face of `M_r`.
fn check_labels(s: &EditSample) -> Result<(), TestCaseError> {
    prop_assert_eq!(s.del_labels.len(), s.del_tokens.len());
    let edited_vertices: HashSet<[u8; 3]> = s
        .edited
        .faces()
        .iter()
        .flat_map(|f| f.map(|i| s.edited.vertices()[i as usize]))
        .collect();
    let mut i = 0;
    while i < s.del_tokens.len() {
        if s.del_tokens[i] == SPLIT {
            prop_assert_eq!(s.del_labels[i], LABEL_SPLIT);
            i += 1;
            continue;
        }
        prop_assert!(i + 3 <= s.del_tokens.len(), "a vertex is cut short");
        let q = [0, 1, 2].map(|k| (s.del_tokens[i + k] - COORD_OFFSET) as u8);
        let want = if edited_vertices.contains(&q) {
            LABEL_DELETE
        } else {
            LABEL_KEEP
        };
        for k in 0..3 {
            prop_assert_eq!(
                s.del_labels[i + k],
                want,
                "token {} of vertex {:?}",
                i + k,
                q
            );
        }
        i += 3;
    }
    // Every M_r vertex appears in M's sequence with label 1, and no kept-only vertex does.
    prop_assert!(s.del_labels.contains(&LABEL_DELETE));
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

    #[test]
    fn samples_follow_the_volume_and_crop_rules(index in 0u64..1_000_000, seed in 0u64..1000) {
        let s = build_sample(Split::Train, seed, index, &config())
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        check_rules(&s)?;
    }

    #[test]
    fn deletion_labels_mark_exactly_the_vertices_of_edited_faces(index in 0u64..1_000_000) {
        let s = build_sample(Split::Val, 3, index, &config())
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        check_labels(&s)?;
    }
}

#[test]
fn every_category_yields_valid_samples() {
    // Indices 0..n cover every category once (round-robin), across two dataset seeds.
    for seed in 0..2 {
        for index in 0..Category::ALL.len() as u64 {
            let s = build_sample(Split::Train, seed, index, &config()).expect("sample");
            assert_eq!(s.category, Category::ALL[index as usize]);
            check_rules(&s).expect("rules");
            check_labels(&s).expect("labels");
        }
    }
}

#[test]
fn the_same_triple_gives_the_same_sample() {
    let a = build_sample(Split::Test, 11, 5, &config()).expect("sample");
    let b = build_sample(Split::Test, 11, 5, &config()).expect("sample");
    assert_eq!(a, b);
    let c = build_sample(Split::Test, 11, 6, &config()).expect("sample");
    assert_ne!(a.to_record(), c.to_record());
}

#[test]
fn scratch_fraction_one_gives_only_complete_generation_tasks() {
    let cfg = SampleConfig {
        scratch_fraction: 1.0,
        ..config()
    };
    for index in 0..20 {
        let s = build_sample(Split::Train, 0, index, &cfg).expect("sample");
        assert!(s.is_scratch());
        assert_eq!(s.mesh, s.complete);
        assert_eq!(s.edited, s.complete);
        assert!(s.kept_tokens.is_empty());
        assert!(
            s.strokes.keep.is_empty(),
            "from scratch, every stroke is I_r"
        );
        assert!(!s.strokes.edit.is_empty());
        assert!(s.del_labels.iter().all(|&l| l != LABEL_KEEP));
    }
}

#[test]
fn the_default_scratch_fraction_is_about_thirty_percent() {
    let n = 200;
    let scratch = (0..n)
        .filter(|&i| {
            build_sample(Split::Train, 1, i, &config())
                .expect("sample")
                .volumes
                == VolumePair::SCRATCH
        })
        .count();
    // Binomial(200, 0.3): mean 60, sd 6.5; the seeds are fixed so this is deterministic.
    assert!(
        (35..=85).contains(&scratch),
        "{scratch} of {n} from scratch"
    );
}

#[test]
fn edit_samples_have_both_stroke_sets_most_of_the_time() {
    let mut both = 0;
    let mut edits = 0;
    for i in 0..60 {
        let s = build_sample(Split::Train, 2, i, &config()).expect("sample");
        if !s.is_scratch() {
            edits += 1;
            both += usize::from(!s.strokes.keep.is_empty() && !s.strokes.edit.is_empty());
        }
    }
    assert!(edits > 20);
    assert!(
        both * 10 >= edits * 8,
        "{both} of {edits} edits have both I_k and I_r"
    );
}

#[test]
fn splits_never_share_a_shape() {
    let mut seen: Vec<(HashSet<u64>, HashSet<QuantizedMesh>)> = Vec::new();
    for &split in Split::ALL {
        let mut seeds = HashSet::new();
        let mut meshes = HashSet::new();
        for i in 0..3 * Category::ALL.len() as u64 {
            let s = build_sample(split, 0, i, &config()).expect("sample");
            assert!(seed_range(split).contains(&s.shape_seed));
            seeds.insert(s.shape_seed);
            // Undo nothing: scale differs per sample, so compare the raw generated shape.
            let raw =
                meshpad_data::shapes::generate(s.category, s.shape_seed, split).expect("shape");
            meshes.insert(QuantizedMesh::from_mesh(&raw));
        }
        for (other_seeds, other_meshes) in &seen {
            assert!(seeds.is_disjoint(other_seeds));
            assert!(meshes.is_disjoint(other_meshes));
        }
        seen.push((seeds, meshes));
    }
}

#[test]
fn a_bad_config_is_an_error_not_a_panic() {
    let bad = SampleConfig {
        scratch_fraction: 1.5,
        ..config()
    };
    assert!(build_sample(Split::Train, 0, 0, &bad).is_err());
    let bad = SampleConfig {
        image_size: 100,
        ..config()
    };
    assert!(build_sample(Split::Train, 0, 0, &bad).is_err());
}

/// Part edits: `M = M_c`, `M_r` whole parts of it (a union of `Parts` of `M_c`), something kept,
/// and the erased parts visible in the sketch.
#[test]
fn part_edits_erase_whole_parts() {
    use meshpad_mesh::parts::Parts;
    let cfg = SampleConfig {
        scratch_fraction: 0.0,
        part_fraction: 1.0,
        augment: false,
        ..config()
    };
    let mut part_edits = 0;
    for i in 0..2 * Category::ALL.len() as u64 {
        let s = build_sample(Split::Train, 25, i, &cfg).expect("sample");
        assert!(!s.is_scratch(), "sample {i}: a part edit keeps something");
        if !s.part_edit {
            continue;
        }
        part_edits += 1;
        assert_eq!(s.mesh, s.complete, "sample {i}: a part edit does not crop");
        let edited = face_keys(&s.edited);
        let parts = Parts::of_faces(s.complete.faces());
        for faces in parts.faces_by_part() {
            let gone = faces
                .iter()
                .filter(|&&f| {
                    let mut k = s.complete.faces()[f].map(|v| s.complete.vertices()[v as usize]);
                    k.sort_unstable();
                    edited.contains(&k)
                })
                .count();
            assert!(
                gone == 0 || gone == faces.len(),
                "sample {i}: a part is erased in part"
            );
        }
        assert!(s.strokes.edit.count() > 0, "sample {i}: nothing to erase");
    }
    // Most shapes have several parts; a one-part shape falls back to a crop edit.
    assert!(part_edits >= Category::ALL.len(), "{part_edits} part edits");
}

/// Without part edits asked for, no sample is one (and the crop draws are the old ones).
#[test]
fn default_config_makes_no_part_edits() {
    for i in 0..8 {
        let s = build_sample(Split::Train, 25, i, &config()).expect("sample");
        assert!(!s.part_edit);
    }
}

//! Shard format 3: the deletion vertex features (`del_features`, data/SHARDS.md) of generated
//! samples, and the guarantee that adding them changed no earlier field of any sample.

use meshpad_data::dataset::{write_dataset, DatasetConfig};
use meshpad_data::sample::{build_sample, EditSample, SampleConfig};
use meshpad_data::shapes::Split;
use meshpad_data::shard::{read_shard, LABEL_DELETE, LABEL_KEEP, LABEL_SPLIT, VERTEX_FEATURES};
use meshpad_mesh::tokenizer::SPLIT;
use meshpad_sketch::{mesh_vertex_features, Camera};

/// FNV-1a 64, a hash that is stable across Rust versions (std's `DefaultHasher` is not).
fn fnv(hash: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *hash ^= u64::from(b);
        *hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
}

/// Fingerprint of every format 1 field of samples `0..n` of a dataset.
fn fingerprint(split: Split, seed: u64, n: u64) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325;
    for i in 0..n {
        let s = build_sample(split, seed, i, &SampleConfig::default()).expect("sample");
        for t in [&s.kept_tokens, &s.target_tokens, &s.del_tokens] {
            fnv(&mut h, &(t.len() as u64).to_le_bytes());
            for v in t.iter() {
                fnv(&mut h, &v.to_le_bytes());
            }
        }
        fnv(&mut h, &s.del_labels);
        fnv(&mut h, &s.strokes.keep.pack_bits());
        fnv(&mut h, &s.strokes.edit.pack_bits());
        fnv(&mut h, &s.shape_seed.to_le_bytes());
        fnv(&mut h, &s.azimuth_deg.to_le_bytes());
        fnv(&mut h, &s.elevation_deg.to_le_bytes());
    }
    h
}

#[test]
fn features_do_not_change_the_samples() {
    // Fingerprints of the fields that predate `del_features`: computing the features must not
    // draw from the sample's generator, so these move only when the corpus itself does (a shape with a
    // structural variant held out for the novel test split is redrawn).
    assert_eq!(fingerprint(Split::Train, 3, 12), 0xfdb7_bbf3_a6a6_9889);
    assert_eq!(fingerprint(Split::Val, 9, 12), 0xfeb1_43a2_caa2_02b0);
}

fn samples(n: u64, config: &SampleConfig) -> Vec<EditSample> {
    (0..n)
        .map(|i| build_sample(Split::Train, 11, i, config).expect("sample"))
        .collect()
}

#[test]
fn features_are_those_of_the_stored_sketch_and_the_mesh_render() {
    for s in samples(12, &SampleConfig::default()) {
        assert_eq!(s.del_features.len(), s.del_tokens.len());
        let camera = Camera::new(s.azimuth_deg, s.elevation_deg).expect("camera");
        let want =
            mesh_vertex_features(&s.strokes, &camera, &s.mesh, &s.del_tokens).expect("features");
        assert_eq!(s.del_features, want);
        for (k, (&t, f)) in s.del_tokens.iter().zip(&s.del_features).enumerate() {
            if t == SPLIT {
                assert_eq!(*f, [0; VERTEX_FEATURES]);
            } else {
                // The three tokens of a vertex share their counts.
                let first = k - s.del_tokens[..k]
                    .iter()
                    .rev()
                    .take_while(|&&t| t != SPLIT)
                    .count()
                    % 3;
                assert_eq!(*f, s.del_features[first]);
            }
        }
    }
}

#[test]
fn deleted_vertices_sit_on_edit_strokes_more_often_than_kept_ones() {
    // Editing samples only: generation from scratch has no kept vertex.
    let config = SampleConfig {
        scratch_fraction: 0.0,
        ..SampleConfig::default()
    };
    // Per label: (vertices, vertices with an edit stroke within 3 px).
    let mut seen = [(0usize, 0usize); 2];
    for s in samples(20, &config) {
        for (k, (&l, f)) in s.del_labels.iter().zip(&s.del_features).enumerate() {
            // One count per vertex occurrence: its x token, the first after `&` or a vertex.
            let x_token = s.del_labels[..k]
                .iter()
                .rev()
                .take_while(|&&l| l != LABEL_SPLIT)
                .count()
                % 3
                == 0;
            if l == LABEL_SPLIT || !x_token {
                continue;
            }
            let e = &mut seen[usize::from(l == LABEL_DELETE)];
            e.0 += 1;
            e.1 += usize::from(f[3] > 0);
        }
    }
    let rate = |(n, hit): (usize, usize)| hit as f64 / n.max(1) as f64;
    let (kept, deleted) = (rate(seen[usize::from(LABEL_KEEP)]), rate(seen[1]));
    assert!(seen[0].0 > 50 && seen[1].0 > 50, "{seen:?}");
    // Measured when written: about 0.79 against 0.20; the bound only asks for a clear gap.
    assert!(
        deleted > 2.0 * kept && deleted - kept > 0.2,
        "edit strokes within 3 px: deleted {deleted:.3}, kept {kept:.3} ({seen:?})"
    );
}

#[test]
fn some_vertices_are_hidden_and_most_are_not() {
    // Per vertex (its x token): whether the hidden flag is set.
    let (mut vertices, mut hidden) = (0usize, 0usize);
    for s in samples(20, &SampleConfig::default()) {
        let mut i = 0;
        while i < s.del_tokens.len() {
            if s.del_tokens[i] == SPLIT {
                i += 1;
                continue;
            }
            vertices += 1;
            hidden += usize::from(s.del_features[i][8] == 1);
            assert!(s.del_features[i][8] <= 1);
            i += 3;
        }
    }
    let share = hidden as f64 / vertices as f64;
    // Closed furniture seen from one side hides part of itself; a broken depth test hides
    // nothing or everything.
    assert!(
        (0.05..0.6).contains(&share),
        "{hidden} of {vertices} vertices hidden"
    );
}

#[test]
fn written_shards_carry_the_features() {
    let dir = std::env::temp_dir().join(format!("meshpad-data-features-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut config = DatasetConfig::new(Split::Val, 5, 6);
    config.shard_size = 4;
    config.threads = 1;
    let manifest = write_dataset(&config, &dir, &|_| {}).expect("write");
    assert_eq!(manifest.format_version, 3);
    let mut index = 0;
    for entry in &manifest.shards {
        for record in read_shard(&dir.join(&entry.file)).expect("read") {
            let sample = build_sample(Split::Val, 5, index, &config.sample).expect("sample");
            let features = record.del_features.as_ref().expect("format 3 has features");
            assert_eq!(features.len(), record.del_tokens.len());
            assert_eq!(features, &sample.del_features);
            index += 1;
        }
    }
    assert_eq!(index, 6);
    let _ = std::fs::remove_dir_all(&dir);
}

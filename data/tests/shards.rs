//! A dataset written to disk reads back, shard by shard, into the meshes and sketches that
//! were built; thread count and shard size do not change what is written.

use std::path::PathBuf;

use meshpad_data::dataset::{write_dataset, DatasetConfig};
use meshpad_data::sample::{build_sample, SampleConfig};
use meshpad_data::shapes::{Category, Split};
use meshpad_data::shard::{read_shard, Manifest, FORMAT_VERSION};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("meshpad-data-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn shard_round_trip_gives_back_meshes_and_sketches() {
    let dir = temp_dir("roundtrip");
    let mut config = DatasetConfig::new(Split::Val, 9, 37);
    config.shard_size = 16;
    config.threads = 2;
    let counted = std::sync::atomic::AtomicU64::new(0);
    let manifest = write_dataset(&config, &dir, &|n| {
        counted.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    })
    .expect("write");
    assert_eq!(
        counted.into_inner(),
        37,
        "progress reports every sample once"
    );
    assert_eq!(Manifest::read(&dir).expect("manifest"), manifest);
    assert_eq!(manifest.format_version, FORMAT_VERSION);
    assert_eq!(manifest.split, "val");
    assert_eq!(
        manifest.shards.iter().map(|s| s.count).collect::<Vec<_>>(),
        vec![16, 16, 5]
    );
    assert_eq!(manifest.categories.len(), Category::ALL.len());
    let mut index = 0u64;
    for entry in &manifest.shards {
        let records = read_shard(&dir.join(&entry.file)).expect("read shard");
        assert_eq!(records.len(), entry.count);
        for record in records {
            let sample = build_sample(Split::Val, 9, index, &config.sample).expect("sample");
            assert_eq!(record, sample.to_record());
            let decoded = record.decode(manifest.image_size).expect("decode");
            assert_eq!(decoded.kept, sample.kept, "M_k of sample {index}");
            assert_eq!(decoded.edited, sample.edited, "M_r of sample {index}");
            assert_eq!(decoded.mesh, sample.mesh, "M of sample {index}");
            assert_eq!(decoded.strokes, sample.strokes, "sketch of sample {index}");
            assert_eq!(
                manifest.categories[usize::from(record.category)],
                sample.category.name()
            );
            assert_eq!(record.scratch, sample.is_scratch());
            index += 1;
        }
    }
    assert_eq!(index, 37);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn thread_count_and_shard_size_do_not_change_the_samples() {
    let a_dir = temp_dir("threads-a");
    let b_dir = temp_dir("threads-b");
    let mut a = DatasetConfig::new(Split::Train, 4, 20);
    a.threads = 1;
    a.shard_size = 20;
    let mut b = a.clone();
    b.threads = 2;
    b.shard_size = 7;
    let ma = write_dataset(&a, &a_dir, &|_| {}).expect("write a");
    let mb = write_dataset(&b, &b_dir, &|_| {}).expect("write b");
    let read_all = |dir: &PathBuf, m: &Manifest| -> Vec<_> {
        m.shards
            .iter()
            .flat_map(|s| read_shard(&dir.join(&s.file)).expect("read"))
            .collect()
    };
    assert_eq!(read_all(&a_dir, &ma), read_all(&b_dir, &mb));
    let _ = std::fs::remove_dir_all(&a_dir);
    let _ = std::fs::remove_dir_all(&b_dir);
}

#[test]
fn an_invalid_config_writes_nothing() {
    let dir = temp_dir("invalid");
    let mut config = DatasetConfig::new(Split::Train, 0, 3);
    config.shard_size = 0;
    assert!(write_dataset(&config, &dir, &|_| {}).is_err());
    assert!(!dir.join("manifest.json").exists());
    let mut config = DatasetConfig::new(Split::Train, 0, 3);
    config.sample = SampleConfig {
        scratch_fraction: -0.1,
        ..SampleConfig::default()
    };
    assert!(write_dataset(&config, &dir, &|_| {}).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

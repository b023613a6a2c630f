//! The shipped library holds training shapes only: none of the val, test or test-novel
//! splits' shapes, each item named as a training sample of the corpus.

use std::collections::HashSet;

use meshpad_data::sample::{build_sample, SampleConfig};
use meshpad_data::shapes::Split;
use meshpad_eval::models::{default_library_path, default_models_dir};
use meshpad_eval::retrieval::training_shapes;
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::Library;

type Key = (Vec<[u8; 3]>, Vec<[u32; 3]>);

fn key(m: &QuantizedMesh) -> Key {
    (m.vertices().to_vec(), m.faces().to_vec())
}

#[test]
fn the_shipped_library_holds_no_held_out_shape() {
    let path = default_library_path(&default_models_dir());
    let lib = Library::load(&path).unwrap();
    assert_eq!(lib.len(), 3000);
    assert!(lib
        .items()
        .iter()
        .all(|i| i.provenance.path.starts_with("meshpad-corpus/train/")));
    let shapes: HashSet<Key> = lib.prior().shapes().iter().map(key).collect();
    // The items are the training samples' shapes, in order.
    for (i, s) in training_shapes(40, 1, 128).unwrap().iter().enumerate() {
        assert_eq!(lib.grid(i), Some(s), "item {i}");
    }
    let config = SampleConfig {
        scratch_fraction: 1.0,
        image_size: 128,
        augment: false,
        ..SampleConfig::default()
    };
    for split in [Split::Val, Split::Test, Split::TestNovel] {
        let mut seen = 0;
        for i in 0..300 {
            let Ok(s) = build_sample(split, 0, i, &config) else {
                continue;
            };
            seen += 1;
            assert!(
                !shapes.contains(&key(&s.complete)),
                "{split:?} sample {i} is in the library"
            );
        }
        assert!(seen > 250, "{split:?}: {seen} samples built");
    }
}

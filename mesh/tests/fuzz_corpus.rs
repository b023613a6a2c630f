//! Replays the committed cargo-fuzz corpora (`../fuzz/corpus/`) through the fuzz targets'
//! checks, so every stored input (seeds and fixed crashes) stays covered by `cargo test`.

use std::path::Path;

use meshpad_mesh::io::{import_bytes, Format, Limits};
use meshpad_mesh::tokenizer::{detokenize, run_ids, tokenize};

fn inputs(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target);
    let mut out: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .flatten()
        .map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            (name, std::fs::read(e.path()).unwrap())
        })
        .collect();
    out.sort();
    out
}

#[test]
fn detokenize_corpus() {
    let corpus = inputs("detokenize");
    assert!(!corpus.is_empty());
    let mut decoded = 0;
    for (name, data) in corpus {
        // Same mapping as fuzz_targets/detokenize.rs.
        let tokens: Vec<u16> = data
            .chunks_exact(2)
            .map(|c| {
                let t = u16::from_le_bytes([c[0], c[1]]);
                if t & 0x8000 != 0 {
                    t
                } else {
                    t % 132
                }
            })
            .collect();
        assert_eq!(run_ids(&tokens).len(), tokens.len());
        if let Ok(q) = detokenize(&tokens) {
            assert_eq!(detokenize(&tokenize(&q).tokens).unwrap(), q, "{name}");
            decoded += 1;
        }
    }
    assert!(decoded >= 2);
}

#[test]
fn import_corpus() {
    const FORMATS: [Format; 5] = [
        Format::Obj,
        Format::Ply,
        Format::Stl,
        Format::Off,
        Format::Gltf,
    ];
    let limits = Limits {
        max_bytes: 1 << 20,
        max_vertices: 1 << 16,
        max_faces: 1 << 16,
    };
    let corpus = inputs("import");
    assert!(!corpus.is_empty());
    for (name, data) in corpus {
        let Some((&pick, bytes)) = data.split_first() else {
            continue;
        };
        let r = import_bytes(bytes, FORMATS[pick as usize % FORMATS.len()], &limits);
        // Seeds are valid files; `regress-*` are fixed crashes, which must fail cleanly.
        if name.starts_with("regress-") {
            assert!(r.is_err(), "{name}");
        } else {
            assert!(r.is_ok(), "{name}: {r:?}");
        }
    }
}

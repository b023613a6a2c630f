//! Walks Debian's `assimp-testmodels` corpus (installed by `.ci/run`): every file in the OBJ,
//! PLY, STL, OFF, glTF and glTF2 folders with a supported extension, and every file in
//! `invalid`, must either import or fail with a typed error; none may panic. The per-file size
//! limit bounds the work per file, so none can hang.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use meshpad_mesh::io::{import_path, Format, Limits};
use meshpad_mesh::ImportError;

const DEFAULT_ROOT: &str = "/usr/share/assimp/models";
const FOLDERS: [&str; 7] = ["OBJ", "PLY", "STL", "OFF", "glTF", "glTF2", "invalid"];

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out);
        } else {
            out.push(p);
        }
    }
}

#[test]
fn assimp_corpus_imports_or_fails_cleanly() {
    let root = std::env::var_os("MESHPAD_ASSIMP_MODELS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(DEFAULT_ROOT));
    if !root.is_dir() {
        println!(
            "SKIPPED: assimp-testmodels not found at {} (apt-get install assimp-testmodels, \
             or set MESHPAD_ASSIMP_MODELS)",
            root.display()
        );
        return;
    }
    let limits = Limits {
        max_bytes: 16 << 20,
        ..Limits::default()
    };
    let mut panicked = Vec::new();
    let mut summary: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for folder in FOLDERS {
        let mut files = Vec::new();
        walk(&root.join(folder), &mut files);
        for path in files {
            let ext = path
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or_default();
            if folder != "invalid" && Format::from_extension(ext).is_none() {
                continue; // textures, .mtl, .bin buffers: read through their parent file
            }
            let result = std::panic::catch_unwind(|| import_path(&path, &limits));
            let entry = summary.entry(folder.to_string()).or_default();
            match result {
                Ok(Ok(mesh)) => {
                    assert!(!mesh.is_empty(), "{} imported with no face", path.display());
                    entry.0 += 1;
                }
                Ok(Err(e)) => {
                    // A typed error with a message, never an empty one.
                    assert!(!e.to_string().is_empty());
                    println!("error  {}: {e}", path.display());
                    entry.1 += 1;
                }
                Err(_) => panicked.push(path.clone()),
            }
        }
    }
    for (folder, (ok, err)) in &summary {
        println!("{folder:8} imported {ok:3}, typed errors {err:3}");
    }
    assert!(panicked.is_empty(), "importers panicked on: {panicked:#?}");
    for folder in ["OBJ", "PLY", "STL", "OFF", "glTF2"] {
        let (ok, _) = summary.get(folder).copied().unwrap_or_default();
        assert!(ok > 0, "nothing in {folder} imported");
    }
    // Known answers from the invalid folder.
    let invalid = root.join("invalid");
    assert!(matches!(
        import_path(&invalid.join("empty.obj"), &limits),
        Err(ImportError::Empty)
    ));
    assert!(matches!(
        import_path(&invalid.join("OutOfMemory.off"), &limits),
        Err(ImportError::TooManyVertices { .. })
    ));
    assert!(matches!(
        import_path(&invalid.join("empty.3ds"), &limits),
        Err(ImportError::UnsupportedFormat { .. })
    ));
}

//! `meshpad library`: builds a library from a folder of mesh files (`build`) or from the
//! training corpus (`corpus`: the shipped `models/library`), and lists one (`info`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use meshpad_eval::models::{default_models_dir, LIBRARY_DIR};
use meshpad_eval::retrieval::training_shapes;
use meshpad_pipeline::library::build::{build_dir, from_grids};
use meshpad_pipeline::library::file::{sha256_hex, LIBRARY_FILE};
use meshpad_pipeline::library::Provenance;
use meshpad_pipeline::Library;

/// Arguments of `meshpad library`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// Build a library from every mesh file under a folder (OBJ, PLY, STL, OFF, glTF, GLB);
    /// files that do not import are listed and skipped. A file's licence or note comes from
    /// NAME.licence (or NAME.license) beside it, else a LICENCE or LICENSE file in its folder.
    Build {
        /// The folder.
        dir: PathBuf,
        /// The library file to write.
        #[arg(short, long)]
        output: PathBuf,
        /// Print the summary and the skipped files as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Build the shipped library from the training corpus: the complete shapes of its first
    /// --count samples, exactly as training builds them (the training split only).
    Corpus {
        /// Training samples whose shapes the library holds (the evaluation's retrieval index
        /// holds the same ones).
        #[arg(long, default_value_t = 3000)]
        count: usize,
        /// Seed of the training dataset (the training shards').
        #[arg(long, default_value_t = 1)]
        train_seed: u64,
        /// The library file to write (default: the models directory's
        /// library/library.safetensors).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Print a library's items and their provenance.
    Info {
        /// The library file.
        library: PathBuf,
        /// Print as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Build { dir, output, json } => {
            let t = Instant::now();
            let built = build_dir(&dir)?;
            write(&built.library, &output)?;
            let secs = t.elapsed().as_secs_f64();
            let bytes = std::fs::metadata(&output).map(|m| m.len()).unwrap_or(0);
            if json {
                let v = serde_json::json!({
                    "library": output.display().to_string(),
                    "items": built.library.len(),
                    "bytes": bytes,
                    "seconds": secs,
                    "skipped": built.skipped,
                });
                println!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                for s in &built.skipped {
                    eprintln!("skipped {}: {}", s.path, s.reason);
                }
                println!(
                    "{}: {} items from {} ({} skipped), {:.1} MiB in {secs:.1} s",
                    output.display(),
                    built.library.len(),
                    dir.display(),
                    built.skipped.len(),
                    bytes as f64 / (1 << 20) as f64,
                );
            }
        }
        Command::Corpus {
            count,
            train_seed,
            output,
        } => {
            let output =
                output.unwrap_or_else(|| default_models_dir().join(LIBRARY_DIR).join(LIBRARY_FILE));
            // The image size only shapes the samples' sketches, which the library does not keep.
            let shapes = training_shapes(count, train_seed, 128)?;
            let provenance = (0..shapes.len())
                .map(|i| Provenance {
                    path: format!("meshpad-corpus/train/seed-{train_seed}/{i:06}"),
                    sha256: sha256_hex(&grid_bytes(&shapes[i])),
                    licence: Some(
                        "Apache-2.0: MeshPad's procedural corpus (data/src/shapes)".to_owned(),
                    ),
                })
                .collect();
            let faces: usize = shapes.iter().map(|s| s.faces().len()).sum();
            let n = shapes.len();
            write(&from_grids(shapes, provenance)?, &output)?;
            println!(
                "{}: {n} shapes ({faces} faces) from training samples 0..{count} (seed {train_seed})",
                output.display(),
            );
        }
        Command::Info { library, json } => {
            let lib = Library::load(&library)?;
            if json {
                let items: Vec<_> = lib
                    .items()
                    .iter()
                    .enumerate()
                    .map(|(i, it)| {
                        serde_json::json!({
                            "index": i,
                            "path": it.provenance.path,
                            "sha256": it.provenance.sha256,
                            "licence": it.provenance.licence,
                            "faces": it.mesh.faces().len(),
                            "grid_faces": lib.grid(i).map_or(0, |g| g.faces().len()),
                            "parts": it.parts.count,
                        })
                    })
                    .collect();
                println!("{}", serde_json::to_string_pretty(&items)?);
            } else {
                println!("{}: {} items", library.display(), lib.len());
                for (i, it) in lib.items().iter().enumerate() {
                    println!(
                        "{i:6} {} ({} faces, {} parts) sha256 {}{}",
                        it.provenance.path,
                        it.mesh.faces().len(),
                        it.parts.count,
                        &it.provenance.sha256[..it.provenance.sha256.len().min(12)],
                        it.provenance
                            .licence
                            .as_deref()
                            .map(|l| format!(" licence: {}", l.lines().next().unwrap_or("")))
                            .unwrap_or_default()
                    );
                }
            }
        }
    }
    Ok(())
}

fn write(library: &Library, output: &std::path::Path) -> anyhow::Result<()> {
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    library.save(output)?;
    Ok(())
}

/// A grid shape's bytes (vertices, then faces little-endian): what its checksum covers.
fn grid_bytes(m: &meshpad_mesh::QuantizedMesh) -> Vec<u8> {
    let mut b: Vec<u8> = m.vertices().iter().flatten().copied().collect();
    b.extend(m.faces().iter().flatten().flat_map(|i| i.to_le_bytes()));
    b
}

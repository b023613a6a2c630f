//! Times the evaluation with full-size random models (MODEL_SPEC.md's default size), as a
//! stand-in for the shipped ones: `cargo run --release -p meshpad-eval --example eval_random
//! -- LIMIT CANDIDATES MAX_FACES RETRIEVAL_SIZE`.
//!
//! Random weights rarely choose `eos`, so MAX_FACES bounds the output length; about 100 faces
//! is the length of a typical test shape's sequence.

use meshpad_eval::models::write_random_models;
use meshpad_eval::{evaluate, EvalConfig, GenerationSettings};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let arg = |i: usize, default: usize| -> usize {
        std::env::args()
            .nth(i)
            .and_then(|a| a.parse().ok())
            .unwrap_or(default)
    };
    let dir = std::env::temp_dir().join("meshpad-eval-random-models");
    write_random_models(&dir, 1, false)?;
    let mut cfg = EvalConfig::new(dir);
    cfg.limit = arg(1, 20);
    cfg.settings = GenerationSettings::shipped_default().with_candidates(arg(2, 8));
    cfg.settings.max_faces = arg(3, 100);
    cfg.retrieval_size = arg(4, 3000);
    let ev = evaluate(&cfg, &mut |l| eprintln!("{l}"))?;
    let out = std::env::temp_dir().join("meshpad-eval-random-report");
    ev.write(&out)?;
    println!("{}", serde_json::to_string_pretty(&ev.report.timings)?);
    println!(
        "tokens/s {:.0} (no spec {:.0}); report in {}",
        ev.report.tokens_per_s,
        ev.report.tokens_per_s_no_spec,
        out.display()
    );
    Ok(())
}

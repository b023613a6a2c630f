//! Inputs shared by the engine's benches.

/// `n` deterministic values in [-0.5, 0.5) from an LCG seeded `seed`: bench inputs that are the
/// same on every run and every backend.
pub fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        })
        .collect()
}

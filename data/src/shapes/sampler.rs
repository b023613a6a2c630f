//! Seeded parameter sampling with the held-out parameter bands of each split.
//!
//! Every generator draws all of its choices from one [`Sampler`], so a shape is a pure function
//! of `(category, seed, split)`. The generator stream is ChaCha8 seeded from the category and the
//! seed: a fixed, portable algorithm, so the corpus is the same on every machine and release of
//! this crate's dependencies that keeps ChaCha8's output.

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Category, Split};

/// Lower and upper end of the key-parameter band held out for validation, on the unit interval.
pub(crate) const VAL_BAND: (f32, f32) = (0.3, 0.4);
/// Lower and upper end of the key-parameter band held out for test, on the unit interval.
pub(crate) const TEST_BAND: (f32, f32) = (0.7, 0.8);

/// Width of the unused guard interval on each side of a held-out band: training never draws
/// within it, so a training shape differs from every held-out one by at least this much of the
/// key range, enough to survive the tokenizer's 128-bin quantization.
pub(crate) const GUARD: f32 = 0.05;

/// The random source of one shape: uniform draws plus the split-aware key parameter.
#[derive(Debug)]
pub(crate) struct Sampler {
    rng: ChaCha8Rng,
    split: Split,
    /// The key parameter's position on the unit interval, once drawn.
    key_unit: Option<f32>,
    /// Structural choices made so far, for variety checks and dataset statistics.
    tags: Vec<&'static str>,
}

impl Sampler {
    /// A sampler for one shape. `attempt` picks the stream of a redraw (see `novel.rs`);
    /// attempt 0 is the seed's first stream.
    pub(crate) fn new(category: Category, seed: u64, split: Split, attempt: u32) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8] = category.index() as u8;
        key[9..13].copy_from_slice(&attempt.to_le_bytes());
        // A fixed tag so these streams differ from other uses of ChaCha8 with small seeds.
        key[16..24].copy_from_slice(b"mpshapes");
        Self {
            rng: ChaCha8Rng::from_seed(key),
            split,
            key_unit: None,
            tags: Vec::new(),
        }
    }

    /// A uniform draw on `[0, 1)` with 24 bits of resolution.
    pub(crate) fn unit(&mut self) -> f32 {
        (self.rng.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// A uniform draw on `[lo, hi)`.
    pub(crate) fn f(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// A uniform integer in `lo..=hi` (`lo` when the range is empty). The modulo bias is below
    /// 2^-32 for these tiny ranges.
    pub(crate) fn int(&mut self, lo: u32, hi: u32) -> u32 {
        if hi <= lo {
            return lo;
        }
        lo + (self.rng.next_u64() % u64::from(hi - lo + 1)) as u32
    }

    /// True with probability `p`.
    pub(crate) fn chance(&mut self, p: f32) -> bool {
        self.unit() < p
    }

    /// One of `items`, uniformly.
    pub(crate) fn pick<T: Copy, const N: usize>(&mut self, items: [T; N]) -> T {
        const { assert!(N > 0, "pick needs at least one item") };
        items[self.int(0, N as u32 - 1) as usize]
    }

    /// The category's key parameter, mapped to `[lo, hi)`. Its position on the unit interval is
    /// drawn only from the split's own bands: validation from [`VAL_BAND`], test from
    /// [`TEST_BAND`], training from the rest. A generator calls this once, for a prominent
    /// proportion of the shape, so no two splits can produce the same shape.
    pub(crate) fn key(&mut self, lo: f32, hi: f32) -> f32 {
        let u = self.unit();
        let t = split_unit(self.split, u);
        self.key_unit = Some(t);
        lo + (hi - lo) * t
    }

    /// Records a structural choice.
    pub(crate) fn tag(&mut self, tag: &'static str) {
        self.tags.push(tag);
    }

    /// Draws a boolean with probability `p` and records `tag` when it is true.
    pub(crate) fn flag(&mut self, p: f32, tag: &'static str) -> bool {
        let on = self.chance(p);
        if on {
            self.tag(tag);
        }
        on
    }

    /// The key parameter's unit position, if it was drawn.
    pub(crate) fn key_unit(&self) -> Option<f32> {
        self.key_unit
    }

    /// The structural choices recorded so far.
    pub(crate) fn tags(&self) -> &[&'static str] {
        &self.tags
    }

    /// The structural choices recorded so far, owned.
    pub(crate) fn into_tags(self) -> Vec<&'static str> {
        self.tags
    }
}

/// Maps a uniform `u` on `[0, 1)` into the split's bands of the unit interval.
pub(crate) fn split_unit(split: Split, u: f32) -> f32 {
    let (v0, v1) = VAL_BAND;
    let (t0, t1) = TEST_BAND;
    // Rounding may land exactly on a band's open upper end; `below` keeps it inside.
    match split {
        Split::Val => (v0 + (v1 - v0) * u).min(below(v1)),
        Split::Test | Split::TestNovel => (t0 + (t1 - t0) * u).min(below(t1)),
        Split::Train => {
            // Stretch u over the three training pieces [0, a), [b, c), [d, 1), which leave the
            // held-out bands and their guard intervals out.
            let (a, b, c, d) = (v0 - GUARD, v1 + GUARD, t0 - GUARD, t1 + GUARD);
            let total = a + (c - b) + (1.0 - d);
            let x = u * total;
            if x < a {
                x.min(below(a))
            } else if x < a + (c - b) {
                (b + (x - a)).min(below(c))
            } else {
                (d + (x - a - (c - b))).min(below(1.0))
            }
        }
    }
}

/// The largest f32 below the positive `x`.
fn below(x: f32) -> f32 {
    f32::from_bits(x.to_bits() - 1)
}

/// The split whose bands contain the unit position `t` (a guard interval counts as training,
/// though training never draws there). The test band is [`Split::Test`]'s, which
/// [`Split::TestNovel`] shares.
pub(crate) fn split_of_unit(t: f32) -> Split {
    if (VAL_BAND.0..VAL_BAND.1).contains(&t) {
        Split::Val
    } else if (TEST_BAND.0..TEST_BAND.1).contains(&t) {
        Split::Test
    } else {
        Split::Train
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_bands_are_disjoint_and_cover_their_own_split() {
        for &split in Split::ALL {
            for i in 0..=1000 {
                let u = (i as f32 / 1000.0).min(1.0 - f32::EPSILON);
                let t = split_unit(split, u);
                assert!((0.0..1.0).contains(&t), "{t}");
                assert_eq!(split_of_unit(t), split.key_band(), "u {u} -> t {t}");
                if split == Split::Train {
                    for (lo, hi) in [VAL_BAND, TEST_BAND] {
                        assert!(
                            t < lo - GUARD || t >= hi + GUARD,
                            "train t {t} in a guard interval"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn same_seed_same_stream_other_category_other_stream() {
        let draw = |c, s| {
            let mut r = Sampler::new(c, s, Split::Train, 0);
            (0..8).map(|_| r.unit()).collect::<Vec<_>>()
        };
        assert_eq!(draw(Category::Chair, 7), draw(Category::Chair, 7));
        assert_ne!(draw(Category::Chair, 7), draw(Category::Table, 7));
        assert_ne!(draw(Category::Chair, 7), draw(Category::Chair, 8));
        let redraw = |a| {
            let mut r = Sampler::new(Category::Chair, 7, Split::Train, a);
            (0..8).map(|_| r.unit()).collect::<Vec<_>>()
        };
        assert_eq!(redraw(0), draw(Category::Chair, 7));
        assert_ne!(redraw(1), redraw(0));
    }

    #[test]
    fn int_stays_in_range() {
        let mut r = Sampler::new(Category::Mug, 1, Split::Train, 0);
        let mut seen = [false; 4];
        for _ in 0..200 {
            let v = r.int(2, 5);
            assert!((2..=5).contains(&v));
            seen[(v - 2) as usize] = true;
        }
        assert!(seen.iter().all(|&s| s));
        assert_eq!(r.int(3, 3), 3);
        assert_eq!(r.int(4, 1), 4);
    }
}

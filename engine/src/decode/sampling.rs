//! Sampling from masked logits: greedy, temperature, top-k, top-p, with a per-sequence seeded
//! RNG (ChaCha8), so a request and seed give the same tokens whatever else shares the batch.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use crate::error::DecodeError;

/// Sampling parameters of a request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamplingParams {
    /// 0 for greedy; otherwise logits are divided by it.
    pub temperature: f32,
    /// Keep only the `top_k` most likely tokens (0: all).
    pub top_k: usize,
    /// Keep the smallest set of tokens whose probability reaches `top_p` (1: all).
    pub top_p: f32,
    /// RNG seed.
    pub seed: u64,
}

impl Default for SamplingParams {
    fn default() -> Self {
        Self {
            temperature: 0.0,
            top_k: 0,
            top_p: 1.0,
            seed: 0,
        }
    }
}

impl SamplingParams {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), DecodeError> {
        if !(self.temperature.is_finite() && self.temperature >= 0.0) {
            return Err(DecodeError::Sampling {
                name: "temperature",
                reason: "must be a finite number >= 0",
            });
        }
        if !(self.top_p > 0.0 && self.top_p <= 1.0) {
            return Err(DecodeError::Sampling {
                name: "top_p",
                reason: "must lie in (0, 1]",
            });
        }
        Ok(())
    }
}

/// A sampler: the RNG of one sequence and scratch for sorting.
#[derive(Debug, Clone)]
pub struct Sampler {
    params: SamplingParams,
    rng: ChaCha8Rng,
    order: Vec<(f32, u16)>,
}

impl Sampler {
    /// A sampler for `params`, scratch sized for `vocab` tokens.
    pub fn new(params: SamplingParams, vocab: usize) -> Self {
        Self {
            params,
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            order: Vec::with_capacity(vocab),
        }
    }

    /// Picks a token from masked logits (forbidden ones are `-inf`). Errors on NaN or when
    /// nothing is allowed.
    pub fn sample(&mut self, logits: &[f32]) -> Result<u16, DecodeError> {
        if logits.iter().any(|l| l.is_nan() || *l == f32::INFINITY) {
            return Err(DecodeError::NonFiniteLogits);
        }
        // Greedy: the first maximum, no RNG draw.
        let mut best: Option<(usize, f32)> = None;
        for (i, &l) in logits.iter().enumerate() {
            if l > f32::NEG_INFINITY && best.is_none_or(|(_, b)| l > b) {
                best = Some((i, l));
            }
        }
        let (best_i, best_l) = best.ok_or(DecodeError::NonFiniteLogits)?;
        let p = self.params;
        if p.temperature == 0.0 {
            return Ok(best_i as u16);
        }
        self.order.clear();
        self.order.extend(
            logits
                .iter()
                .enumerate()
                .filter(|(_, l)| **l > f32::NEG_INFINITY)
                .map(|(i, &l)| (l, i as u16)),
        );
        // Descending logit, ties by id: a total, deterministic order.
        self.order
            .sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        if p.top_k > 0 && self.order.len() > p.top_k {
            self.order.truncate(p.top_k);
        }
        let inv_t = 1.0 / p.temperature;
        let mut z = 0.0f64;
        for e in self.order.iter_mut() {
            e.0 = ((e.0 - best_l) * inv_t).exp();
            z += f64::from(e.0);
        }
        if p.top_p < 1.0 {
            let mut acc = 0.0f64;
            let mut keep = self.order.len();
            for (i, e) in self.order.iter().enumerate() {
                acc += f64::from(e.0) / z;
                if acc >= f64::from(p.top_p) {
                    keep = i + 1;
                    break;
                }
            }
            self.order.truncate(keep);
            z = self.order.iter().map(|e| f64::from(e.0)).sum();
        }
        // 24 random bits: uniform in [0, 1).
        let u = f64::from(self.rng.next_u32() >> 8) / f64::from(1u32 << 24) * z;
        let mut acc = 0.0f64;
        for e in &self.order {
            acc += f64::from(e.0);
            if u < acc {
                return Ok(e.1);
            }
        }
        Ok(self.order.last().map_or(best_i as u16, |e| e.1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_takes_the_allowed_maximum() {
        let mut s = Sampler::new(SamplingParams::default(), 4);
        assert_eq!(s.sample(&[0.1, f32::NEG_INFINITY, 0.5, 0.4]).unwrap(), 2);
        assert!(s.sample(&[f32::NEG_INFINITY; 3]).is_err());
        assert!(s.sample(&[0.0, f32::NAN]).is_err());
    }

    #[test]
    fn seeded_sampling_repeats_and_respects_top_k() {
        let params = SamplingParams {
            temperature: 1.0,
            top_k: 2,
            top_p: 1.0,
            seed: 42,
        };
        let logits = [1.0, 0.9, 0.8, f32::NEG_INFINITY, 0.95];
        let draw = |p| {
            let mut s = Sampler::new(p, 5);
            (0..50)
                .map(|_| s.sample(&logits).unwrap())
                .collect::<Vec<_>>()
        };
        let a = draw(params);
        assert_eq!(a, draw(params));
        assert!(a.iter().all(|&t| t == 0 || t == 4));
        assert!(a.contains(&0) && a.contains(&4));
        let nucleus = SamplingParams {
            top_k: 0,
            top_p: 0.01,
            ..params
        };
        assert!(draw(nucleus).iter().all(|&t| t == 0));
    }

    #[test]
    fn rejects_bad_parameters() {
        let bad = SamplingParams {
            temperature: -1.0,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
        let bad = SamplingParams {
            top_p: 0.0,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
    }
}

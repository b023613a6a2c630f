//! Row-wise kernels: LayerNorm, residual add fused with LayerNorm, and the speculator's
//! embedding-add + RMS norm + GELU.
//!
//! They run on the calling thread: at decode sizes (a few rows of 256 values) one row takes
//! well under a microsecond, less than handing work to another core.
#![allow(unsafe_code)]

use super::dispatch::{isa_entry, Isa};
#[cfg(test)]
use super::simd::gelu_scalar;
use super::simd::{Simd, LANES};

/// Arguments of the row kernels; `x` and `out` are `[rows, d]`.
#[derive(Debug)]
pub struct NormArgs<'a> {
    /// Row width.
    pub d: usize,
    /// LayerNorm weight `[d]`.
    pub weight: &'a [f32],
    /// LayerNorm bias `[d]`.
    pub bias: &'a [f32],
    /// Epsilon.
    pub eps: f32,
}

/// What a row kernel does before normalising.
#[derive(Debug)]
pub enum NormOp<'a> {
    /// `out = LN(x)`.
    LayerNorm {
        /// Input.
        x: &'a [f32],
    },
    /// `x += delta; out = LN(x)` (x updated in place).
    AddLayerNorm {
        /// Residual stream, updated.
        x: &'a mut [f32],
        /// What the sub-layer added.
        delta: &'a [f32],
    },
    /// `out = GELU(RMSLN(x + alpha * table[ids[r]]))` (the speculator step).
    SpecMix {
        /// Projected state.
        x: &'a [f32],
        /// Embedding table `[V, d]`.
        table: &'a [f32],
        /// Token per row.
        ids: &'a [u32],
        /// Embedding scale.
        alpha: f32,
    },
}

/// Runs `op` over `rows` rows into `out`. Panics only on inconsistent sizes, which the
/// backend rules out before calling.
pub fn row_norm(isa: Isa, rows: usize, a: &NormArgs<'_>, op: NormOp<'_>, out: &mut [f32]) {
    let d = a.d;
    assert!(a.weight.len() >= d && a.bias.len() >= d && out.len() >= rows * d);
    match &op {
        NormOp::LayerNorm { x } => assert!(x.len() >= rows * d),
        NormOp::AddLayerNorm { x, delta } => {
            assert!(x.len() >= rows * d && delta.len() >= rows * d)
        }
        NormOp::SpecMix { x, table, ids, .. } => {
            assert!(x.len() >= rows * d && ids.len() >= rows);
            assert!(ids
                .iter()
                .take(rows)
                .all(|&i| (i as usize + 1) * d <= table.len()));
        }
    }
    let mut job = Job { rows, a, op, out };
    norm_task(isa, &mut job);
}

struct Job<'a, 'b> {
    rows: usize,
    a: &'b NormArgs<'a>,
    op: NormOp<'b>,
    out: &'b mut [f32],
}

isa_entry!(
    /// The row loop, compiled for `isa`.
    norm_task => norm_generic(j: &mut Job<'_, '_>) -> ()
);

#[inline(always)]
fn load_any<S: Simd>(s: S, p: &[f32], c0: usize, d: usize) -> S::V {
    let valid = (d - c0).min(LANES);
    // SAFETY: c0 + valid <= d <= p.len() (callers pass slices of one row).
    unsafe {
        if valid == LANES {
            s.load(p.as_ptr().add(c0))
        } else {
            s.load_partial(p.as_ptr().add(c0), valid)
        }
    }
}

#[inline(always)]
fn store_any<S: Simd>(s: S, p: &mut [f32], c0: usize, d: usize, v: S::V) {
    let valid = (d - c0).min(LANES);
    // SAFETY: c0 + valid <= d <= p.len().
    unsafe {
        if valid == LANES {
            s.store(p.as_mut_ptr().add(c0), v)
        } else {
            s.store_partial(p.as_mut_ptr().add(c0), v, valid)
        }
    }
}

/// `(x - mean) * rstd * w + b` into `out`, for `x` one row already in final form.
#[inline(always)]
fn layer_norm_row<S: Simd>(s: S, x: &[f32], a: &NormArgs<'_>, out: &mut [f32]) {
    let d = a.d;
    let mut sum = s.zero();
    let mut c0 = 0;
    while c0 < d {
        sum = s.add(sum, load_any(s, x, c0, d));
        c0 += LANES;
    }
    let mean = s.reduce_sum(sum) / d as f32;
    let mv = s.splat(mean);
    let mut var = s.zero();
    let mut c0 = 0;
    while c0 < d {
        let valid = (d - c0).min(LANES);
        let c = s.mask_tail(s.sub(load_any(s, x, c0, d), mv), valid, 0.0);
        var = s.fma(c, c, var);
        c0 += LANES;
    }
    let rstd = 1.0 / (s.reduce_sum(var) / d as f32 + a.eps).sqrt();
    let rv = s.splat(rstd);
    let mut c0 = 0;
    while c0 < d {
        let c = s.mul(s.sub(load_any(s, x, c0, d), mv), rv);
        let y = s.fma(c, load_any(s, a.weight, c0, d), load_any(s, a.bias, c0, d));
        store_any(s, out, c0, d, y);
        c0 += LANES;
    }
}

#[inline(always)]
fn norm_generic<S: Simd>(s: S, j: &mut Job<'_, '_>) {
    let d = j.a.d;
    for r in 0..j.rows {
        let out = &mut j.out[r * d..(r + 1) * d];
        match &mut j.op {
            NormOp::LayerNorm { x } => layer_norm_row(s, &x[r * d..(r + 1) * d], j.a, out),
            NormOp::AddLayerNorm { x, delta } => {
                let xr = &mut x[r * d..(r + 1) * d];
                let dr = &delta[r * d..(r + 1) * d];
                let mut c0 = 0;
                while c0 < d {
                    let v = s.add(load_any(s, xr, c0, d), load_any(s, dr, c0, d));
                    store_any(s, xr, c0, d, v);
                    c0 += LANES;
                }
                layer_norm_row(s, xr, j.a, out);
            }
            NormOp::SpecMix {
                x,
                table,
                ids,
                alpha,
            } => {
                let xr = &x[r * d..(r + 1) * d];
                let id = ids[r] as usize;
                let er = &table[id * d..(id + 1) * d];
                let av = s.splat(*alpha);
                // u = x + alpha * e, kept in `out` between the two passes.
                let mut ss = s.zero();
                let mut c0 = 0;
                while c0 < d {
                    let u = s.fma(av, load_any(s, er, c0, d), load_any(s, xr, c0, d));
                    ss = s.fma(u, u, ss);
                    store_any(s, out, c0, d, u);
                    c0 += LANES;
                }
                let rinv = 1.0 / (s.reduce_sum(ss) / d as f32 + j.a.eps).sqrt();
                let rv = s.splat(rinv);
                let mut c0 = 0;
                while c0 < d {
                    let u = s.mul(load_any(s, out, c0, d), rv);
                    let y = s.fma(
                        u,
                        load_any(s, j.a.weight, c0, d),
                        load_any(s, j.a.bias, c0, d),
                    );
                    store_any(s, out, c0, d, s.gelu(y));
                    c0 += LANES;
                }
            }
        }
    }
}

#[cfg(test)]
/// Plain reference of [`row_norm`] for tests.
pub fn row_norm_reference(rows: usize, a: &NormArgs<'_>, op: NormOp<'_>, out: &mut [f32]) {
    let d = a.d;
    let ln = |x: &[f32], out: &mut [f32]| {
        let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / d as f64;
        let var = x
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / d as f64;
        let rstd = 1.0 / (var + f64::from(a.eps)).sqrt();
        for i in 0..d {
            out[i] = ((f64::from(x[i]) - mean) * rstd) as f32 * a.weight[i] + a.bias[i];
        }
    };
    match op {
        NormOp::LayerNorm { x } => {
            for r in 0..rows {
                ln(&x[r * d..(r + 1) * d], &mut out[r * d..(r + 1) * d]);
            }
        }
        NormOp::AddLayerNorm { x, delta } => {
            for r in 0..rows {
                for i in 0..d {
                    x[r * d + i] += delta[r * d + i];
                }
                ln(&x[r * d..(r + 1) * d], &mut out[r * d..(r + 1) * d]);
            }
        }
        NormOp::SpecMix {
            x,
            table,
            ids,
            alpha,
        } => {
            for r in 0..rows {
                let id = ids[r] as usize;
                let u: Vec<f32> = (0..d)
                    .map(|i| x[r * d + i] + alpha * table[id * d + i])
                    .collect();
                let ms = u.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>() / d as f64;
                let rinv = (1.0 / (ms + f64::from(a.eps)).sqrt()) as f32;
                for i in 0..d {
                    out[r * d + i] = gelu_scalar(u[i] * rinv * a.weight[i] + a.bias[i]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_isa_matches_the_reference() {
        let mut seed = 5u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 6.0 - 3.0
        };
        for &(rows, d) in &[(1, 256), (3, 40), (2, 7), (4, 96)] {
            let x: Vec<f32> = (0..rows * d).map(|_| rnd()).collect();
            let delta: Vec<f32> = (0..rows * d).map(|_| rnd()).collect();
            let w: Vec<f32> = (0..d).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..d).map(|_| rnd()).collect();
            let table: Vec<f32> = (0..5 * d).map(|_| rnd()).collect();
            let ids: Vec<u32> = (0..rows as u32).map(|i| i % 5).collect();
            let a = NormArgs {
                d,
                weight: &w,
                bias: &b,
                eps: 1e-5,
            };
            for kind in 0..3 {
                let mut want = vec![0.0; rows * d];
                let mut xw = x.clone();
                let op = match kind {
                    0 => NormOp::LayerNorm { x: &x },
                    1 => NormOp::AddLayerNorm {
                        x: &mut xw,
                        delta: &delta,
                    },
                    _ => NormOp::SpecMix {
                        x: &x,
                        table: &table,
                        ids: &ids,
                        alpha: 1.7,
                    },
                };
                row_norm_reference(rows, &a, op, &mut want);
                for isa in Isa::available() {
                    let mut got = vec![0.0; rows * d];
                    let mut xg = x.clone();
                    let op = match kind {
                        0 => NormOp::LayerNorm { x: &x },
                        1 => NormOp::AddLayerNorm {
                            x: &mut xg,
                            delta: &delta,
                        },
                        _ => NormOp::SpecMix {
                            x: &x,
                            table: &table,
                            ids: &ids,
                            alpha: 1.7,
                        },
                    };
                    row_norm(isa, rows, &a, op, &mut got);
                    for (g, w) in got.iter().zip(&want) {
                        assert!(
                            (g - w).abs() < 1e-4 * w.abs().max(1.0),
                            "{} kind {kind}: {g} vs {w}",
                            isa.name()
                        );
                    }
                    if kind == 1 {
                        assert_eq!(xg, xw);
                    }
                }
            }
        }
    }
}

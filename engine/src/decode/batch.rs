//! Step-level continuous batching (text-generation-inference style): sequences join with
//! [`DecodeBatch::add`] (their prefix, sketch + kept mesh, prefilled in one pass into a cache
//! slot), every [`DecodeBatch::step`] advances all live sequences by one vertex (speculator)
//! or one token, and finished ones leave at the end of the step; [`DecodeBatch::remove`]
//! cancels one between steps.
//!
//! The batch is split into parts, as many as the backend runs at once
//! ([`Backend::parallel_parts`]: the CPU backend's threads); a sequence joins the part with
//! the fewest sequences and stays there (its cache slot lives in that part's cache). A step
//! runs every part's whole step (decoder pass, head, sampling, speculator) as one
//! [`Backend::run_parts`] job, each part on one thread, so a batch step synchronises the
//! threads once instead of once per kernel; with a single non-empty part the step runs on
//! the whole backend (kernels split over the threads) as before. Within a part, one step is
//! one pass of the decoder over the pending rows of its sequences (1 row for a token, `&` or
//! `bos`, 3 rows for a vertex), so the weights are read once per step and part. A row's
//! numbers do not depend on which rows share its kernels nor on the thread split, so the
//! tokens of a request and seed do not depend on the batch or the part. Scratch tensors and
//! host buffers are sized at creation for `max_batch` sequences per part; a step allocates
//! nothing unless a part grows beyond that.

use std::sync::{Arc, Mutex, PoisonError};

use crate::backend::{Act, AttnSeq, Backend};
use crate::conditioning::ViewAngles;
use crate::decode::grammar::{Face, FinishReason, Grammar};
use crate::decode::sampling::{Sampler, SamplingParams};
use crate::error::DecodeError;
use crate::layout::{
    is_coordinate, vertex_occurrences, RunTracker, TokenIds, BOS, COORD_OFFSET, EOS,
};
use crate::models::addition::AdditionModel;
use crate::models::block::Scratch;
use crate::models::sketch_encoder::SketchEncoder;

/// Identifies a sequence within its batch.
pub type SeqId = u64;

/// One addition request.
#[derive(Debug, Clone, PartialEq)]
pub struct AdditionRequest {
    /// `[2, S, S]` bitmap: channel 0 kept strokes, channel 1 new strokes.
    pub sketch: Vec<f32>,
    /// The camera view the sketch was drawn in (MODEL_SPEC.md section 2.4); a
    /// camera-conditioned model (`view_features` > 0) refuses a request without one
    /// ([`DecodeError::MissingView`]).
    pub view: Option<ViewAngles>,
    /// `tokenize(M_k)`: coordinate and `&` tokens of the kept mesh (may be empty).
    pub kept: Vec<u16>,
    /// Sampling.
    pub sampling: SamplingParams,
    /// One vertex per step with the speculator, or one token per step without.
    pub use_speculator: bool,
    /// Most faces to generate.
    pub max_faces: usize,
    /// `eos` is masked until this many tokens were generated, where anything else is allowed.
    pub min_new_tokens: usize,
}

/// What one step did to one sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeqEvent {
    /// The sequence.
    pub id: SeqId,
    tokens: [u16; 3],
    n_tokens: u8,
    /// The face the step completed, if any.
    pub face: Option<Face>,
    /// Set when the sequence finished in this step (it has left the batch).
    pub finished: Option<FinishReason>,
}

impl SeqEvent {
    /// Tokens generated in this step (no `eos`).
    pub fn tokens(&self) -> &[u16] {
        &self.tokens[..usize::from(self.n_tokens)]
    }
}

#[derive(Debug)]
struct Seq {
    id: SeqId,
    slot: usize,
    sampler: Sampler,
    grammar: Grammar,
    run: RunTracker,
    use_spec: bool,
    /// Tokens after the prefix already in the cache.
    len: usize,
    pending: [u16; 3],
    n_pending: usize,
}

/// A batch of addition sequences decoding together on one model.
#[derive(Debug)]
pub struct DecodeBatch<B: Backend> {
    model: Arc<AdditionModel<B>>,
    parts: Vec<Mutex<Part<B>>>,
    next_id: SeqId,
    events: Vec<SeqEvent>,
}

/// One part of a batch: its sequences, their cache and the scratch of their steps.
#[derive(Debug)]
struct Part<B: Backend> {
    cache: B::KvCache,
    slots: usize,
    free: Vec<usize>,
    seqs: Vec<Seq>,
    x: B::Tensor,
    h: B::Tensor,
    scratch: Scratch<B>,
    last: B::Tensor,
    logits: B::Tensor,
    s0: B::Tensor,
    tmp: B::Tensor,
    s1: B::Tensor,
    s2: B::Tensor,
    host: Vec<f32>,
    ids: Vec<TokenIds>,
    flat: Vec<u32>,
    attn: Vec<AttnSeq>,
    last_rows: Vec<usize>,
    spec_rows: Vec<usize>,
    spec_ids: Vec<u32>,
    events: Vec<SeqEvent>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl<B: Backend> DecodeBatch<B> {
    /// An empty batch with scratch for `max_batch` sequences.
    pub fn new(model: Arc<AdditionModel<B>>, max_batch: usize) -> Self {
        let be = &**model.backend();
        let nb = max_batch.max(1);
        let n_parts = be.parallel_parts().clamp(1, nb);
        let parts = (0..n_parts)
            .map(|_| Mutex::new(Part::new(&model, nb)))
            .collect();
        Self {
            parts,
            next_id: 0,
            events: Vec::with_capacity(nb),
            model,
        }
    }

    /// Live sequences.
    pub fn len(&self) -> usize {
        self.parts.iter().map(|p| lock(p).seqs.len()).sum()
    }

    /// True when no sequence is live.
    pub fn is_empty(&self) -> bool {
        self.parts.iter().all(|p| lock(p).seqs.is_empty())
    }

    /// The model.
    pub fn model(&self) -> &Arc<AdditionModel<B>> {
        &self.model
    }

    /// Validates `req`, prefills its sketch (with its view) and kept tokens into a cache slot,
    /// and adds it; its first step feeds `bos`.
    pub fn add(&mut self, req: &AdditionRequest) -> Result<SeqId, DecodeError> {
        let cfg = self.model.config().clone();
        req.sampling.validate()?;
        SketchEncoder::<B>::check_sketch(&cfg, &req.sketch)?;
        SketchEncoder::<B>::check_view(&cfg, req.view)?;
        vertex_occurrences(&req.kept)?;
        // kept + bos + eos must fit.
        if req.kept.len() + 2 > cfg.max_seq_len {
            return Err(DecodeError::SequenceTooLong {
                tokens: req.kept.len() + 2,
                max: cfg.max_seq_len,
            });
        }
        // The part with the fewest sequences (the first of those).
        let part = self
            .parts
            .iter_mut()
            .map(|p| p.get_mut().unwrap_or_else(PoisonError::into_inner))
            .min_by_key(|p| p.seqs.len())
            .expect("a batch has at least one part");
        let slot = match part.free.pop() {
            Some(s) => s,
            None => {
                part.slots += 1;
                self.model
                    .backend()
                    .kv_ensure_slots(&mut part.cache, part.slots);
                part.slots - 1
            }
        };
        let ids = AdditionModel::<B>::token_ids(&req.kept, &[]);
        self.model
            .prefill(&mut part.cache, slot, &req.sketch, req.view, &ids);
        let id = self.next_id;
        self.next_id += 1;
        part.seqs.push(Seq {
            id,
            slot,
            sampler: Sampler::new(req.sampling, cfg.vocab),
            grammar: Grammar::new(
                req.kept.len(),
                cfg.max_seq_len,
                req.max_faces,
                req.min_new_tokens,
            ),
            run: RunTracker::default(),
            use_spec: req.use_speculator,
            len: req.kept.len(),
            pending: [BOS, 0, 0],
            n_pending: 1,
        });
        Ok(id)
    }

    /// Removes (cancels) a sequence between steps.
    pub fn remove(&mut self, id: SeqId) -> Result<(), DecodeError> {
        for p in &mut self.parts {
            let part = p.get_mut().unwrap_or_else(PoisonError::into_inner);
            if let Some(i) = part.seqs.iter().position(|s| s.id == id) {
                let s = part.seqs.swap_remove(i);
                part.free.push(s.slot);
                return Ok(());
            }
        }
        Err(DecodeError::UnknownSequence(id))
    }

    /// Advances every live sequence by one step; returns one event per sequence.
    pub fn step(&mut self) -> &[SeqEvent] {
        self.events.clear();
        let model = &*self.model;
        let be = &**model.backend();
        let parts = &self.parts;
        let mut busy = 0;
        for p in parts {
            let mut p = lock(p);
            // A part that does not step this time reports nothing.
            p.events.clear();
            busy += usize::from(!p.seqs.is_empty());
        }
        if busy == 1 {
            // One part: its kernels use every thread.
            if let Some(p) = parts.iter().find(|p| !lock(p).seqs.is_empty()) {
                lock(p).step(model, be);
            }
        } else if busy > 1 {
            // Several: one part per thread, kernels inline (an empty part returns at once).
            be.run_parts(parts.len(), &|k, be_k| lock(&parts[k]).step(model, be_k));
        }
        for p in &self.parts {
            self.events.extend_from_slice(&lock(p).events);
        }
        &self.events
    }
}

impl<B: Backend> Part<B> {
    fn new(model: &AdditionModel<B>, nb: usize) -> Self {
        let be = &**model.backend();
        let cfg = model.config();
        let (d, v) = (cfg.d_model, cfg.vocab);
        let rows = 3 * nb;
        let capacity = cfg.prefix_len() + cfg.max_seq_len;
        let cache = be.kv_cache(
            model.decoder.layers(),
            cfg.n_heads,
            cfg.head_dim(),
            capacity,
            0,
        );
        Self {
            cache,
            slots: 0,
            free: Vec::with_capacity(nb),
            seqs: Vec::with_capacity(nb),
            x: be.tensor(rows, d),
            h: be.tensor(rows, d),
            scratch: Scratch::new(be, cfg, rows),
            last: be.tensor(nb, d),
            logits: be.tensor(nb, v),
            s0: be.tensor(nb, d),
            tmp: be.tensor(nb, d),
            s1: be.tensor(nb, d),
            s2: be.tensor(nb, d),
            host: vec![0.0; nb * v],
            ids: Vec::with_capacity(rows),
            flat: Vec::with_capacity(rows * 4),
            attn: Vec::with_capacity(nb),
            last_rows: Vec::with_capacity(nb),
            spec_rows: Vec::with_capacity(nb),
            spec_ids: Vec::with_capacity(nb),
            events: Vec::with_capacity(nb),
        }
    }

    /// One step of this part's sequences on `be`; leaves their events in `self.events`.
    fn step(&mut self, model: &AdditionModel<B>, be: &B) {
        self.events.clear();
        if self.seqs.is_empty() {
            return;
        }
        let cfg = model.config();
        let (p, v) = (cfg.prefix_len(), cfg.vocab);

        // 1. The pending rows of every sequence, in one decoder pass.
        self.ids.clear();
        self.attn.clear();
        self.last_rows.clear();
        let mut row = 0;
        for s in self.seqs.iter_mut() {
            for i in 0..s.n_pending {
                let t = s.pending[i];
                self.ids.push([
                    u32::from(t),
                    u32::from(s.run.next(t)),
                    1,
                    (s.len + i) as u32,
                ]);
            }
            self.attn.push(AttnSeq {
                slot: s.slot,
                row0: row,
                rows: s.n_pending,
                pos0: p + s.len,
                prefix: p,
            });
            row += s.n_pending;
            self.last_rows.push(row - 1);
            s.len += s.n_pending;
        }
        model
            .decoder
            .embed(be, &self.ids, &mut self.flat, &mut self.x);
        be.set_rows(&mut self.h, row);
        model.decoder.forward(
            be,
            &mut self.scratch,
            &mut self.x,
            &mut self.h,
            cfg.ln_eps,
            &mut self.cache,
            &self.attn,
        );

        // 2. Head logits at each sequence's last row.
        let n = self.seqs.len();
        be.gather_rows(&self.h, &self.last_rows, 1, &mut self.last);
        be.linear(
            &self.last,
            &model.head.w,
            None,
            Act::Identity,
            &mut self.logits,
        );
        if self.host.len() < n * v {
            self.host.resize(n * v, 0.0);
        }
        be.read(&self.logits, 0, &mut self.host[..n * v]);

        // 3. Sample; queue x coordinates for the speculator.
        self.spec_rows.clear();
        self.spec_ids.clear();
        for (i, s) in self.seqs.iter_mut().enumerate() {
            let logits = &mut self.host[i * v..(i + 1) * v];
            let mut ev = SeqEvent {
                id: s.id,
                tokens: [0; 3],
                n_tokens: 0,
                face: None,
                finished: None,
            };
            s.grammar.mask(logits);
            match s.sampler.sample(logits) {
                Err(_) => ev.finished = Some(FinishReason::NonFiniteLogits),
                Ok(EOS) => ev.finished = Some(s.grammar.finish_reason()),
                Ok(t) => {
                    ev.face = s.grammar.push(t);
                    ev.tokens[0] = t;
                    ev.n_tokens = 1;
                    s.pending[0] = t;
                    s.n_pending = 1;
                    if s.use_spec && is_coordinate(t) {
                        self.spec_rows.push(i);
                        self.spec_ids.push(u32::from(t));
                    }
                }
            }
            self.events.push(ev);
        }

        // 4. The speculator: y from (h, x), then z from (s1, y), for all queued rows at once.
        if !self.spec_rows.is_empty() {
            let ns = self.spec_rows.len();
            be.gather_rows(&self.last, &self.spec_rows, 1, &mut self.s0);
            for stage in 0..2 {
                let (input, output) = if stage == 0 {
                    (&self.s0, &mut self.s1)
                } else {
                    (&self.s1, &mut self.s2)
                };
                model.spec.stage(
                    be,
                    stage,
                    input,
                    &self.spec_ids,
                    &mut self.tmp,
                    output,
                    &mut self.logits,
                );
                be.read(&self.logits, 0, &mut self.host[..ns * v]);
                for (k, &i) in self.spec_rows.iter().enumerate() {
                    let s = &mut self.seqs[i];
                    let ev = &mut self.events[i];
                    let logits = &mut self.host[k * v..(k + 1) * v];
                    if ev.finished.is_some() {
                        // Keeps the row's input valid; the result is discarded.
                        self.spec_ids[k] = u32::from(COORD_OFFSET);
                        continue;
                    }
                    s.grammar.mask(logits);
                    match s.sampler.sample(logits) {
                        Ok(t) if is_coordinate(t) => {
                            ev.face = s.grammar.push(t);
                            ev.tokens[usize::from(ev.n_tokens)] = t;
                            ev.n_tokens += 1;
                            s.pending[stage + 1] = t;
                            s.n_pending = stage + 2;
                            self.spec_ids[k] = u32::from(t);
                        }
                        // The half-sampled vertex is dropped from the event.
                        _ => {
                            ev.finished = Some(FinishReason::NonFiniteLogits);
                            ev.n_tokens = 0;
                            ev.face = None;
                            self.spec_ids[k] = u32::from(COORD_OFFSET);
                        }
                    }
                }
            }
        }

        // 5. Finished sequences leave the batch.
        let mut i = 0;
        while i < self.seqs.len() {
            let id = self.seqs[i].id;
            let done = self
                .events
                .iter()
                .any(|e| e.id == id && e.finished.is_some());
            if done {
                let s = self.seqs.swap_remove(i);
                self.free.push(s.slot);
            } else {
                i += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::{HashMap, HashSet};

    use super::*;
    use crate::config::{Config, ModelType};
    use crate::random::write_random_model;
    use crate::weights::WeightDtype;
    use crate::CpuBackend;

    fn model() -> (tempfile::TempDir, Arc<AdditionModel<CpuBackend>>) {
        let mut c = Config::default_raw(ModelType::Addition);
        c.image_size = 32;
        c.patch_size = 8;
        c.d_model = 64;
        c.n_heads = 2;
        c.d_ff = 128;
        c.sketch_layers = 1;
        c.layers = 2;
        c.max_seq_len = 256;
        let dir = tempfile::tempdir().unwrap();
        write_random_model(dir.path(), &c, 5, WeightDtype::Bf16).unwrap();
        let be = Arc::new(CpuBackend::new(2));
        let m = Arc::new(AdditionModel::load(dir.path(), be).unwrap());
        (dir, m)
    }

    fn request(seed: u64, min_new_tokens: usize) -> AdditionRequest {
        let mut sketch = vec![0.0; 2 * 32 * 32];
        for i in 0..40 {
            let n = sketch.len();
            sketch[(seed as usize * 7 + i * 31) % n] = 1.0;
        }
        AdditionRequest {
            sketch,
            view: Some(ViewAngles {
                azimuth_deg: 15.0 * seed as f32 - 40.0,
                elevation_deg: 30.0,
            }),
            kept: Vec::new(),
            sampling: SamplingParams {
                temperature: 1.0,
                top_k: 20,
                top_p: 0.95,
                seed,
            },
            use_speculator: true,
            max_faces: usize::MAX,
            min_new_tokens,
        }
    }

    /// Runs `reqs` in one batch of `max_batch`, removing each after `stop[i]` tokens (or when
    /// it finishes); checks the events of every step; returns each request's tokens.
    fn run(
        model: &Arc<AdditionModel<CpuBackend>>,
        max_batch: usize,
        reqs: &[AdditionRequest],
        stop: &[usize],
    ) -> Vec<Vec<u16>> {
        let mut batch = DecodeBatch::new(Arc::clone(model), max_batch);
        let ids: Vec<SeqId> = reqs.iter().map(|r| batch.add(r).unwrap()).collect();
        let mut tokens: HashMap<SeqId, Vec<u16>> = HashMap::new();
        let mut live: HashSet<SeqId> = ids.iter().copied().collect();
        while !batch.is_empty() {
            assert_eq!(batch.len(), live.len());
            let events = batch.step().to_vec();
            // One event per live sequence, no more.
            let seen: HashSet<SeqId> = events.iter().map(|e| e.id).collect();
            assert_eq!(seen.len(), events.len(), "an id reported twice");
            assert_eq!(seen, live, "events do not match the live sequences");
            for ev in &events {
                let t = tokens.entry(ev.id).or_default();
                t.extend_from_slice(ev.tokens());
                let i = ids.iter().position(|&id| id == ev.id).unwrap();
                if ev.finished.is_some() {
                    live.remove(&ev.id);
                } else if t.len() >= stop[i] {
                    batch.remove(ev.id).unwrap();
                    live.remove(&ev.id);
                }
            }
        }
        ids.iter()
            .map(|id| tokens.remove(id).unwrap_or_default())
            .collect()
    }

    #[test]
    fn parts_report_each_live_sequence_once_and_keep_tokens_batch_independent() {
        let (_dir, model) = model();
        // Different lengths, so parts empty out at different steps.
        let stop = [9, 30, 60, 15, 45];
        let reqs: Vec<AdditionRequest> = (0..5).map(|i| request(i, stop[i as usize])).collect();
        let together = run(&model, 4, &reqs, &stop);
        for (i, r) in reqs.iter().enumerate() {
            let alone = run(&model, 1, std::slice::from_ref(r), &stop[i..=i]);
            assert_eq!(together[i], alone[0], "request {i}");
        }
    }
}

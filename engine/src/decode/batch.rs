//! Step-level continuous batching (text-generation-inference style): sequences join with
//! [`DecodeBatch::add`] (their prefix, sketch + kept mesh, prefilled in one pass into a cache
//! slot), every [`DecodeBatch::step`] advances all live sequences by one vertex (speculator)
//! or one token, and finished ones leave at the end of the step; [`DecodeBatch::remove`]
//! cancels one between steps.
//!
//! The batch is split into parts, as many as the backend runs at once
//! ([`Backend::parallel_parts`]: the CPU backend's threads); a sequence joins the part with
//! the fewest sequences, its cache slot in that part's cache, and moves to another part (its
//! keys and values copied over) when the parts have come to differ by two or more sequences
//! ([`DecodeBatch::step`]). A step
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
//!
//! Sequences with the same prefix (sketch, view and kept tokens: the candidates of one
//! request) prefill it once: a joining sequence whose prefix a slot of the batch already
//! holds (a live sequence's, or a free slot's not yet reused) takes that slot's keys and
//! values ([`Backend::kv_copy_prefix`], or the free slot itself) instead of running the
//! sketch encoder and the decoder over its prefix again. The copy is of the very numbers its
//! own prefill would have written (a row's numbers do not depend on the batch), so its
//! tokens are the same; [`DecodeBatch::set_prefix_sharing`] turns this off. The CPU backend
//! also knows which slots hold copies of one prefill and, at every step, reads that
//! prefix's keys and values once for all of a part's candidates instead of once each
//! (`backend/cpu/attention.rs`), with the same numbers.
//!
//! A step that fails on the backend ([`DecodeError::Backend`]) ends every live sequence of
//! the batch: their caches may be half-written, so none of them can continue. The batch stays
//! usable for new sequences where the backend itself still is.

use std::sync::{Arc, Mutex, PoisonError};

use crate::backend::{Act, AttnSeq, Backend, BackendError, BackendResult};
use crate::conditioning::ViewAngles;
use crate::decode::constraint::Constraint;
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
    /// Where generated vertices may lie on the grid (see [`Constraint`]); `None`: anywhere.
    /// Shared by the candidates of a request.
    pub constraint: Option<Constraint>,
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

/// What a slot's cache holds before the generated tokens: the prefix of the sequence
/// prefilled into it. Sketch and view are compared bit for bit.
#[derive(Debug, PartialEq, Eq)]
struct Prefix {
    sketch: Vec<u32>,
    view: Option<[u32; 2]>,
    kept: Vec<u16>,
}

impl Prefix {
    fn of(req: &AdditionRequest) -> Prefix {
        Prefix {
            sketch: req.sketch.iter().map(|x| x.to_bits()).collect(),
            view: req
                .view
                .map(|v| [v.azimuth_deg.to_bits(), v.elevation_deg.to_bits()]),
            kept: req.kept.clone(),
        }
    }
}

/// How a joining sequence's cache slot gets its prefix.
enum Fill {
    /// A free slot of its part already holds it.
    Reuse(usize),
    /// Copied from (part, slot).
    Copy(usize, usize),
    /// Prefilled.
    Prefill,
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
    share_prefixes: bool,
    prefills: usize,
    moves: usize,
}

/// One part of a batch: its sequences, their cache and the scratch of their steps.
///
/// A step's rows are every sequence's pending tokens back to back; the device tensors are
/// sized for `3 * max_batch` such rows (or `max_batch` where there is one row per sequence).
#[derive(Debug)]
struct Part<B: Backend> {
    /// Keys and values of every slot of this part.
    cache: B::KvCache,
    /// Slots the cache holds.
    slots: usize,
    /// Slots no sequence uses.
    free_slots: Vec<usize>,
    /// The prefix each slot's cache holds (`None`: unknown, e.g. after a failed prefill).
    slot_prefix: Vec<Option<Arc<Prefix>>>,
    seqs: Vec<Seq>,
    /// The decoder's residual stream over the step's rows (starts as their embeddings).
    stream: B::Tensor,
    /// `ln_f(stream)` after the decoder: the hidden state of every row.
    hidden: B::Tensor,
    scratch: Scratch<B>,
    /// The hidden state at each sequence's last row, `[seqs, d]` (the head's input).
    last_hidden: B::Tensor,
    /// Head or speculator logits, `[seqs, vocab]`.
    logits: B::Tensor,
    /// The speculator's input: `last_hidden` of the sequences that sampled an x coordinate.
    spec_input: B::Tensor,
    /// The speculator stage's projection before mixing (scratch).
    spec_proj: B::Tensor,
    /// The speculator's state after stage 0 (it predicts y) and after stage 1 (z).
    spec_state_y: B::Tensor,
    spec_state_z: B::Tensor,
    /// Logits read back to the host for sampling.
    host_logits: Vec<f32>,
    /// The embedding ids of the step's rows, and the same flattened for the backend.
    row_ids: Vec<TokenIds>,
    flat_ids: Vec<u32>,
    /// Each sequence's rows in the attention call.
    attn_seqs: Vec<AttnSeq>,
    /// Index of each sequence's last row.
    last_rows: Vec<usize>,
    /// Sequences (indices into `seqs`) the speculator runs for, and the token each fed it
    /// last (x, then y).
    spec_seqs: Vec<usize>,
    spec_tokens: Vec<u32>,
    events: Vec<SeqEvent>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl<B: Backend> DecodeBatch<B> {
    /// An empty batch with scratch for `max_batch` sequences.
    pub fn new(model: Arc<AdditionModel<B>>, max_batch: usize) -> Result<Self, DecodeError> {
        let be = &**model.backend();
        let nb = max_batch.max(1);
        let n_parts = be.parallel_parts().clamp(1, nb);
        let parts = (0..n_parts)
            .map(|_| Part::new(&model, nb).map(Mutex::new))
            .collect::<BackendResult<_>>()?;
        Ok(Self {
            parts,
            next_id: 0,
            events: Vec::with_capacity(nb),
            share_prefixes: true,
            prefills: 0,
            moves: 0,
            model,
        })
    }

    /// Whether sequences with the same prefix prefill it once (the default) or each its own
    /// (see the module docs; the tokens are the same either way).
    pub fn set_prefix_sharing(&mut self, on: bool) {
        self.share_prefixes = on;
    }

    /// Prefills run so far: sequences that joined without a shared prefix.
    pub fn prefills(&self) -> usize {
        self.prefills
    }

    /// Sequences moved between parts so far to even them out (see [`Self::step`]).
    pub fn moves(&self) -> usize {
        self.moves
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
        let k = (0..self.parts.len())
            .min_by_key(|&k| lock(&self.parts[k]).seqs.len())
            .expect("a batch has at least one part");
        let (prefix, fill) = self.find_prefix(k, req);
        let positions = cfg.prefix_len() + req.kept.len();
        let be = &**self.model.backend();
        let parts = &self.parts;
        let mut part = lock(&parts[k]);
        let slot = match fill {
            Fill::Reuse(slot) => {
                part.free_slots.retain(|&s| s != slot);
                slot
            }
            _ => part.take_slot(be)?,
        };
        let filled = match fill {
            Fill::Reuse(_) => Ok(()),
            Fill::Copy(j, src) if j == k => {
                be.kv_copy_prefix(None, src, &mut part.cache, slot, positions)
            }
            Fill::Copy(j, src) => {
                // Another part's mutex: never the one held.
                let from = lock(&parts[j]);
                be.kv_copy_prefix(Some(&from.cache), src, &mut part.cache, slot, positions)
            }
            Fill::Prefill => {
                self.prefills += 1;
                let ids = AdditionModel::<B>::token_ids(&req.kept, &[]);
                self.model
                    .prefill(&mut part.cache, slot, &req.sketch, req.view, &ids)
                    .map(drop)
            }
        };
        if let Err(e) = filled {
            part.free_slots.push(slot);
            return Err(e.into());
        }
        part.slot_prefix[slot] = prefix;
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
            )
            .with_constraint(req.constraint.clone()),
            run: RunTracker::default(),
            use_spec: req.use_speculator,
            len: req.kept.len(),
            pending: [BOS, 0, 0],
            n_pending: 1,
        });
        Ok(id)
    }

    /// Where a sequence joining part `k` finds its prefix, and the prefix to record for its
    /// slot (`None` with sharing off).
    fn find_prefix(&self, k: usize, req: &AdditionRequest) -> (Option<Arc<Prefix>>, Fill) {
        if !self.share_prefixes {
            return (None, Fill::Prefill);
        }
        let want = Prefix::of(req);
        let mut copy = None;
        for (j, p) in self.parts.iter().enumerate() {
            let p = lock(p);
            for (slot, held) in p.slot_prefix.iter().enumerate() {
                let Some(held) = held.as_ref().filter(|h| ***h == want) else {
                    continue;
                };
                if j == k && p.free_slots.contains(&slot) {
                    return (Some(Arc::clone(held)), Fill::Reuse(slot));
                }
                if copy.is_none() {
                    copy = Some((Arc::clone(held), j, slot));
                }
            }
        }
        match copy {
            Some((held, j, slot)) => (Some(held), Fill::Copy(j, slot)),
            None => (Some(Arc::new(want)), Fill::Prefill),
        }
    }

    /// Removes (cancels) a sequence between steps.
    pub fn remove(&mut self, id: SeqId) -> Result<(), DecodeError> {
        for p in &mut self.parts {
            let part = p.get_mut().unwrap_or_else(PoisonError::into_inner);
            if let Some(i) = part.seqs.iter().position(|s| s.id == id) {
                let s = part.seqs.swap_remove(i);
                part.free_slots.push(s.slot);
                return Ok(());
            }
        }
        Err(DecodeError::UnknownSequence(id))
    }

    /// Advances every live sequence by one step; returns one event per sequence. On a
    /// backend error every live sequence is dropped (see the module docs).
    ///
    /// First the parts are evened out: a step takes as long as its busiest part, and as
    /// sequences finish (a request's candidates end at different lengths) the parts they
    /// joined grow unequal, one thread decoding three sequences while the other waits with
    /// one. While two parts differ by two or more sequences, the shortest sequence of the
    /// fuller one moves to the emptier one: its keys and values are copied into a slot of
    /// that part's cache, and its sampler, grammar and pending tokens go with it. A row's
    /// numbers do not depend on its part, so its tokens are the same.
    pub fn step(&mut self) -> Result<&[SeqEvent], DecodeError> {
        self.rebalance();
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
        let stepped = if busy == 1 {
            // One part: its kernels use every thread.
            match parts.iter().find(|p| !lock(p).seqs.is_empty()) {
                Some(p) => lock(p).step(model, be),
                None => Ok(()),
            }
        } else if busy > 1 {
            // Several: one part per thread, kernels inline (an empty part returns at once).
            be.run_parts(parts.len(), &|k, be_k| lock(&parts[k]).step(model, be_k))
        } else {
            Ok(())
        };
        if let Err(e) = stepped {
            for p in &self.parts {
                lock(p).drop_all();
            }
            return Err(DecodeError::Backend(e));
        }
        for p in &self.parts {
            self.events.extend_from_slice(&lock(p).events);
        }
        Ok(&self.events)
    }
}

impl<B: Backend> DecodeBatch<B> {
    fn rebalance(&mut self) {
        while self.parts.len() > 1 {
            let counts: Vec<usize> = self.parts.iter().map(|p| lock(p).seqs.len()).collect();
            let (Some(full), Some(empty)) = (
                (0..counts.len()).max_by_key(|&k| (counts[k], std::cmp::Reverse(k))),
                (0..counts.len()).min_by_key(|&k| counts[k]),
            ) else {
                return;
            };
            if counts[full] < counts[empty] + 2 {
                return;
            }
            // A failed copy leaves both parts as they were: the batch stays correct, only
            // unbalanced, so the step goes on without the move.
            if self.move_one(full, empty).is_err() {
                return;
            }
            self.moves += 1;
        }
    }

    /// Moves the sequence with the fewest positions (the cheapest copy) from part `from` to
    /// part `to`.
    fn move_one(&mut self, from: usize, to: usize) -> BackendResult<()> {
        let prefix_len = self.model.config().prefix_len();
        let be = &**self.model.backend();
        let (mut a, mut b) = (lock(&self.parts[from]), lock(&self.parts[to]));
        let Some(i) = (0..a.seqs.len()).min_by_key(|&i| a.seqs[i].len) else {
            return Ok(());
        };
        let slot = b.take_slot(be)?;
        let src = a.seqs[i].slot;
        let positions = prefix_len + a.seqs[i].len;
        if let Err(e) = be.kv_copy_prefix(Some(&a.cache), src, &mut b.cache, slot, positions) {
            b.free_slots.push(slot);
            return Err(e);
        }
        b.slot_prefix[slot] = a.slot_prefix[src].clone();
        let mut seq = a.seqs.swap_remove(i);
        // The old slot still holds the prefix: a sequence joining with it may reuse it.
        a.free_slots.push(src);
        seq.slot = slot;
        b.seqs.push(seq);
        Ok(())
    }
}

impl<B: Backend> Part<B> {
    fn new(model: &AdditionModel<B>, nb: usize) -> BackendResult<Self> {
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
        )?;
        Ok(Self {
            cache,
            slots: 0,
            free_slots: Vec::with_capacity(nb),
            slot_prefix: Vec::with_capacity(nb),
            seqs: Vec::with_capacity(nb),
            stream: be.tensor(rows, d)?,
            hidden: be.tensor(rows, d)?,
            scratch: Scratch::new(be, cfg, rows)?,
            last_hidden: be.tensor(nb, d)?,
            logits: be.tensor(nb, v)?,
            spec_input: be.tensor(nb, d)?,
            spec_proj: be.tensor(nb, d)?,
            spec_state_y: be.tensor(nb, d)?,
            spec_state_z: be.tensor(nb, d)?,
            host_logits: vec![0.0; nb * v],
            row_ids: Vec::with_capacity(rows),
            flat_ids: Vec::with_capacity(rows * 4),
            attn_seqs: Vec::with_capacity(nb),
            last_rows: Vec::with_capacity(nb),
            spec_seqs: Vec::with_capacity(nb),
            spec_tokens: Vec::with_capacity(nb),
            events: Vec::with_capacity(nb),
        })
    }

    /// A slot for a sequence about to fill it: a free one, else a new one. Its prefix is
    /// unknown until filled.
    fn take_slot(&mut self, be: &B) -> BackendResult<usize> {
        let slot = match self.free_slots.pop() {
            Some(s) => s,
            None => {
                let n = self.slots + 1;
                be.kv_ensure_slots(&mut self.cache, n)?;
                self.slots = n;
                self.slot_prefix.push(None);
                n - 1
            }
        };
        self.slot_prefix[slot] = None;
        Ok(slot)
    }

    /// Ends every sequence without an event (after a failed step) and frees their slots,
    /// whose caches are no longer trusted to hold their prefixes.
    fn drop_all(&mut self) {
        self.events.clear();
        self.slot_prefix.iter_mut().for_each(|p| *p = None);
        for s in self.seqs.drain(..) {
            self.free_slots.push(s.slot);
        }
    }

    /// One step of this part's sequences on `be`; leaves their events in `self.events`.
    fn step(&mut self, model: &AdditionModel<B>, be: &B) -> Result<(), BackendError> {
        self.events.clear();
        if self.seqs.is_empty() {
            return Ok(());
        }
        let cfg = model.config();
        let (p, v) = (cfg.prefix_len(), cfg.vocab);

        // 1. The pending rows of every sequence, in one decoder pass.
        self.row_ids.clear();
        self.attn_seqs.clear();
        self.last_rows.clear();
        let mut row = 0;
        for s in self.seqs.iter_mut() {
            for i in 0..s.n_pending {
                let t = s.pending[i];
                self.row_ids.push([
                    u32::from(t),
                    u32::from(s.run.next(t)),
                    1,
                    (s.len + i) as u32,
                ]);
            }
            self.attn_seqs.push(AttnSeq {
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
            .embed(be, &self.row_ids, &mut self.flat_ids, &mut self.stream)?;
        be.set_rows(&mut self.hidden, row)?;
        model.decoder.forward(
            be,
            &mut self.scratch,
            &mut self.stream,
            &mut self.hidden,
            cfg.ln_eps,
            &mut self.cache,
            &self.attn_seqs,
        )?;

        // 2. Head logits at each sequence's last row.
        let n = self.seqs.len();
        be.gather_rows(&self.hidden, &self.last_rows, 1, &mut self.last_hidden)?;
        be.linear(
            &self.last_hidden,
            &model.head.w,
            None,
            Act::Identity,
            &mut self.logits,
        )?;
        if self.host_logits.len() < n * v {
            self.host_logits.resize(n * v, 0.0);
        }
        be.read(&self.logits, 0, &mut self.host_logits[..n * v])?;

        // 3. Sample; queue x coordinates for the speculator.
        self.spec_seqs.clear();
        self.spec_tokens.clear();
        for (i, s) in self.seqs.iter_mut().enumerate() {
            let logits = &mut self.host_logits[i * v..(i + 1) * v];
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
                        self.spec_seqs.push(i);
                        self.spec_tokens.push(u32::from(t));
                    }
                }
            }
            self.events.push(ev);
        }

        // 4. The speculator: y from (h, x), then z from (s1, y), for all queued rows at once.
        if !self.spec_seqs.is_empty() {
            let ns = self.spec_seqs.len();
            be.gather_rows(&self.last_hidden, &self.spec_seqs, 1, &mut self.spec_input)?;
            for stage in 0..2 {
                let (input, output) = if stage == 0 {
                    (&self.spec_input, &mut self.spec_state_y)
                } else {
                    (&self.spec_state_y, &mut self.spec_state_z)
                };
                model.spec.stage(
                    be,
                    stage,
                    input,
                    &self.spec_tokens,
                    &mut self.spec_proj,
                    output,
                    &mut self.logits,
                )?;
                be.read(&self.logits, 0, &mut self.host_logits[..ns * v])?;
                for (k, &i) in self.spec_seqs.iter().enumerate() {
                    let s = &mut self.seqs[i];
                    let ev = &mut self.events[i];
                    let logits = &mut self.host_logits[k * v..(k + 1) * v];
                    if ev.finished.is_some() {
                        // Keeps the row's input valid; the result is discarded.
                        self.spec_tokens[k] = u32::from(COORD_OFFSET);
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
                            self.spec_tokens[k] = u32::from(t);
                        }
                        // The half-sampled vertex is dropped from the event.
                        _ => {
                            ev.finished = Some(FinishReason::NonFiniteLogits);
                            ev.n_tokens = 0;
                            ev.face = None;
                            self.spec_tokens[k] = u32::from(COORD_OFFSET);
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
                self.free_slots.push(s.slot);
            } else {
                i += 1;
            }
        }
        Ok(())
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
            constraint: None,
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
        run_shared(model, max_batch, reqs, stop, true).0
    }

    /// [`run`] with prefix sharing on or off; also returns the prefills the batch ran.
    fn run_shared(
        model: &Arc<AdditionModel<CpuBackend>>,
        max_batch: usize,
        reqs: &[AdditionRequest],
        stop: &[usize],
        share: bool,
    ) -> (Vec<Vec<u16>>, usize) {
        let mut batch = DecodeBatch::new(Arc::clone(model), max_batch).unwrap();
        batch.set_prefix_sharing(share);
        let ids: Vec<SeqId> = reqs.iter().map(|r| batch.add(r).unwrap()).collect();
        let mut tokens: HashMap<SeqId, Vec<u16>> = HashMap::new();
        let mut live: HashSet<SeqId> = ids.iter().copied().collect();
        while !batch.is_empty() {
            assert_eq!(batch.len(), live.len());
            let events = batch.step().unwrap().to_vec();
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
        let prefills = batch.prefills();
        let tokens = ids
            .iter()
            .map(|id| tokens.remove(id).unwrap_or_default())
            .collect();
        (tokens, prefills)
    }

    /// A valid kept body of `vertices` distinct vertices in one run.
    fn kept(vertices: usize) -> Vec<u16> {
        (0..vertices)
            .flat_map(|i| {
                [
                    (i % 128) as u16 + COORD_OFFSET,
                    ((i * 7 + i / 128) % 128) as u16 + COORD_OFFSET,
                    (i / 128) as u16 + COORD_OFFSET,
                ]
            })
            .collect()
    }

    #[test]
    fn candidates_sharing_a_prefix_prefill_it_once_and_sample_the_same_tokens() {
        let (_dir, model) = model();
        // The candidates of one request: one sketch, view and kept mesh, their own seeds.
        let base = AdditionRequest {
            kept: kept(20),
            ..request(3, 0)
        };
        let cands: Vec<AdditionRequest> = (0..6)
            .map(|c| AdditionRequest {
                sampling: SamplingParams {
                    seed: 100 + c,
                    ..base.sampling
                },
                min_new_tokens: 5 * c as usize,
                ..base.clone()
            })
            .collect();
        let stop = [12, 40, 25, 60, 18, 33];
        let (shared, shared_prefills) = run_shared(&model, 8, &cands, &stop, true);
        let (own, own_prefills) = run_shared(&model, 8, &cands, &stop, false);
        assert_eq!(shared_prefills, 1, "one prefill for one shared prefix");
        assert_eq!(own_prefills, cands.len());
        assert_eq!(shared, own);
        for (i, r) in cands.iter().enumerate() {
            let alone = run(&model, 1, std::slice::from_ref(r), &stop[i..=i]);
            assert_eq!(shared[i], alone[0], "candidate {i}");
            assert!(!alone[0].is_empty());
        }
    }

    #[test]
    fn a_joining_sequence_reuses_a_finished_slot_and_other_prefixes_still_prefill() {
        let (_dir, model) = model();
        let a = AdditionRequest {
            kept: kept(12),
            ..request(1, 0)
        };
        // Same sketch, other kept mesh: a different prefix.
        let b = AdditionRequest {
            kept: kept(13),
            ..a.clone()
        };
        let mut batch = DecodeBatch::new(Arc::clone(&model), 2).unwrap();
        let first = batch.add(&a).unwrap();
        let other = batch.add(&b).unwrap();
        assert_eq!(batch.prefills(), 2);
        batch.remove(first).unwrap();
        batch.remove(other).unwrap();
        // Both slots are free and still hold their prefixes.
        let again = AdditionRequest {
            sampling: SamplingParams {
                seed: 9,
                ..a.sampling
            },
            ..a.clone()
        };
        batch.add(&again).unwrap();
        batch.add(&b).unwrap();
        assert_eq!(batch.prefills(), 2, "free slots with the prefix are reused");
        let mut tokens = Vec::new();
        for _ in 0..20 {
            for ev in batch.step().unwrap() {
                if ev.id == 2 {
                    tokens.extend_from_slice(ev.tokens());
                }
            }
        }
        let alone = run(&model, 1, std::slice::from_ref(&again), &[tokens.len()]);
        assert_eq!(tokens, alone[0]);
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

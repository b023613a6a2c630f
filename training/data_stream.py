"""The training data order: a resumable stream of length-bucketed batches, with a curriculum.

Epoch ``e`` reads the samples in a seeded permutation (``default_rng([seed, e])``). The stream
takes them in that order into pools of up to ``pool`` samples, sorts a pool by length, packs it
greedily under the token budget (``batch * (prefix + longest) <= batch_tokens``, as
``shards.make_batches``) and hands out the pool's batches in a seeded shuffled order. Its whole
state is ``(epoch, index into the permutation, the pool's batches not yet handed out)``:
``state_dict()`` / ``load_state_dict()`` carry it through a checkpoint, so a resumed run gets
exactly the batches the uninterrupted run would have got.

Curriculum (optional): a sample is either from scratch (``M_k`` empty, the shard's ``scratch``
flag) or an edit. From-scratch samples are always taken; an edit sample at permutation position
``j`` is taken when a fixed per-position uniform draw is below ``edit_share(t)``, which rises
linearly from ``start`` at supervised token 0 to 1 at ``ramp_tokens`` (``t`` is the run's
supervised-token count when the sample enters its pool, projected by the supervised tokens of
the samples already taken into that pool). An edit sample passed over is not seen in that epoch.
After the ramp every sample of every epoch is taken.
"""

from __future__ import annotations

import numpy as np


class Curriculum:
    """Edit samples phased in over the first ``ramp_tokens`` supervised tokens."""

    def __init__(self, start: float, ramp_tokens: int):
        if not 0.0 <= start <= 1.0:
            raise ValueError(f"curriculum start {start} is outside [0, 1]")
        self.start, self.ramp_tokens = float(start), int(ramp_tokens)

    def edit_share(self, tokens: float) -> float:
        if self.ramp_tokens <= 0 or tokens >= self.ramp_tokens:
            return 1.0
        return self.start + (1.0 - self.start) * max(tokens, 0.0) / self.ramp_tokens


class BatchStream:
    """See the module doc. ``lengths[i]`` is sample ``i``'s layout length (without the prefix),
    ``supervised[i]`` its supervised-token count, ``eligible`` the samples that may be used
    (those that fit ``max_seq_len``), ``scratch[i]`` whether it is from scratch."""

    def __init__(self, lengths, supervised, eligible, scratch, batch_tokens: int, n_prefix: int,
                 seed: int, curriculum: Curriculum | None = None, pool: int = 4096):
        self.lengths = np.asarray(lengths, np.int64)
        self.supervised = np.asarray(supervised, np.int64)
        self.eligible = np.asarray(eligible, bool)
        self.scratch = np.asarray(scratch, bool)
        if not self.eligible.any():
            raise ValueError("no eligible sample")
        self.batch_tokens, self.n_prefix = int(batch_tokens), int(n_prefix)
        self.seed, self.pool, self.curriculum = int(seed), int(pool), curriculum
        self.epoch, self.index, self.pending = 0, 0, []
        self._perm_epoch, self._perm, self._draw = None, None, None

    # ---- state ----------------------------------------------------------------------------

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "index": self.index,
                "pending": [list(map(int, b)) for b in self.pending],
                "seed": self.seed, "pool": self.pool, "batch_tokens": self.batch_tokens,
                "count": len(self.lengths)}

    def load_state_dict(self, st: dict) -> None:
        for k in ("seed", "pool", "batch_tokens"):
            if int(st[k]) != getattr(self, k):
                raise ValueError(f"data stream: checkpoint has {k} {st[k]}, this run "
                                 f"{getattr(self, k)}")
        if int(st["count"]) != len(self.lengths):
            raise ValueError(f"data stream: checkpoint was over {st['count']} samples, this "
                             f"dataset has {len(self.lengths)}")
        self.epoch, self.index = int(st["epoch"]), int(st["index"])
        self.pending = [list(map(int, b)) for b in st["pending"]]

    # ---- batches --------------------------------------------------------------------------

    def _epoch_order(self):
        if self._perm_epoch != self.epoch:
            rng = np.random.default_rng([self.seed, self.epoch])
            self._perm = rng.permutation(len(self.lengths))
            self._draw = np.random.default_rng([self.seed, self.epoch, 1]).random(
                len(self.lengths))
            self._perm_epoch = self.epoch
        return self._perm, self._draw

    def _fill(self, tokens: float) -> None:
        """Forms the next pool (moving to the next epoch when this one is used up)."""
        empty_epochs = 0
        while not self.pending:
            perm, draw = self._epoch_order()
            if self.index >= len(perm):
                self.epoch, self.index = self.epoch + 1, 0
                empty_epochs += 1
                if empty_epochs > 1:
                    raise ValueError("the curriculum takes no sample in a whole epoch "
                                     "(no from-scratch sample and an edit share of 0)")
                continue
            start = self.index
            chosen, projected = [], float(tokens)
            while self.index < len(perm) and len(chosen) < self.pool:
                j = self.index
                i = int(perm[j])
                self.index += 1
                if not self.eligible[i]:
                    continue
                if (self.curriculum is not None and not self.scratch[i]
                        and draw[j] >= self.curriculum.edit_share(projected)):
                    continue
                chosen.append(i)
                projected += int(self.supervised[i])
            if not chosen:
                continue
            empty_epochs = 0
            self.pending = self._pack(chosen, start)

    def _pack(self, chosen: list, start: int) -> list:
        chosen = np.asarray(chosen, np.int64)
        chosen = chosen[np.argsort(self.lengths[chosen], kind="stable")]
        batches, cur, cur_max = [], [], 0
        for i in chosen:
            n = int(self.lengths[i]) + self.n_prefix
            new_max = max(cur_max, n)
            if cur and new_max * (len(cur) + 1) > self.batch_tokens:
                batches.append(cur)
                cur, new_max = [], n
            cur.append(int(i))
            cur_max = new_max
        if cur:
            batches.append(cur)
        order = np.random.default_rng([self.seed, self.epoch, start, 2]).permutation(len(batches))
        return [batches[k] for k in order]

    def next_batch(self, tokens: float) -> list:
        """The next batch's sample indices; ``tokens`` = supervised tokens seen so far."""
        self._fill(tokens)
        return self.pending.pop(0)

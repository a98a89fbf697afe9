"""Gato deployed as a prompted control policy (paper §2.4, figure 3), batched over environments.

Per environment (a batch *row*) the context is ``prompt + the current episode's timesteps``; each step appends
the tokenized observation and the separator, then samples the action tokens one at a time (or all at once,
appendix G), each restricted to its dimension's id range (:mod:`gato.evaluate.sampling`; logits are computed
for action ids only), decodes them with :meth:`TimestepSpec.decode_action` and appends them to the context.

KV cache. A step's first action token comes from one forward over ``[previous step's last action token,
observation, '|']``, every further one from a one-token forward. A token's keys/values depend only on the
tokens it attends to and its index in the row's window (rotary positions), not on the cache column: rows
of different lengths share one cache through ``valid=False`` padding, and a row's tokens can be rewritten or
re-packed (:meth:`KVCache.write_row`, :meth:`KVCache.compact`) without touching other rows.

Window overflow (defined behaviour). No forward sees more than ``max_context`` tokens of a row. When its next
step would not fit, the oldest *whole* timesteps of its episode are dropped until the episode part holds at
most ``overflow_keep`` of the room the prompt leaves (so re-prefills are rare), and that row alone is
re-prefilled: the task's cached prompt keys/values, then one forward over the kept timesteps of the cut rows.
Logits equal a full recompute over the same window (tested), and a row's window depends only on its own
episode, never on the batch. This matches training (windows start at timestep boundaries, positions are local
to a timestep, and prompted sequences, §2.3, are a prompt followed by a window of the episode). The paper
deployed with Transformer-XL memory instead (§2.4), whose logits match no recompute.

Parallel action sampling (appendix G): with zeroed action input embeddings (``config.zero_action_inputs``),
the step's chunk ends with A placeholder action tokens; the logits at the separator and the first A-1
placeholders give all A action tokens in one forward, and the placeholders' keys/values equal those of the
sampled tokens, so the cache needs no fix-up.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from gato.evaluate.context import (
    TaskContext,
    action_sequence,
    index_tree,
    left_padded_batch,
    split_targets,
    stack_trees,
    token_batch,
    tokenize_observations,
)
from gato.evaluate.sampling import DECODES, sample_restricted
from gato.tokenizers.constants import CONTINUOUS_OFFSET
from gato.tokenizers.sequence import TokenSequence, collate
from gato.tokenizers.spec import KINDS, TimestepSpec


class _Task:
    def __init__(self, ctx: TaskContext):
        self.spec, self.text_tokenizer = ctx.spec, ctx.text_tokenizer
        self.prompt = ctx.prompt if ctx.prompt is not None and len(ctx.prompt) else TokenSequence.empty()
        lo, hi = ctx.spec.action_token_ranges()
        self.lo, self.hi, self.n_act = torch.from_numpy(lo), torch.from_numpy(hi), len(lo)
        self.kinds = torch.tensor([KINDS[f.kind] for f in ctx.spec.action_fields for _ in range(f.size)])
        self.kv: tuple[torch.Tensor, torch.Tensor] | None = None


class _Row:
    def __init__(self):
        self.task: str | None = None
        self.hist: deque[TokenSequence] = deque()  # whole timesteps of the episode kept in the window
        self.pending = TokenSequence.empty()  # tokens of the window not yet in the cache
        self.stale = True  # the cache holds nothing valid for this row
        self.steps = 0
        self.gen: torch.Generator | None = None


class BatchedPolicy:
    """``batch_size`` rows, each acting in one of ``tasks`` (rows of different tasks share every forward).

    ``reset(rows, task, seeds)`` starts episodes, ``step({row: observation})`` returns ``{row: action}``.
    ``use_cache=False`` recomputes the whole window for every token (reference and benchmark).
    ``trace=True`` records ``(row, window, logits)`` for every sampled token (tests).
    """

    def __init__(self, model, tasks: dict[str, TaskContext], *, batch_size: int = 1, temperature: float = 0.0,
                 parallel_actions: bool = False, max_context: int = 1024, use_cache: bool = True,
                 overflow_keep: float = 0.5, seed: int = 0, trace: bool = False, precision: str = "fp32",
                 continuous_decode: str = "median"):  # fmt: skip
        if continuous_decode not in DECODES:
            raise ValueError(f"continuous_decode={continuous_decode!r} must be one of {DECODES}")
        self.continuous_decode = continuous_decode
        if batch_size < 1 or max_context < 2:
            raise ValueError(f"batch_size={batch_size} must be >= 1 and max_context={max_context} >= 2")
        if not 0.0 <= overflow_keep <= 1.0:
            raise ValueError(f"overflow_keep={overflow_keep} must be in [0, 1]")
        if temperature < 0:
            raise ValueError(f"temperature={temperature} must be >= 0 (0 = greedy)")
        if precision not in ("auto", "fp32", "bf16"):
            raise ValueError(f"precision={precision!r} must be 'auto', 'fp32' or 'bf16'")
        if parallel_actions and not model.config.zero_action_inputs:
            raise ValueError(
                "parallel_actions needs a model trained with config.zero_action_inputs=True (appendix G): "
                "otherwise the placeholder action inputs differ from what the model saw in training"
            )
        self.model = model.eval()
        self.device = next(model.parameters()).device
        if precision == "auto":  # bf16 where the device runs it natively (gato.utils.precision)
            from gato.utils.precision import resolve_precision

            precision = resolve_precision(precision, self.device)[0]
        # bf16: forwards under autocast (as in training) with bf16 caches, so no per-layer cast of the cache
        self.precision = precision
        self._cache_dtype = torch.bfloat16 if precision == "bf16" else None
        self.tasks = {k: _Task(c) for k, c in tasks.items()}
        # logits only over the ids some action can take (~10^3 of ~3.3*10^4): column i is id vocab_lo + i
        self.vocab_lo = min(int(t.lo.min()) for t in self.tasks.values()) if self.tasks else 0
        self.vocab_hi = max(int(t.hi.max()) for t in self.tasks.values()) if self.tasks else 1
        for k, t in self.tasks.items():
            if len(t.prompt) >= max_context:
                raise ValueError(
                    f"task {k!r}: prompt of {len(t.prompt)} tokens leaves no room in max_context={max_context} "
                    "(lower --prompt-tokens or raise --max-context)"
                )
        self.batch_size, self.temperature, self.parallel = batch_size, float(temperature), bool(parallel_actions)
        self.max_context, self.overflow_keep, self.seed = int(max_context), float(overflow_keep), int(seed)
        # twice the window (+ the longest action, fed after the chunk): rows of different chunk lengths leave
        # padding slots, freed by compact(); after it the cache holds <= max_context + 1 keys per row
        a_max = max((t.n_act for t in self.tasks.values()), default=1)
        self.cache = self._new_cache(batch_size, 2 * max_context + a_max) if use_cache else None
        self.rows = [_Row() for _ in range(batch_size)]
        self.trace: list | None = [] if trace else None
        # cuts: windows cut at overflow; prefills: cut rows re-prefilled (some timesteps kept); prefill_forwards:
        # forwards spent on prompts and re-prefills; compactions: cache re-packings (no forward)
        self.stats = {"forwards": 0, "tokens": 0, "cuts": 0, "prefills": 0, "prefill_forwards": 0,
                      "prompt_installs": 0, "compactions": 0}  # fmt: skip
        self._episodes = 0

    # ---- episodes --------------------------------------------------------------------------------------
    def reset(self, rows, task: str, seeds=None) -> None:
        """Start a new episode of ``task`` on ``rows``; ``seeds`` seed each row's sampling generator."""
        if task not in self.tasks:
            raise ValueError(f"unknown task {task!r}; policy tasks: {sorted(self.tasks)}")
        rows = list(rows)
        for i, r in enumerate(rows):
            row = self._row(r)
            row.task, row.hist, row.pending, row.stale, row.steps = task, deque(), TokenSequence.empty(), True, 0
            if seeds is not None:
                s = int(seeds[i])
            else:
                s = int(np.random.SeedSequence([self.seed, r, self._episodes]).generate_state(1)[0])
                self._episodes += 1
            row.gen = torch.Generator().manual_seed(s) if self.temperature > 0 else None

    def release(self, rows) -> None:
        """Mark ``rows`` idle (no episode): they take no part in later steps."""
        rows = list(rows)
        for r in rows:
            row = self._row(r)
            row.task, row.hist, row.pending, row.stale = None, deque(), TokenSequence.empty(), True
        if self.cache is not None and rows:
            self.cache.reset_rows(torch.tensor(rows))  # idle rows hold no keys (compaction frees their slots)

    def window(self, r: int) -> TokenSequence:
        """Row ``r``'s current context: prompt + retained timesteps (what a full recompute would see)."""
        row = self._row(r)
        if row.task is None:
            return TokenSequence.empty()
        return TokenSequence.concat([self.tasks[row.task].prompt, *row.hist])

    def _row(self, r: int) -> _Row:
        if not 0 <= r < self.batch_size:
            raise ValueError(f"row {r} outside [0, {self.batch_size})")
        return self.rows[r]

    # ---- one step --------------------------------------------------------------------------------------
    @torch.inference_mode()
    def step(self, observations: dict[int, object]) -> dict[int, object]:
        """Actions for ``{row: observation}`` (rows with an episode); one batched forward per token."""
        rows = sorted(observations)
        if not rows:
            return {}
        for r in rows:
            if self._row(r).task is None:
                raise ValueError(f"row {r} has no episode: call reset([{r}], task) first")
        new = self._tokenize(rows, observations)
        n_act = {r: self.tasks[self.rows[r].task].n_act for r in rows}
        a_max = max(n_act.values())
        extra = 0 if self.parallel else a_max - 1  # one-token forwards after the chunk
        if self.cache is not None:
            logits = self._advance_cached(rows, new, n_act, extra)
        else:
            self._trim(rows, new, n_act)
            logits = self._full(rows, {r: TokenSequence.concat([self.window(r), new[r]]) for r in rows}, n_act)
        if self.parallel:
            tokens = torch.zeros(self.batch_size, a_max, dtype=torch.long)
            for r in rows:
                t = self.tasks[self.rows[r].task]
                tokens[r, : t.n_act] = self._sample(logits[r, : t.n_act], t.lo, t.hi, [r] * t.n_act)
                self._record(r, TokenSequence.concat([self.window(r), new[r]]), logits[r, : t.n_act])
        else:
            tokens = self._sample_autoregressive(rows, new, n_act, a_max, logits)
        return self._finish(rows, new, n_act, a_max, tokens)

    def _tokenize(self, rows, observations) -> dict[int, TokenSequence]:
        out: dict[int, TokenSequence] = {}
        for key in sorted({self.rows[r].task for r in rows}):
            t = self.tasks[key]
            group = [r for r in rows if self.rows[r].task == key]
            seqs = tokenize_observations(t.spec, [observations[r] for r in group], t.text_tokenizer)
            for r, s in zip(group, seqs):
                s = s.with_timestep_offset(self.rows[r].steps - int(s.timestep[0]))
                if self.parallel:  # placeholders; their ids are ignored (zeroed action inputs)
                    s = TokenSequence.concat(
                        [s, action_sequence(t.spec, np.asarray(t.lo), timestep=self.rows[r].steps)]
                    )
                out[r] = s
        return out

    def _sample(self, logits, lo, hi, rows) -> torch.Tensor:
        gens = [self.rows[r].gen for r in rows] if self.temperature > 0 else None
        a = self.vocab_lo
        cont = torch.as_tensor(lo) >= CONTINUOUS_OFFSET  # continuous bins are ids [CONTINUOUS_OFFSET, SEPARATOR_ID)
        return a + sample_restricted(logits, lo - a, hi - a, temperature=self.temperature, generators=gens,
                                     decode=self.continuous_decode, continuous=cont)  # fmt: skip

    def _sample_autoregressive(self, rows, new, n_act, a_max, logits) -> torch.Tensor:
        tokens = torch.zeros(self.batch_size, a_max, dtype=torch.long)
        for j in range(a_max):
            has = [r for r in rows if j < n_act[r]]
            lo = torch.stack([self.tasks[self.rows[r].task].lo[j] for r in has])
            hi = torch.stack([self.tasks[self.rows[r].task].hi[j] for r in has])
            tokens[has, j] = self._sample(logits[has], lo, hi, has)
            if self.trace is not None:
                for r in has:
                    t = self.tasks[self.rows[r].task]
                    sampled = action_sequence(t.spec, tokens[r, :j].numpy())
                    self._record(r, TokenSequence.concat([self.window(r), new[r], sampled]), logits[r])
            if j == a_max - 1:
                break
            feed = [r for r in rows if j < n_act[r]]  # the token just sampled (shorter actions end early)
            if self.cache is not None:
                valid = torch.zeros(self.batch_size, dtype=torch.bool)
                valid[feed] = True
                kinds = torch.zeros(self.batch_size, dtype=torch.long)
                kinds[feed] = torch.stack([self.tasks[self.rows[r].task].kinds[j] for r in feed])
                logits = self._forward(token_batch(tokens[:, j], valid, kinds), cache=self.cache, logits="last")
            else:
                windows = {}
                for r in rows:
                    t = self.tasks[self.rows[r].task]
                    act = action_sequence(t.spec, tokens[r, : min(j + 1, t.n_act)].numpy())
                    windows[r] = TokenSequence.concat([self.window(r), new[r], act])
                logits = self._full(rows, windows, None)
        return tokens

    def _finish(self, rows, new, n_act, a_max, tokens) -> dict[int, object]:
        actions: dict[int, object] = {}
        for key in sorted({self.rows[r].task for r in rows}):
            t = self.tasks[key]
            group = [r for r in rows if self.rows[r].task == key]
            decoded = t.spec.decode_action(tokens[group, : t.n_act].numpy())
            for i, r in enumerate(group):
                row = self.rows[r]
                obs = new[r][: len(new[r]) - t.n_act] if self.parallel else new[r]
                act = action_sequence(t.spec, tokens[r, : t.n_act].numpy(), timestep=row.steps)
                row.hist.append(TokenSequence.concat([obs, act]))
                fed_all = self.parallel or self.cache is None or t.n_act < a_max
                row.pending = TokenSequence.empty() if fed_all else act[t.n_act - 1 :]
                row.steps += 1
                actions[r] = index_tree(decoded, i)
        return actions

    # ---- context management ----------------------------------------------------------------------------
    def _trim(self, rows, new, n_act) -> list[int]:
        """Rows whose window + this step would exceed ``max_context`` drop their oldest whole timesteps until
        the episode part holds at most ``overflow_keep`` of the room the prompt leaves; returns those rows.
        Each row is cut on its own and only by its own sizes, so its context never depends on the batch."""
        cut = []
        for r in rows:
            row = self.rows[r]
            p = len(self.tasks[row.task].prompt)
            need = len(new[r]) + (0 if self.parallel else n_act[r] - 1)
            size = p + sum(len(u) for u in row.hist) + need
            if size <= self.max_context:
                continue
            target = max(p + need, int(p + self.overflow_keep * (self.max_context - p)))
            while size > target and row.hist:
                size -= len(row.hist.popleft())
            if size > self.max_context:
                raise ValueError(
                    f"row {r} (task {row.task!r}): prompt of {p} tokens + one step of {need} tokens exceed "
                    f"max_context={self.max_context}; use a shorter prompt"
                )
            cut.append(r)
        self.stats["cuts"] += len(cut)
        return cut

    def _advance_cached(self, rows, new, n_act, extra) -> torch.Tensor:
        cache = self.cache
        cut = self._trim(rows, new, n_act)
        stale = [r for r, row in enumerate(self.rows) if row.stale and row.task is not None]
        refill = sorted(set(cut) | set(stale))
        if refill:
            contents = self._window_keys(refill, cut)
            for r in refill:  # write_row hides all of the row's old tokens
                cache.write_row(r, *contents[r])
                self.rows[r].stale, self.rows[r].pending = False, TokenSequence.empty()
        width = max(len(self.rows[r].pending) + len(new[r]) for r in rows) + extra
        if cache.length + width > self.max_context * 5 // 4:  # (the cache holds 2 * max_context + a_max)
            self.stats["compactions"] += 1
            cache.compact()  # free padding slots (attention scans them); every window fits in max_context
        chunks = [
            TokenSequence.concat([self.rows[r].pending, new[r]]) if r in new else None for r in range(self.batch_size)
        ]
        for r in rows:
            self.rows[r].pending = TokenSequence.empty()
        targets = [n_act.get(r, 0) for r in range(self.batch_size)] if self.parallel else None
        batch = left_padded_batch(chunks, targets=targets)
        logits = self._forward(batch, cache=cache, logits="targets" if self.parallel else "last")
        if not self.parallel:
            return logits
        with_chunk = [r for r in range(self.batch_size) if targets[r]]
        counts = [targets[r] for r in with_chunk]
        return split_targets(logits, with_chunk, counts, max(n_act.values()), self.batch_size)

    def _prompt_keys(self, task: str) -> tuple[torch.Tensor, torch.Tensor]:
        """The task's prompt keys/values (n_layer, n_head, p, head_dim), computed once and reused by every
        row that starts or re-prefills an episode of it."""
        t = self.tasks[task]
        if t.kv is None:
            p = len(t.prompt)
            c = self._new_cache(1, max(p, 1))
            if p:
                self._forward(left_padded_batch([t.prompt]), cache=c, logits="none")
                self.stats["prefill_forwards"] += 1
            t.kv = (c.k[:, 0, :, :p].clone(), c.v[:, 0, :, :p].clone())
        return t.kv

    def _window_keys(self, refill, cut) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        """Keys/values of each ``refill`` row's whole window: its task's cached prompt keys, then (rows in
        ``cut``) one forward over the retained timesteps of only those rows, attending to their prompts."""
        out = {r: self._prompt_keys(self.rows[r].task) for r in refill}
        self.stats["prompt_installs"] += sum(len(self.tasks[self.rows[r].task].prompt) > 0 for r in refill)
        redo = [r for r in cut if self.rows[r].hist]
        if not redo:
            return out
        hist = [TokenSequence.concat(list(self.rows[r].hist)) for r in redo]
        sub = self._new_cache(len(redo), max(out[r][0].shape[2] for r in redo) + max(map(len, hist)))
        for i, r in enumerate(redo):
            sub.write_row(i, *out[r])
        self._forward(left_padded_batch(hist), cache=sub, logits="none")
        self.stats["prefills"] += len(redo)
        self.stats["prefill_forwards"] += 1
        for i, r in enumerate(redo):
            out[r] = sub.rows_keys(i)
        return out

    def _full(self, rows, windows: dict[int, TokenSequence], n_act) -> torch.Tensor:
        """No cache: logits for each row from a forward over its whole window (rows grouped by length)."""
        v = self.vocab_hi - self.vocab_lo
        width = max(n_act.values()) if self.parallel else 0
        out = torch.zeros(self.batch_size, width, v) if self.parallel else torch.zeros(self.batch_size, v)
        by_len: dict[int, list[int]] = {}
        for r in rows:
            by_len.setdefault(len(windows[r]), []).append(r)
        for n, group in by_len.items():
            batch = collate([windows[r] for r in group], n, train=False)
            if self.parallel:
                batch["loss_mask"] = torch.zeros_like(batch["valid"])
                for i, r in enumerate(group):
                    batch["loss_mask"][i, n - n_act[r] :] = True
                res = self._forward(batch, logits="targets")
                out[group] = split_targets(res, range(len(group)), [n_act[r] for r in group], width, len(group))
            else:
                out[group] = self._forward(batch, logits="last")
        return out

    def _new_cache(self, batch_size: int, max_len: int):
        return self.model.new_cache(batch_size, max_len, dtype=self._cache_dtype)

    def _forward(self, batch: dict, **kwargs) -> torch.Tensor | None:
        """Model forward on the model's device; logits come back as float32 on the CPU."""
        batch = {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}
        if kwargs.get("logits") != "none":
            kwargs["vocab_range"] = (self.vocab_lo, self.vocab_hi)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16"):
            out = self.model(batch, **kwargs)
        self.stats["forwards"] += 1
        self.stats["tokens"] += int(batch["tokens"].numel())
        return None if out.logits is None else out.logits.float().cpu()

    def _record(self, r, window, logits) -> None:
        if self.trace is not None:
            self.trace.append((r, window, logits.clone()))


class GatoPolicy(BatchedPolicy):
    """One task's policy over ``batch_size`` environments (one row each), see the module docstring.

    ``select_action(observations)``: a list of B observations (None for rows to skip) returns a list of B
    actions (None where skipped); a batched structure (leading dim B, as Gymnasium vector envs give)
    returns batched actions. ``act(observation)`` is the single-environment convenience (batch_size 1).
    """

    TASK = "task"

    def __init__(self, model, spec: TimestepSpec, *, prompt: TokenSequence | None = None, text_tokenizer=None,
                 temperature: float = 0.0, parallel_actions: bool = False, max_context: int = 1024,
                 batch_size: int = 1, **kwargs):  # fmt: skip
        ctx = {self.TASK: TaskContext(spec, prompt, text_tokenizer)}
        super().__init__(model, ctx, batch_size=batch_size, temperature=temperature,
                         parallel_actions=parallel_actions, max_context=max_context, **kwargs)  # fmt: skip
        self.spec = spec
        self.reset()

    def reset(self, rows=None, seeds=None) -> None:  # noqa: D102 - see class docstring
        super().reset(range(self.batch_size) if rows is None else rows, self.TASK, seeds)

    def select_action(self, observations):
        if isinstance(observations, list):
            if len(observations) != self.batch_size:
                raise ValueError(f"{len(observations)} observations for batch_size={self.batch_size}")
            acts = self.step({r: o for r, o in enumerate(observations) if o is not None})
            return [acts.get(r) for r in range(self.batch_size)]
        acts = self.step({r: index_tree(observations, r) for r in range(self.batch_size)})
        return stack_trees([acts[r] for r in range(self.batch_size)])

    def act(self, observation):
        if self.batch_size != 1:
            raise ValueError(f"act() is for batch_size=1; this policy has batch_size={self.batch_size}")
        return self.step({0: observation})[0]

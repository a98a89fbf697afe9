"""Gato deployed as a prompted control policy (paper §2.4, figure 3), batched over environments.

Per environment (a batch *row*) the context is ``prompt + the current episode's timesteps``, tokenized as in
training (appendix B). :meth:`BatchedPolicy.step` reads top to bottom:

1. tokenize each observation: ``observation fields + '|'``;
2. prefill: a row that starts an episode gets its task's prompt keys/values (computed once per task), a row
   whose window would overflow drops its oldest timesteps and is re-prefilled;
3. append the observation tokens to the cache: one forward over each row's chunk, whose last logits give
   the first action token (with parallel sampling, all of them);
4. sample the action tokens, each restricted to its dimension's id range (:mod:`gato.inference.sampling`;
   logits are computed for action ids only): one at a time, each fed back through a one-token forward (§2.4),
   or all at once (appendix G);
5. decode them (:meth:`TimestepSpec.decode_action`) and append them to the row's window.

KV cache. A step's chunk is ``[previous step's last action token, observation, '|']``. A token's keys/values
depend only on the tokens it attends to and its index in the row's window (rotary positions), not on the
cache column: rows of different lengths share one cache through ``valid=False`` padding, and a row's tokens
can be rewritten or re-packed (:meth:`KVCache.write_row`, :meth:`KVCache.compact`) without touching other rows.
Rows with an episode sit at the front of the cache (a released row's place is taken by the last one in use,
:meth:`KVCache.move_row`), and forwards take part with those rows only (:meth:`KVCache.use_rows`): an idle
environment, such as the many an evaluation's last long episodes leave, costs no compute.

Window overflow (defined behaviour). No forward sees more than ``max_context`` tokens of a row. When its next
step would not fit, the oldest *whole* timesteps of its episode are dropped until the episode part holds at
most ``overflow_keep`` of the room the prompt leaves (so re-prefills are rare), and that row alone is
re-prefilled: the task's cached prompt keys/values, then one forward over the kept timesteps of the cut rows.
Logits equal a full recompute over the same window (:mod:`gato.evaluate.reference`, tested), and a row's
window depends only on its own episode, never on the batch. This matches training (windows start at timestep
boundaries, positions are local to a timestep, and prompted sequences, §2.3, are a prompt followed by a window
of the episode). The paper deployed with Transformer-XL memory instead (§2.4), whose logits match no recompute.
A task's ``history_steps`` (``TaskContext``; ``gato eval --history-steps``, beyond the paper) also cuts its rows
to at most that many past timesteps after the prompt, re-prefilled the same way (0: the prompt and the current
observation only).

Parallel action sampling (appendix G): with zeroed action input embeddings (``config.zero_action_inputs``),
the step's chunk ends with A placeholder action tokens; the logits at the separator and the first A-1
placeholders give all A action tokens in one forward, and the placeholders' keys/values equal those of the
sampled tokens, so the cache needs no fix-up.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
import torch

from gato.evaluate.context import (
    TaskContext,
    action_sequence,
    action_sequences,
    index_tree,
    split_targets,
    stack_trees,
    tokenize_observations,
)
from gato.inference.batch import left_padded_batch, token_batch
from gato.inference.sampling import DECODES, sample_restricted
from gato.tokenizers.constants import CONTINUOUS_OFFSET
from gato.tokenizers.sequence import TokenSequence, window_size
from gato.tokenizers.spec import TimestepSpec


class _Task:
    """A task's spec and prompt, its action dimensions' id ranges ``[lo, hi)`` and kinds (A,), and the prompt's
    keys/values once computed."""

    def __init__(self, ctx: TaskContext):
        self.spec, self.text_tokenizer = ctx.spec, ctx.text_tokenizer
        self.prompt = ctx.prompt if ctx.prompt is not None and len(ctx.prompt) else TokenSequence.empty()
        lo, hi = ctx.spec.action_token_ranges()
        self.lo, self.hi, self.n_act = torch.from_numpy(lo), torch.from_numpy(hi), len(lo)
        self.lo_ids, self.hi_ids = lo.tolist(), hi.tolist()  # per-step lookups: ints, not tensor indexing
        self.kinds = torch.from_numpy(ctx.spec.action_kinds())
        # parallel sampling's A placeholder action tokens at timestep 0 (ids ignored: zeroed action inputs)
        self.placeholders = action_sequence(ctx.spec, lo, timestep=0)
        self.kv: tuple[torch.Tensor, torch.Tensor] | None = None
        self.prompt_size = len(self.prompt)  # recounted by BatchedPolicy as its model's window counts
        self.history_steps = ctx.history_steps
        if self.history_steps is not None and self.history_steps < 0:
            raise ValueError(f"history_steps={self.history_steps} must be >= 0 (or None: as many as fit)")


class _Row:
    """One environment's episode: the whole timesteps of its window and what the cache holds of them."""

    def __init__(self):
        self.clear(None)
        self.gen: torch.Generator | None = None

    def clear(self, task: str | None) -> None:
        """An empty episode of ``task`` (None: the row is idle)."""
        self.task = task
        # whole timesteps of the episode kept in the window, each as its pieces (observation, action): joined
        # only when a window is rebuilt, not every step
        self.hist: deque[tuple[TokenSequence, ...]] = deque()
        self.hist_tokens = 0  # their total length (kept up to date: the window check runs every step)
        self.pending = TokenSequence.empty()  # tokens of the window not yet in the cache
        self.stale = True  # the cache holds nothing valid for this row
        self.steps = 0


class BatchedPolicy:
    """``batch_size`` rows, each acting in one of ``tasks`` (rows of different tasks share every forward).

    ``reset(rows, task, seeds)`` starts episodes, ``step({row: observation})`` returns ``{row: action}``,
    ``release(rows)`` idles rows. The full-recompute reference is :mod:`gato.evaluate.reference`.
    """

    def __init__(
        self,
        model,
        tasks: dict[str, TaskContext],
        *,
        batch_size: int = 1,
        temperature: float = 0.0,
        parallel_actions: bool = False,
        max_context: int = 1024,
        overflow_keep: float = 0.5,
        history_steps: int | None = None,
        seed: int = 0,
        precision: str = "fp32",
        continuous_decode: str = "median",
    ):
        if continuous_decode not in DECODES:
            raise ValueError(f"continuous_decode={continuous_decode!r} must be one of {DECODES}")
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
        if parallel_actions and not model.config.zero_continuous_actions:
            cont = sorted(k for k, c in tasks.items() if any(f.kind == "continuous" for f in c.spec.action_fields))
            if cont:
                raise ValueError(
                    f"parallel_actions for {cont}: their actions are continuous, and the model keeps continuous "
                    "action inputs (config.zero_continuous_actions=False), so they need autoregressive sampling"
                )
        self.model = model.eval()
        self.device = next(model.parameters()).device
        if precision == "auto":  # bf16 where the device runs it natively (gato.utils.precision)
            from gato.utils.precision import resolve_precision

            precision = resolve_precision(precision, self.device)[0]
        # bf16: forwards under autocast (as in training) with bf16 caches, so no per-layer cast of the cache
        self.precision = precision
        self._cache_dtype = torch.bfloat16 if precision == "bf16" else None
        self.continuous_decode = continuous_decode
        if history_steps is not None:  # every task's, over what its context says
            tasks = {k: dataclasses.replace(c, history_steps=history_steps) for k, c in tasks.items()}
        self.tasks = {k: _Task(c) for k, c in tasks.items()}
        # logits only over the ids some action can take (~10^3 of ~3.3*10^4): column i is id vocab_lo + i
        self.vocab_lo = min(int(t.lo.min()) for t in self.tasks.values()) if self.tasks else 0
        self.vocab_hi = max(int(t.hi.max()) for t in self.tasks.values()) if self.tasks else 1
        # a window's size is what the transformer sees of it (config.summary_only drops observation tokens)
        self._size = window_size(model.config.summary_only)
        for k, t in self.tasks.items():
            t.prompt_size = self._size(t.prompt)  # counted once: every step's window check needs it
            if t.prompt_size >= max_context:
                raise ValueError(
                    f"task {k!r}: prompt of {t.prompt_size} tokens leaves no room in max_context={max_context} "
                    "(lower --prompt-tokens or raise --max-context)"
                )
        self.batch_size, self.temperature, self.parallel = batch_size, float(temperature), bool(parallel_actions)
        self.max_context, self.overflow_keep, self.seed = int(max_context), float(overflow_keep), int(seed)
        # twice the window (+ the longest action, fed after the chunk): rows of different chunk lengths leave
        # padding slots, freed by compact(); after it the cache holds <= max_context + 1 keys per row
        a_max = max((t.n_act for t in self.tasks.values()), default=1)
        self.cache = self._new_cache(batch_size, 2 * max_context + a_max)
        self.rows = [_Row() for _ in range(batch_size)]
        # rows with an episode hold cache rows [0, len(owner)): phys[r] is row r's, owner[p] the row holding p
        self.phys: list[int | None] = [None] * batch_size
        self.owner: list[int] = []
        # cuts: windows cut at overflow; prefills: cut rows re-prefilled (some timesteps kept); prefill_forwards:
        # forwards spent on prompts and re-prefills; compactions: cache re-packings (no forward)
        self.stats = {
            "forwards": 0,
            "tokens": 0,
            "cuts": 0,
            "prefills": 0,
            "prefill_forwards": 0,
            "prompt_installs": 0,
            "compactions": 0,
        }
        self._episodes = 0

    # ---- episodes --------------------------------------------------------------------------------------
    def reset(self, rows=None, task: str | None = None, seeds=None) -> None:
        """Start a new episode of ``task`` on ``rows`` (None: every row; ``task`` None: the policy's only task).
        ``seeds`` seed each row's sampling generator (None: drawn from ``seed``, the row and an episode count)."""
        if task is None:
            if len(self.tasks) != 1:
                raise ValueError(f"reset: name the task of the new episodes, one of {sorted(self.tasks)}")
            task = next(iter(self.tasks))
        if task not in self.tasks:
            raise ValueError(f"unknown task {task!r}; policy tasks: {sorted(self.tasks)}")
        rows = range(self.batch_size) if rows is None else list(rows)
        for i, r in enumerate(rows):
            row = self._row(r)
            row.clear(task)
            if self.phys[r] is None:
                self.phys[r] = len(self.owner)
                self.owner.append(r)
            if seeds is not None:
                s = int(seeds[i])
            else:
                s = int(np.random.SeedSequence([self.seed, r, self._episodes]).generate_state(1)[0])
                self._episodes += 1
            row.gen = torch.Generator().manual_seed(s) if self.temperature > 0 else None

    def release(self, rows) -> None:
        """Mark ``rows`` idle (no episode): they take no part in later steps."""
        for r in list(rows):
            self._row(r).clear(None)
            p = self.phys[r]
            if p is None:
                continue
            last, q = self.owner.pop(), len(self.owner)  # the last row in use (cache row q) takes p's place
            self.phys[r] = None
            if last != r:
                self.owner[p], self.phys[last] = last, p
            if self.cache is None:  # the recompute reference has none
                continue
            if q != p:
                self.cache.move_row(q, p)  # leaves cache row q empty
            else:
                self.cache.reset_rows(torch.tensor([p]))  # idle rows hold no keys

    def window(self, r: int) -> TokenSequence:
        """Row ``r``'s current context: prompt + retained timesteps (what a full recompute would see)."""
        row = self._row(r)
        if row.task is None:
            return TokenSequence.empty()
        return TokenSequence.concat([self.tasks[row.task].prompt, *(p for u in row.hist for p in u)])

    def _row(self, r: int) -> _Row:
        if not 0 <= r < self.batch_size:
            raise ValueError(f"row {r} outside [0, {self.batch_size})")
        return self.rows[r]

    # ---- one step: observation -> action ---------------------------------------------------------------
    @torch.inference_mode()
    def step(self, observations: dict[int, object]) -> dict[int, object]:
        """Actions for ``{row: observation}`` (rows with an episode), steps 1-5 of the module docstring."""
        rows = sorted(observations)
        for r in rows:
            if self._row(r).task is None:
                raise ValueError(f"row {r} has no episode: call reset([{r}], task) first")
        if not rows:
            return {}
        n_act = {r: self.tasks[self.rows[r].task].n_act for r in rows}
        a_max = max(n_act.values())
        obs = self._tokenize(rows, observations)  # {row: observation + '|' (+ A placeholders, appendix G)}
        self._prefill(rows, obs)
        logits = self._append_observations(rows, obs)  # (B, V), or (B, A, V) with parallel sampling
        tokens = torch.zeros(self.batch_size, a_max, dtype=torch.long)  # (B, A)
        if self.parallel:  # appendix G: every action token from the one forward
            for r in rows:
                n = n_act[r]
                tokens[r, :n] = self._sample([r] * n, range(n), logits[r, :n])
        else:  # §2.4: one token at a time, each fed back for the next one's logits
            for j in range(a_max):
                has = [r for r in rows if j < n_act[r]]  # shorter actions end early
                tokens[has, j] = self._sample(has, [j] * len(has), logits[has])
                if j < a_max - 1:
                    logits = self._append_action_token(has, obs, tokens, j)  # (B, V)
        return self._append_actions(rows, obs, tokens)

    def _tokenize(self, rows, observations) -> dict[int, TokenSequence]:
        """Each row's observation as ``fields + '|'`` at its episode's timestep, one vectorized call per task."""
        out: dict[int, TokenSequence] = {}
        for key in sorted({self.rows[r].task for r in rows}):
            t = self.tasks[key]
            group = [r for r in rows if self.rows[r].task == key]
            steps = [self.rows[r].steps for r in group]
            seqs = tokenize_observations(t.spec, [observations[r] for r in group], t.text_tokenizer, timesteps=steps)
            for r, s in zip(group, seqs):
                if self.parallel:
                    s = TokenSequence.concat([s, t.placeholders.with_timestep_offset(self.rows[r].steps)])
                out[r] = s
        return out

    def _prefill(self, rows, obs) -> None:
        """Make room for this step: cut windows that would overflow, write the window keys of rows that were
        cut or start an episode, and free padding slots when the step's chunk would push the cache past 5/4
        of ``max_context`` (every row's window fits in ``max_context``; the cache holds twice that)."""
        cut = self._trim(rows, obs)
        stale = [r for r, row in enumerate(self.rows) if row.stale and row.task is not None]
        refill = sorted(set(cut) | set(stale))
        if refill:
            keys = self._window_keys(refill, cut)
            for r in refill:  # write_row hides all of the row's old tokens
                self.cache.write_row(self.phys[r], *keys[r])
                self.rows[r].stale, self.rows[r].pending = False, TokenSequence.empty()
        extra = 0 if self.parallel else max(self.tasks[self.rows[r].task].n_act for r in rows) - 1
        width = max(len(self.rows[r].pending) + len(obs[r]) for r in rows) + extra  # + one-token forwards
        if self.cache.length + width > self.max_context * 5 // 4:
            self.stats["compactions"] += 1
            self.cache.compact()

    def _append_observations(self, rows, obs) -> torch.Tensor:
        """One forward over every row's chunk ``[pending token, observation, '|']``, left-padded so each row's
        newest token sits in the last column; returns the first action token's logits (B, V), or with parallel
        sampling the logits of all A action tokens (B, A, V). :meth:`_append_actions` sets the next ``pending``."""
        chunks = [[self.rows[r].pending, obs[r]] if r in obs else None for r in self.owner]  # cache row order
        if not self.parallel:
            return self._scatter(self._forward(left_padded_batch(chunks), cache=self.cache, logits="last"))
        n_act = [self.tasks[self.rows[r].task].n_act if r in obs else 0 for r in self.owner]
        logits = self._forward(left_padded_batch(chunks, targets=n_act), cache=self.cache, logits="targets")
        order = [r for r, k in zip(self.owner, n_act) if k]
        return split_targets(logits, order, [k for k in n_act if k], max(n_act), self.batch_size)

    def _sample(self, rows, dims, logits) -> torch.Tensor:
        """Ids (N,) for ``logits`` (N, V): entry i is action dimension ``dims[i]`` of row ``rows[i]``, drawn
        from that dimension's id range with the row's own generator."""
        tasks = [self.tasks[self.rows[r].task] for r in rows]
        lo = torch.tensor([t.lo_ids[d] for t, d in zip(tasks, dims)], dtype=tasks[0].lo.dtype)
        hi = torch.tensor([t.hi_ids[d] for t, d in zip(tasks, dims)], dtype=tasks[0].hi.dtype)
        gens = [self.rows[r].gen for r in rows] if self.temperature > 0 else None
        a = self.vocab_lo
        cont = lo >= CONTINUOUS_OFFSET  # continuous bins are ids [CONTINUOUS_OFFSET, SEPARATOR_ID)
        return a + sample_restricted(
            logits,
            lo - a,
            hi - a,
            temperature=self.temperature,
            generators=gens,
            decode=self.continuous_decode,
            continuous=cont,
        )

    def _append_action_token(self, rows, obs, tokens, j) -> torch.Tensor:
        """Feed action token ``j`` of ``rows`` (every other row a padding slot) in a one-token forward; returns
        the next action token's logits (B, V). ``obs`` is the step's observations, for the reference."""
        n, has = len(self.owner), set(rows)
        valid = torch.tensor([r in has for r in self.owner], dtype=torch.bool)  # (n,) in cache row order
        kinds = torch.zeros(n, dtype=torch.long)
        kinds[valid] = torch.stack([self.tasks[self.rows[r].task].kinds[j] for r in self.owner if r in has])
        ids = tokens[self.owner, j]
        return self._scatter(self._forward(token_batch(ids, valid, kinds), cache=self.cache, logits="last"))

    def _scatter(self, logits: torch.Tensor) -> torch.Tensor:
        """(n, V) logits of the cache rows in use -> (B, V) indexed by row (zeros for idle rows)."""
        out = logits.new_zeros((self.batch_size, *logits.shape[1:]))
        out[self.owner] = logits
        return out

    def _append_actions(self, rows, obs, tokens) -> dict[int, object]:
        """Decode each row's action tokens and append ``observation + action`` to its window as one timestep.
        Sampling one token at a time feeds every action token but the last of the longest actions: that one
        is ``pending`` and opens the next step's chunk."""
        a_max = tokens.shape[1]
        actions: dict[int, object] = {}
        for key in sorted({self.rows[r].task for r in rows}):
            t = self.tasks[key]
            group = [r for r in rows if self.rows[r].task == key]
            ids = tokens[group, : t.n_act].numpy()
            decoded = t.spec.decode_action(ids)
            acts = action_sequences(t.spec, ids, [self.rows[r].steps for r in group])
            for i, (r, act) in enumerate(zip(group, acts)):
                row = self.rows[r]
                o = obs[r][: len(obs[r]) - t.n_act] if self.parallel else obs[r]  # without the placeholders
                row.hist.append((o, act))
                row.hist_tokens += self._size(o) + self._size(act)
                row.pending = act[t.n_act - 1 :] if not self.parallel and t.n_act == a_max else TokenSequence.empty()
                row.steps += 1
                actions[r] = index_tree(decoded, i)
        return actions

    # ---- context management ----------------------------------------------------------------------------
    def _trim(self, rows, obs) -> list[int]:
        """Rows whose window + this step would exceed ``max_context`` drop their oldest whole timesteps until
        the episode part holds at most ``overflow_keep`` of the room the prompt leaves, and rows holding more than
        their task's ``history_steps`` past timesteps drop the oldest beyond them; returns those rows. Each row is
        cut on its own and only by its own sizes, so its context never depends on the batch."""
        cut = []
        for r in rows:
            row = self.rows[r]
            p = self.tasks[row.task].prompt_size
            need = self._size(obs[r]) + (0 if self.parallel else self.tasks[row.task].n_act - 1)
            size = p + row.hist_tokens + need
            h = self.tasks[row.task].history_steps
            keep = len(row.hist) if h is None else min(len(row.hist), h)
            over = size > self.max_context
            if not over and keep == len(row.hist):
                continue
            target = max(p + need, int(p + self.overflow_keep * (self.max_context - p)))
            while row.hist and (len(row.hist) > keep or (over and size > target)):
                n = sum(map(self._size, row.hist.popleft()))
                size -= n
                row.hist_tokens -= n
            if size > self.max_context:
                raise ValueError(
                    f"row {r} (task {row.task!r}): prompt of {p} tokens + one step of {need} tokens exceed "
                    f"max_context={self.max_context}; use a shorter prompt"
                )
            cut.append(r)
        self.stats["cuts"] += len(cut)
        return cut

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
            n = c.length  # the tokens the model kept of the prompt (all of them unless config.summary_only)
            t.kv = (c.k[:, 0, :, :n].clone(), c.v[:, 0, :, :n].clone())
        return t.kv

    def _window_keys(self, refill, cut) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        """Keys/values of each ``refill`` row's whole window: its task's cached prompt keys, then (rows in
        ``cut``) one forward over the retained timesteps of only those rows, attending to their prompts."""
        out = {r: self._prompt_keys(self.rows[r].task) for r in refill}
        self.stats["prompt_installs"] += sum(len(self.tasks[self.rows[r].task].prompt) > 0 for r in refill)
        redo = [r for r in cut if self.rows[r].hist]
        if not redo:
            return out
        hist = [[p for u in self.rows[r].hist for p in u] for r in redo]
        sub = self._new_cache(
            len(redo), max(out[r][0].shape[2] for r in redo) + max(self.rows[r].hist_tokens for r in redo)
        )
        for i, r in enumerate(redo):
            sub.write_row(i, *out[r])
        self._forward(left_padded_batch(hist), cache=sub, logits="none")
        self.stats["prefills"] += len(redo)
        self.stats["prefill_forwards"] += 1
        for i, r in enumerate(redo):
            out[r] = sub.rows_keys(i)
        return out

    def _new_cache(self, batch_size: int, max_len: int):
        return self.model.new_cache(batch_size, max_len, dtype=self._cache_dtype)

    def _forward(self, batch: dict, **kwargs) -> torch.Tensor | None:
        """Model forward on the model's device; logits come back as float32 on the CPU. On the policy's cache,
        the batch's rows are the cache rows in use (``owner`` order)."""
        if self.cache is not None and kwargs.get("cache") is self.cache:
            self.cache.use_rows(len(self.owner))
        batch = {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}
        if kwargs.get("logits") != "none":
            kwargs["vocab_range"] = (self.vocab_lo, self.vocab_hi)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16"):
            out = self.model(batch, **kwargs)
        self.stats["forwards"] += 1
        self.stats["tokens"] += int(batch["tokens"].numel())
        return None if out.logits is None else out.logits.float().cpu()


class GatoPolicy(BatchedPolicy):
    """One task's policy over ``batch_size`` environments (one row each), see the module docstring.

    ``select_action(observations)``: a list of B observations (None for rows to skip) returns a list of B
    actions (None where skipped); a batched structure (leading dim B, as Gymnasium vector envs give)
    returns batched actions. ``act(observation)`` is the single-environment convenience (batch_size 1).
    ``reset(rows)`` restarts rows (all when None), as :meth:`BatchedPolicy.reset` with the one task.
    """

    TASK = "task"

    def __init__(
        self,
        model,
        spec: TimestepSpec,
        *,
        prompt: TokenSequence | None = None,
        text_tokenizer=None,
        temperature: float = 0.0,
        parallel_actions: bool = False,
        max_context: int = 1024,
        batch_size: int = 1,
        **kwargs,
    ):
        ctx = {self.TASK: TaskContext(spec, prompt, text_tokenizer)}
        super().__init__(
            model,
            ctx,
            batch_size=batch_size,
            temperature=temperature,
            parallel_actions=parallel_actions,
            max_context=max_context,
            **kwargs,
        )
        self.spec = spec
        self.reset()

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

"""Autoregressive text generation from a Gato checkpoint: dialogue, captions and VQA answers (paper §4.2).

Gato decides from its context which modality to emit (§2); for text it is a language model whose next text
token is sampled "autoregressively one token at a time" as in deployment (§2.4). Here every sampled id is
restricted to the tokenizer's text range ``[0, text_vocab)``: the logits of continuous-value, separator and
unused text ids never win (:func:`gato.inference.sampling.sample_restricted`, greedy at temperature 0, else
exact softmax sampling at the temperature; the paper samples captions at 0.9). A row stops at EOS (not
returned), after ``max_new_tokens`` or when ``stop(row, ids)`` says so.

With the model's :class:`~gato.model.KVCache` (default) the prompts are left-padded into one prefill (padding
slots are never attended to nor counted as positions) and each step then feeds one token per row, so this
equals recomputing the whole context each step (``use_cache=False``, kept
as the reference: right-padded full forwards). Generated text tokens carry the training layout of text:
``kind`` text, observation position ``SHARED_POSITION``, not actions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gato.inference.batch import left_padded_batch, token_batch
from gato.inference.checkpoint import DEFAULT_MAX_CONTEXT, load_pretrained
from gato.inference.sampling import sample_restricted
from gato.tokenizers.constants import KIND_TEXT, TEXT_VOCAB
from gato.tokenizers.sequence import TokenSequence, collate
from gato.tokenizers.text import MODEL_FILE


@dataclass
class Generator:
    """A model in eval mode with its text tokenizer and the context length it was trained with."""

    model: torch.nn.Module
    tokenizer: object
    max_context: int = DEFAULT_MAX_CONTEXT
    checkpoint: Path | None = None

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device


def load_generator(checkpoint, *, tokenizer=None, device: str = "cpu", max_context: int | None = None) -> Generator:
    """Load a checkpoint directory (``model.safetensors``) or a training run directory (its latest checkpoint)
    with :func:`gato.inference.checkpoint.load_pretrained`.

    The tokenizer is ``tokenizer`` (a :class:`~gato.tokenizers.text.TextTokenizer`, a ``tokenizer.model`` path
    or a directory holding one), else the checkpoint's own ``tokenizer.model``; ``max_context`` defaults to
    the training ``seq_len`` recorded in ``trainer_state.json``."""
    pre = load_pretrained(checkpoint, tokenizer=tokenizer, device=device)
    if pre.tokenizer is None:
        raise FileNotFoundError(
            f"{pre.path} has no {MODEL_FILE}: pass a tokenizer (the model was trained without text)"
        )
    return Generator(pre.model, pre.tokenizer, int(max_context or pre.seq_len), pre.path)


def as_generator(checkpoint_or_model, *, tokenizer=None, device: str = "cpu") -> Generator:
    """A :class:`Generator` from a checkpoint path, a ``Generator`` or a ``GatoModel`` (then ``tokenizer`` is
    required)."""
    if isinstance(checkpoint_or_model, Generator):
        return checkpoint_or_model
    if isinstance(checkpoint_or_model, torch.nn.Module):
        if tokenizer is None:
            raise ValueError("a model without a checkpoint directory needs tokenizer=")
        return Generator(checkpoint_or_model.eval(), tokenizer)
    return load_generator(checkpoint_or_model, tokenizer=tokenizer, device=device)


def text_sequence(ids) -> TokenSequence:
    """Text ids as context tokens (no loss), the layout of text in training."""
    return TokenSequence.from_tokens(np.asarray(ids, np.int32).reshape(-1), kind=KIND_TEXT)


def _step_batch(tokens: torch.Tensor) -> dict:
    """Batch of one generated text token per row, for a cached forward."""
    b = tokens.shape[0]
    kinds = torch.full((b,), KIND_TEXT, dtype=torch.long, device=tokens.device)
    return token_batch(tokens, torch.ones(b, dtype=torch.bool, device=tokens.device), kinds, is_action=False)


def _to(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def row_generators(seed: int | None, n: int, offset: int = 0) -> list[torch.Generator] | None:
    """One CPU generator per row, seeded ``seed + offset + i`` (None: the global RNG), so a row's samples do not
    depend on the other rows of its batch."""
    if seed is None:
        return None
    return [torch.Generator().manual_seed(int(seed) + offset + i) for i in range(n)]


@torch.inference_mode()
def generate(
    model,
    prompts: Sequence[TokenSequence],
    *,
    eos_id: int,
    text_vocab: int = TEXT_VOCAB,
    max_new_tokens: int = 32,
    temperature: float = 0.0,
    generators: list[torch.Generator] | None = None,
    use_cache: bool = True,
    stop: Callable[[int, list[int]], bool] | None = None,
    banned_ids: Sequence[int] = (),
) -> list[list[int]]:
    """Continue each prompt with text ids (module docstring); returns the ids per prompt, EOS excluded.
    ``model`` should be in eval mode (no dropout or stochastic depth).

    ``text_vocab``: sampled ids lie in ``[0, text_vocab)`` (use the tokenizer's ``vocab_size``; it must
    contain ``eos_id``). ``generators``: one per prompt for reproducible sampling. ``stop(row, ids)`` is
    called after each new token of an unfinished row; True ends that row (its ids are kept as they are).
    ``banned_ids``: text ids never sampled (``generate_text`` bans the tokenizer's ``<unk>`` and BOS)."""
    if not prompts:
        return []
    if not 0 < text_vocab <= TEXT_VOCAB:
        raise ValueError(f"text_vocab must be in (0, {TEXT_VOCAB}], got {text_vocab}")
    if not 0 <= eos_id < text_vocab:
        raise ValueError(f"eos_id {eos_id} is outside the text range [0, {text_vocab})")
    if max_new_tokens < 0:
        raise ValueError(f"max_new_tokens must be >= 0, got {max_new_tokens}")
    if temperature < 0:
        raise ValueError(f"temperature must be >= 0, got {temperature}")
    empty = [i for i, p in enumerate(prompts) if not len(p)]
    if empty:
        raise ValueError(f"prompt {empty[0]} is empty: generation needs at least one context token")
    if generators is not None and len(generators) != len(prompts):
        raise ValueError(f"{len(generators)} generators for {len(prompts)} prompts")
    banned = sorted({int(b) for b in banned_ids if b >= 0})
    if eos_id in banned or any(b >= text_vocab for b in banned):
        raise ValueError(f"banned_ids {banned} must lie in [0, {text_vocab}) and exclude eos_id {eos_id}")
    device = next(model.parameters()).device
    n = len(prompts)
    out: list[list[int]] = [[] for _ in range(n)]
    done = np.zeros(n, bool)
    if max_new_tokens == 0:
        return out
    cache = None
    if use_cache:
        cache = model.new_cache(n, max(len(p) for p in prompts) + max_new_tokens)
        logits = model(_to(left_padded_batch(list(prompts)), device), cache=cache, logits="last").logits
    else:
        logits = _full_logits(model, prompts, out, device)
    for step in range(max_new_tokens):
        if banned:
            logits = logits.clone()
            logits[..., banned] = float("-inf")
        ids = sample_restricted(logits, 0, text_vocab, temperature=temperature, generators=generators).cpu()
        for i in np.flatnonzero(~done):
            t = int(ids[i])
            if t == eos_id:
                done[i] = True
                continue
            out[i].append(t)
            if stop is not None and stop(int(i), out[i]):
                done[i] = True
        if done.all() or step == max_new_tokens - 1:
            break
        if use_cache:
            logits = model(_step_batch(ids.to(device)), cache=cache, logits="last").logits
        else:
            logits = _full_logits(model, prompts, out, device)
    return out


def _full_logits(model, prompts, generated, device) -> torch.Tensor:
    """Reference path without a cache: right-padded forwards over prompt + generated ids, last logits per row."""
    seqs = [TokenSequence.concat([p, text_sequence(g)]) for p, g in zip(prompts, generated)]
    lengths = torch.tensor([len(s) for s in seqs])
    batch = collate(seqs, int(lengths.max()), train=False)
    batch.pop("loss_mask")
    logits = model(_to(batch, device), logits="all").logits  # (B, T, V)
    return logits[torch.arange(len(seqs)), (lengths - 1).to(logits.device)]


def generate_text(
    gen: Generator,
    prompts: Sequence[TokenSequence],
    *,
    max_new_tokens: int = 32,
    temperature: float = 0.0,
    seed: int | None = None,
    batch_size: int = 32,
    stop_text: str | None = None,
) -> list[str]:
    """Decoded continuations of ``prompts`` (batches of ``batch_size``). ``seed``: prompt ``i`` samples with
    generator ``seed + i``. ``stop_text``: a row also stops once its decoded text contains it, and the text
    from it on is dropped (e.g. ``"User:"`` ending a dialogue turn)."""
    tok = gen.tokenizer
    stop = None
    if stop_text:
        stop = lambda _row, ids: stop_text in tok.decode(ids)  # noqa: E731
    texts: list[str] = []
    for a in range(0, len(prompts), max(1, batch_size)):
        chunk = prompts[a : a + batch_size]
        ids = generate(
            gen.model,
            chunk,
            eos_id=tok.eos_id,
            text_vocab=tok.vocab_size,
            max_new_tokens=max_new_tokens,
            temperature=temperature,
            generators=row_generators(seed, len(chunk), a),
            stop=stop,
            banned_ids=[i for i in (getattr(tok, "unk_id", -1), tok.bos_id) if i != tok.eos_id],
        )
        for row in ids:
            text = tok.decode(row)
            if stop_text and stop_text in text:
                text = text[: text.index(stop_text)]
            texts.append(text.strip())
    return texts


# ---- dialogue (§4.2, figure "Chitchat with Gato") -----------------------------------------------------------
USER, AGENT = "User", "Gato"
DEFAULT_PREAMBLE = (
    "The following is a conversation between a curious user, called User, and a helpful, knowledgeable and "
    "polite AI agent, called Gato. Gato answers User's questions as well as it can and says so when it does not "
    "know. User: Hello Gato, who are you? Gato: I am Gato, a generalist agent. I can chat, describe images and "
    "play games."
)
"""A short dialogue preamble in the spirit of the Gopher prompt the paper used (§4.2 cites Rae et al. 2021)."""


class Dialogue:
    """A conversation kept in the context: ``[EOS] preamble User: m1 Gato: r1 ... User: m Gato:`` (one text
    document; the tokenizer turns newlines into spaces, so turns are delimited by the speaker names). A reply
    ends at EOS, at ``max_tokens`` or when the model starts the next ``User:`` turn. The oldest turns are
    dropped (then the preamble is cut from the left) so that context plus reply fit ``gen.max_context``."""

    def __init__(
        self,
        gen: Generator,
        preamble: str = DEFAULT_PREAMBLE,
        *,
        max_tokens: int = 64,
        temperature: float = 0.9,
        seed: int | None = None,
    ):
        if max_tokens < 1 or max_tokens >= gen.max_context:
            raise ValueError(f"max_tokens must be in [1, max_context={gen.max_context}), got {max_tokens}")
        self.gen, self.preamble = gen, " ".join(str(preamble).split())
        self.max_tokens, self.temperature, self.seed = max_tokens, temperature, seed
        self.turns: list[tuple[str, str]] = []

    def context_ids(self, message: str) -> np.ndarray:
        """Token ids of the context for the reply to ``message`` (truncated as the class docstring says)."""
        tok, budget = self.gen.tokenizer, self.gen.max_context - self.max_tokens
        message = " ".join(str(message).split())
        turns = list(self.turns)
        while True:
            text = " ".join(
                [self.preamble, *(f"{USER}: {u} {AGENT}: {r}" for u, r in turns), f"{USER}: {message} {AGENT}:"]
            )
            ids = np.concatenate([[tok.eos_id], tok.encode(text.strip())]).astype(np.int64)
            if len(ids) <= budget or not turns:
                return ids[-budget:]
            turns.pop(0)

    def reply(self, message: str) -> str:
        seed = None if self.seed is None else self.seed + len(self.turns)
        prompt = text_sequence(self.context_ids(message))
        text = generate_text(
            self.gen,
            [prompt],
            max_new_tokens=self.max_tokens,
            temperature=self.temperature,
            seed=seed,
            stop_text=f"{USER}:",
        )[0]
        self.turns.append((" ".join(str(message).split()), text))
        return text

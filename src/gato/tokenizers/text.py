"""Text tokenization with SentencePiece (paper §2.1: 32000 subwords into [0, 32000)).

The project trains its own model (nothing is downloaded). ``vocab_size`` is configurable: the paper's
32000 suits real corpora; small offline corpora train smaller vocabularies whose ids still lie in
[0, 32000) so the token layout never changes.
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from gato.tokenizers.constants import TEXT_VOCAB

MODEL_FILE = "tokenizer.model"


class TextTokenizer:
    """A SentencePiece model. ``encode`` returns int64 ids in [0, vocab_size); ``eos_id`` ends documents."""

    def __init__(self, model_proto: bytes):
        import sentencepiece as spm

        self._proto = model_proto
        self._sp = spm.SentencePieceProcessor(model_proto=model_proto)
        if self.vocab_size > TEXT_VOCAB:
            raise ValueError(f"text vocab_size {self.vocab_size} exceeds the text id range [0, {TEXT_VOCAB})")

    @property
    def vocab_size(self) -> int:
        return int(self._sp.get_piece_size())

    @property
    def eos_id(self) -> int:
        return int(self._sp.eos_id())

    @property
    def bos_id(self) -> int:
        return int(self._sp.bos_id())

    @property
    def unk_id(self) -> int:
        """Id of ``<unk>`` (decodes as "⁇"); generation never samples it. -1 when the model has none."""
        return int(self._sp.unk_id())

    def encode(self, text: str) -> np.ndarray:
        if not isinstance(text, str):
            raise ValueError(f"text must be str, got {type(text).__name__}")
        return np.asarray(self._sp.encode(text), dtype=np.int64)

    def encode_batch(self, texts: list[str]) -> list[np.ndarray]:
        return [np.asarray(ids, dtype=np.int64) for ids in self._sp.encode(list(texts))]

    def decode(self, ids) -> str:
        ids = [int(i) for i in np.asarray(ids).reshape(-1) if 0 <= int(i) < self.vocab_size]
        return self._sp.decode(ids)

    def save(self, directory: str | Path) -> Path:
        path = Path(directory) / MODEL_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(self._proto)
        return path

    @classmethod
    def load(cls, path: str | Path) -> TextTokenizer:
        """Load from a ``tokenizer.model`` file or a directory holding one."""
        p = Path(path)
        if p.is_dir():
            p = p / MODEL_FILE
        if not p.is_file():
            raise FileNotFoundError(f"no SentencePiece model at {p}")
        return cls(p.read_bytes())

    @classmethod
    def train(
        cls, texts: Iterable[str], vocab_size: int = TEXT_VOCAB, *, model_type: str = "unigram", exact: bool = True
    ) -> TextTokenizer:
        """Train on an iterable of strings (lines or documents). Raises if the corpus is too small for
        ``vocab_size`` (SentencePiece's message says the largest size it supports); ``exact=False`` makes
        ``vocab_size`` an upper bound instead, for corpora whose size is not known in advance."""
        import sentencepiece as spm

        if not 8 <= vocab_size <= TEXT_VOCAB:
            raise ValueError(f"vocab_size must be in [8, {TEXT_VOCAB}], got {vocab_size}")
        buf = io.BytesIO()
        sentences = (line for t in texts for line in str(t).splitlines() if line.strip())
        try:
            spm.SentencePieceTrainer.train(
                sentence_iterator=sentences,
                model_writer=buf,
                vocab_size=vocab_size,
                model_type=model_type,
                character_coverage=1.0,
                byte_fallback=vocab_size >= 288,  # 256 byte pieces; unseen characters map to bytes, not <unk>
                unk_id=0,
                bos_id=1,
                eos_id=2,
                pad_id=-1,
                input_sentence_size=2_000_000,
                shuffle_input_sentence=True,
                num_threads=2,
                minloglevel=2,
                hard_vocab_limit=exact,
            )
        except RuntimeError as e:  # SentencePiece reports e.g. "Vocabulary size too high (4000 > 1200)"
            raise ValueError(f"SentencePiece training failed for vocab_size={vocab_size}: {e}") from None
        return cls(buf.getvalue())

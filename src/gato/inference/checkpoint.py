"""The one loader of a trained checkpoint, for every command and bench that uses a model after training.

A checkpoint directory holds ``config.json`` and ``model.safetensors`` (:meth:`GatoModel.save_pretrained`),
the SentencePiece ``tokenizer.model`` when its training data had text, and ``trainer_state.json``, whose
``train_config.seq_len`` is the training sequence length, the context a deployment keeps (§2.4). A training
run directory stands for its latest complete ``checkpoint-<step>``.

A model trained on data without text (control tasks only) has no tokenizer: :attr:`Pretrained.tokenizer` is
None and only the callers that produce or read text ask for one. A file that cannot be read raises a
``ValueError`` whose one line names the file and what is wrong, which ``gato.cli`` prints as it is.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from gato.model.configuration_gato import GatoConfig
from gato.model.modeling_gato import WEIGHTS_FILE, GatoModel
from gato.tokenizers.text import MODEL_FILE, TextTokenizer

DEFAULT_MAX_CONTEXT = 1024
"""Context length when a checkpoint records no training ``seq_len`` (the paper's 1024, §2.4)."""


@dataclass(frozen=True)
class Pretrained:
    """A loaded checkpoint: where it is, the model in eval mode, its text tokenizer (None without text) and
    the sequence length it was trained on."""

    path: Path
    model: GatoModel
    tokenizer: TextTokenizer | None
    seq_len: int

    @property
    def config(self) -> GatoConfig:
        return self.model.config


def resolve_checkpoint(path: str | Path) -> Path:
    """A directory with ``model.safetensors``, or a training run directory (its latest checkpoint)."""
    p = Path(path)
    if (p / WEIGHTS_FILE).is_file():
        return p
    if p.is_dir():
        from gato.train.checkpoint import latest_checkpoint

        latest = latest_checkpoint(p)
        if latest is not None and (Path(latest) / WEIGHTS_FILE).is_file():
            return Path(latest)
    raise FileNotFoundError(f"--checkpoint {path}: no {WEIGHTS_FILE} there and no complete checkpoint-<step> inside")


def default_max_context(checkpoint: str | Path) -> int:
    """The training sequence length recorded in ``trainer_state.json``, else :data:`DEFAULT_MAX_CONTEXT`:
    a deployment keeps as much context as training showed the model (§2.4)."""
    from gato.train.checkpoint import TRAINER_STATE_FILE

    state = Path(checkpoint) / TRAINER_STATE_FILE
    if not state.is_file():
        return DEFAULT_MAX_CONTEXT
    try:
        seq_len = json.loads(state.read_text()).get("train_config", {}).get("seq_len")
        return int(seq_len) if seq_len else DEFAULT_MAX_CONTEXT
    except (AttributeError, TypeError, ValueError) as e:  # not JSON, or not the trainer's layout
        raise ValueError(f"{state}: not a readable trainer state: {e}") from e


def load_tokenizer(source, checkpoint: str | Path) -> TextTokenizer | None:
    """The text tokenizer: ``source`` when it is one already, else loaded from ``source`` (a
    ``tokenizer.model`` path or a directory holding one), else the checkpoint's own; None when ``source`` is
    None and the checkpoint has none (it was trained without text)."""
    if source is not None and not isinstance(source, str | Path):
        return source
    path = Path(checkpoint if source is None else source)
    if path.is_dir():
        path = path / MODEL_FILE
    if source is None and not path.is_file():
        return None
    if not path.is_file():
        raise FileNotFoundError(f"--tokenizer {source}: no SentencePiece model at {path}")
    try:
        return TextTokenizer.load(path)
    except (RuntimeError, ValueError) as e:  # SentencePiece's parse error names no file and spans lines
        raise ValueError(f"{path}: not a readable SentencePiece model: {' '.join(str(e).split())}") from e


def load_pretrained(checkpoint: str | Path, *, tokenizer=None, device: str = "cpu") -> Pretrained:
    """Load ``checkpoint`` (a checkpoint or training run directory) for inference on ``device``.

    ``tokenizer``: a :class:`~gato.tokenizers.text.TextTokenizer`, a ``tokenizer.model`` path or a directory
    holding one; None takes the checkpoint's own, if it has one. The small files are read before the weights,
    so a bad one is reported without waiting for the model."""
    path = resolve_checkpoint(checkpoint)
    tok = load_tokenizer(tokenizer, path)
    seq_len = default_max_context(path)
    model = GatoModel.from_pretrained(path, map_location=device).eval()
    return Pretrained(path, model, tok, seq_len)

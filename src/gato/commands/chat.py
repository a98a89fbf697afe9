"""``gato chat``: talk with a checkpoint (paper §4.2, "Chitchat with Gato": the model prompted as a chat bot).

Reads one message per line from stdin until EOF or ``/quit`` and prints ``Gato: <reply>`` for each; the whole
dialogue stays in the context (oldest turns dropped when it outgrows the training context). Works the same
with piped input: ``printf 'hello\\nwho are you?\\n' | gato chat --checkpoint runs/tiny``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

from gato.utils.config_cli import add_config_arguments, config_from_args, option

NAME = "chat"
HELP = "chat with a checkpoint: lines from stdin, replies sampled in the text token range (EOF or /quit ends)"


@dataclass(frozen=True)
class ChatConfig:
    """Options of ``gato chat``; ``--max-tokens`` is checked against the context once the checkpoint is loaded."""

    checkpoint: str = option(help="checkpoint directory (model.safetensors) or a training run directory")
    temperature: float = option(0.9, "sampling temperature, 0 = greedy")
    max_tokens: int = option(64, "most tokens per reply (default 64)")
    prompt_file: str | None = option(None, "text file replacing the default dialogue preamble")
    seed: int | None = option(None, "seed the sampling of reply k with SEED + k (default: unseeded)")
    tokenizer: str | None = option(None, "SentencePiece model (default: the checkpoint's tokenizer.model)")
    max_context: int | None = option(None, "context window in tokens (default: the training seq_len)")
    device: str = option("cpu", "torch device of the model")

    def validate(self) -> None:
        from gato.utils.checks import require

        require(
            [
                ("--temperature", self.temperature, self.temperature >= 0, ">= 0 (0: greedy)"),
                (
                    "--max-context",
                    self.max_context,
                    self.max_context is None or self.max_context >= 2,
                    ">= 2 tokens (omit it for the training seq_len)",
                ),
            ]
        )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser, ChatConfig)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gato.utils.checks import require
    from gato.vl.generate import AGENT, DEFAULT_PREAMBLE, Dialogue, load_generator

    cfg = config_from_args(args, ChatConfig)
    cfg.validate()
    preamble = Path(cfg.prompt_file).read_text() if cfg.prompt_file else DEFAULT_PREAMBLE
    gen = load_generator(cfg.checkpoint, tokenizer=cfg.tokenizer, device=cfg.device, max_context=cfg.max_context)
    require(
        [
            (
                "--max-tokens",
                cfg.max_tokens,
                1 <= cfg.max_tokens < gen.max_context,
                f"in [1, {gen.max_context}), the context",
            )
        ]
    )
    dialogue = Dialogue(gen, preamble, max_tokens=cfg.max_tokens, temperature=cfg.temperature, seed=cfg.seed)
    interactive = sys.stdin.isatty()
    if interactive:
        print(f"gato chat ({gen.checkpoint}); empty line skips, /quit or Ctrl-D ends", flush=True)
    while True:
        if interactive:
            print("User: ", end="", flush=True)
        line = sys.stdin.readline()
        if not line:
            break
        message = line.strip()
        if message == "/quit":
            break
        if not message:
            continue
        print(f"{AGENT}: {dialogue.reply(message)}", flush=True)
    return 0

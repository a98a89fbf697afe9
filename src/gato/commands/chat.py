"""``gato chat``: talk with a checkpoint (paper §4.2, "Chitchat with Gato": the model prompted as a chat bot).

Reads one message per line from stdin until EOF or ``/quit`` and prints ``Gato: <reply>`` for each; the whole
dialogue stays in the context (oldest turns dropped when it outgrows the training context). Works the same
with piped input: ``printf 'hello\\nwho are you?\\n' | gato chat --checkpoint runs/tiny``.
"""

from __future__ import annotations

import argparse
import sys

NAME = "chat"
HELP = "chat with a checkpoint: lines from stdin, replies sampled in the text token range (EOF or /quit ends)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--checkpoint", required=True, help="checkpoint directory (model.safetensors) or a training run directory")
    a("--temperature", type=float, default=0.9, help="sampling temperature (0 = greedy; default 0.9)")
    a("--max-tokens", type=int, default=64, help="most tokens per reply (default 64)")
    a("--prompt-file", default=None, help="text file replacing the default dialogue preamble")
    a("--seed", type=int, default=None, help="seed the sampling of reply k with SEED + k (default: unseeded)")
    a("--tokenizer", default=None, help="SentencePiece model (default: the checkpoint's tokenizer.model)")
    a("--max-context", type=int, default=None, help="context window in tokens (default: the training seq_len)")
    a("--device", default="cpu", help="torch device of the model")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gato.utils.checks import require
    from gato.vl.generate import AGENT, DEFAULT_PREAMBLE, Dialogue, load_generator

    require(
        [
            ("--temperature", args.temperature, args.temperature >= 0, ">= 0 (0: greedy)"),
            (
                "--max-context",
                args.max_context,
                args.max_context is None or args.max_context >= 2,
                ">= 2 tokens (omit it for the training seq_len)",
            ),
        ]
    )
    preamble = Path(args.prompt_file).read_text() if args.prompt_file else DEFAULT_PREAMBLE
    gen = load_generator(args.checkpoint, tokenizer=args.tokenizer, device=args.device, max_context=args.max_context)
    require(
        [
            (
                "--max-tokens",
                args.max_tokens,
                1 <= args.max_tokens < gen.max_context,
                f"in [1, {gen.max_context}), the context",
            )
        ]
    )
    dialogue = Dialogue(gen, preamble, max_tokens=args.max_tokens, temperature=args.temperature, seed=args.seed)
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

"""Settings of one evaluation run (``gato eval``, :func:`gato.evaluate.suite.run_suite`).

Kept apart from :mod:`gato.evaluate.suite`, which loads torch, so that building ``gato eval --help`` from the
fields' help (:mod:`gato.utils.config_cli`) stays fast.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass

from gato.utils.config_cli import option
from gato.utils.decoding import DECODES
from gato.utils.history import history_rules
from gato.utils.precision import PRECISIONS
from gato.utils.seeds import EVAL_SEED_BASE


@dataclass(kw_only=True)
class SuiteConfig:
    """Options of ``gato eval``; keyword-only, so required fields can follow defaulted ones in flag order."""

    checkpoint: str = option(MISSING, "checkpoint directory (model.safetensors) or a training run directory")
    tasks: list[str] = option(MISSING, "task ids, globs ('babyai/*') or 'all'")
    episodes: int = option(50, "episodes per task (the paper uses 50)")
    out: str = option(MISSING, "output directory for eval_info.json, figure5.png and videos/")
    batch: int = option(16, "environments stepped at once (one batched forward per token)")
    seed: int = option(
        EVAL_SEED_BASE,  # apart from collection's seeds (gato.utils.seeds)
        f"episode i of a task uses environment seed SEED + i (default: {EVAL_SEED_BASE}, apart from the seeds "
        "gato collect trained on: 0 + i by default)",
    )
    data: str | None = option(
        None,
        "dataset directory (the one gato collect --out wrote) or one task's directory in it: prompts (kept "
        "demonstrations) and card.json returns",
    )
    temperature: float = option(0.0, "0 = greedy; > 0 samples within each action token's range")
    continuous_decode: str = option(
        "median",
        "greedy point of a continuous action dimension's bin distribution: median (default), mean, or mode "
        "(the argmax bin; docs/design.md measures them)",
        choices=DECODES,
    )
    parallel_actions: list[str] | None = option(
        None,  # None: off; [] or ["*"]: all tasks; else fnmatch patterns
        "sample all action tokens in one forward (appendix G; model trained with zero_action_inputs); "
        "no PATTERN = every task, else only tasks matching a glob",
        nargs="*",
        metavar="PATTERN",
    )
    timeout_s: float | None = option(None, "per-episode environment time budget (default: the task's)")
    video: bool = option(False, "write mp4s of the first --video-episodes episodes per task")
    video_episodes: int = option(1, "episodes per task recorded with --video")
    max_context: int | None = option(None, "context window in tokens (default: training seq_len, or 1024)")
    prompt_tokens: int | None = option(None, "prompt budget in tokens (default: max_context / 2)")
    prompt_from: str = option("start", "first (paper §2.4) or last timesteps", choices=("start", "end"))
    history_steps: list[str] | None = option(
        None,
        "past timesteps of the episode kept in the context after the prompt, per task: N for every task, or "
        "PATTERN=N for the tasks matching a glob (the last matching rule wins); unset: as many as --max-context "
        "holds; 0: the prompt and the current observation only",
        nargs="+",
        metavar="[PATTERN=]N",
    )
    reference_episodes: int = option(20, "episodes to measure random/expert returns without a card")
    max_steps: int | None = option(
        None,
        "cap every episode at this many env steps (below a task's own cap, its random/expert returns are "
        "then measured under the same cap instead of read from its card)",
    )
    max_minutes: float | None = option(
        None,
        "wall-clock budget of the whole run, from its start: at its end no episode starts and the running ones "
        "are dropped unscored (episodes start round by round, so every task keeps about as many; eval_info.json "
        "records each task's count and episodes_not_run)",
    )
    backend: str = option("process", "environment workers: processes or Ray actors", choices=("process", "ray"))
    envs_per_worker: int = option(1, "environments per worker process / Ray actor")
    tokenizer: str | None = option(None, "SentencePiece model for text observations (default: the checkpoint's)")
    device: str = option("cpu", "torch device of the model")
    precision: str = option(
        "auto",  # resolved by run_suite (gato.utils.precision); eval_info records bf16 or fp32
        "auto (default): bf16 where the device runs it natively (CUDA, or a CPU with AMX or AVX512-BF16), "
        "else fp32; bf16: forwards under bf16 autocast (as in training) with bf16 KV caches; fp32: exact reference",
        choices=PRECISIONS,
    )

    def validate(self) -> None:
        """Reject bad settings up front, naming the ``gato eval`` flag and the allowed range."""
        from gato.data.store import data_dir_kind
        from gato.utils.checks import require

        checks = [
            ("--episodes", self.episodes, self.episodes >= 1, ">= 1"),
            ("--batch", self.batch, self.batch >= 1, ">= 1"),
            ("--envs-per-worker", self.envs_per_worker, self.envs_per_worker >= 1, ">= 1"),
            ("--video-episodes", self.video_episodes, self.video_episodes >= 0, ">= 0"),
            ("--reference-episodes", self.reference_episodes, self.reference_episodes >= 1, ">= 1"),
            ("--temperature", self.temperature, self.temperature >= 0, ">= 0 (0: greedy)"),
            ("--continuous-decode", self.continuous_decode, self.continuous_decode in DECODES, f"one of {DECODES}"),
            ("--timeout-s", self.timeout_s, self.timeout_s is None or self.timeout_s > 0, "> 0 seconds"),
            ("--max-context", self.max_context, self.max_context is None or self.max_context >= 2, ">= 2 tokens"),
            ("--prompt-tokens", self.prompt_tokens, self.prompt_tokens is None or self.prompt_tokens >= 0, ">= 0"),
            ("--max-minutes", self.max_minutes, self.max_minutes is None or self.max_minutes > 0, "> 0 minutes"),
            ("--max-steps", self.max_steps, self.max_steps is None or self.max_steps >= 1, ">= 1 env step"),
            ("--prompt-from", self.prompt_from, self.prompt_from in ("start", "end"), "'start' or 'end'"),
            ("--precision", self.precision, self.precision in PRECISIONS, "'auto', 'bf16' or 'fp32'"),
        ]
        require(checks)
        history_rules(self.history_steps)  # raises naming the flag and the bad rule
        if self.data is not None:
            data_dir_kind(self.data, "--data")  # a dataset root or one task's directory

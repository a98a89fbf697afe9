"""Typed training configuration (CleanRL style): one dataclass whose field help builds the CLI.

Defaults follow appendix D (pretraining) and appendix E (fine-tuning); fields left ``None`` take the
per-preset value from :data:`PRESET_DEFAULTS` (paper table D.1 for the paper presets, higher learning rates
and shorter warm-ups for the CPU presets) when :meth:`TrainConfig.resolved` is called.
"""

from __future__ import annotations

import argparse
from dataclasses import MISSING, asdict, dataclass, replace

from gato.model.configuration_gato import PAPER_PRESETS, PRESETS
from gato.utils.config_cli import add_config_arguments, config_from_args, option
from gato.utils.history import history_rules
from gato.utils.precision import PRECISIONS

# Per-preset defaults: max_lr, warmup_steps, decay_steps (None = run length), global batch, seq_len, whether
# textual observations are targets, packing, whether the output leaves out the text ids no tokenizer piece has, and
# whether the blocks are compiled (gato.train.compiling)
_PAPER = dict(
    warmup_steps=15_000,
    decay_steps=1_000_000,
    batch_size=512,
    seq_len=1024,
    obs_text_targets=True,
    pack=False,
    live_vocab=False,
    compile=False,
)
_CPU = dict(
    decay_steps=None, batch_size=8, seq_len=1024, obs_text_targets=False, pack=True, live_vocab=True, compile=True
)
PRESET_DEFAULTS: dict[str, dict] = {
    "debug": dict(
        lr=1e-3,
        warmup_steps=20,
        decay_steps=None,
        batch_size=4,
        seq_len=128,
        obs_text_targets=True,
        pack=False,
        live_vocab=False,
        compile=False,
    ),
    # textual observations are inputs only on the CPU presets: as targets they cut BabyAI GoToRedBall from 31.9
    # to 0.7 normalized; windows are packed with whole episodes (no padding; Pendulum -24.1 -> -11.6, DM Control
    # cartpole-balance 14.2 -> 18.8) (bench/learnability.py, docs/design.md); the output covers only the text ids
    # the tokenizer has (config.text_vocab_size: the step time is mostly the softmax over the vocabulary)
    "tiny": dict(lr=1e-3, warmup_steps=100, **_CPU),
    "small": dict(lr=6e-4, warmup_steps=200, **_CPU),
    # Appendix D / table D.1: warm-up 15k steps from 1e-7, cosine decay by 10x over 1M steps, batch 512 x 1024
    "gato-79m": dict(lr=1e-4, **_PAPER),
    "gato-364m": dict(lr=2e-4, **_PAPER),
    "gato-1.18b": dict(lr=1e-4, **_PAPER),
}
FINETUNE_LR = 1e-5  # appendix E: Adam, constant learning rate
FINETUNE_DROPOUT = 0.1


@dataclass(frozen=True)
class TrainConfig:
    """Options of ``gato train``."""

    out: str = option(MISSING, "run directory: checkpoints, metrics.jsonl and TensorBoard logs")
    preset: str | None = option(
        None, f"model preset: {', '.join(PRESETS)} (taken from the checkpoint with --init-from)"
    )
    data: tuple[str, ...] = option((), "dataset directories for gato.data.sampler.MixtureSampler", nargs="+")
    tasks_module: tuple[str, ...] = option(
        (),
        "modules imported first: yours that register tasks (gato.register_task) or data formats, as "
        "gato collect/eval --tasks-module (MODULE, MODULE:FUNCTION or a .py file; docs/byo_env.md)",
        nargs="+",
        metavar="MODULE",
    )
    domain_weights: tuple[str, ...] = option(
        (),
        "mixture weights as DOMAIN=W, e.g. babyai=3 metaworld=3 (unlisted domains weigh 1; default uniform)",
        nargs="+",
        metavar="DOMAIN=W",
    )
    steps: int = option(1000, "total optimizer steps of the run (a resumed run continues up to this step)")
    resume: bool = option(False, "continue from RUN_DIR/latest if it exists (exact on the same world size)")
    seed: int = option(0, "seed of the model init, data sampling and stochastic depth")
    batch_size: int | None = option(None, "global batch size in sequences, split evenly over ranks (default: preset)")
    seq_len: int | None = option(None, "sequence length L in tokens (default: preset)")
    lr: float | None = option(None, "maximum learning rate (default: preset; 1e-5 with --finetune)")
    min_lr_ratio: float = option(0.1, "cosine decay floor as a fraction of the maximum learning rate (appendix D)")
    warmup_steps: int | None = option(None, "linear warm-up steps from 1e-7 (default: preset)")
    decay_steps: int | None = option(None, "step at which the cosine reaches its floor (default: preset, else --steps)")
    weight_decay: float = option(0.1, "AdamW weight decay (not on norms, biases, position tables)")
    beta1: float = option(0.9, "Adam beta1")
    beta2: float = option(0.95, "Adam beta2")
    eps: float = option(1e-8, "Adam epsilon")
    grad_clip: float = option(1.0, "global gradient-norm clipping threshold (0 disables)")
    dropout: float | None = option(None, "dropout rate (default: 0 pretraining, 0.1 fine-tuning)")
    stochastic_depth: float | None = option(
        None, "sub-layer skip probability (default: 0.1 pretraining, 0 fine-tuning)"
    )
    max_minutes: float = option(
        0.0,
        "training-time limit in minutes, then checkpoint (0: no limit); with --schedule steps it limits this "
        "invocation, with --schedule time it is the run's budget, which a resumed run continues",
    )
    stop_after_minutes: float = option(0.0, "stop this invocation after S minutes and checkpoint (0: no limit)")
    save_every: int = option(500, "checkpoint every K steps (and at the end)")
    keep_last: int = option(0, "keep only the newest K checkpoints (0 keeps all)")
    log_every: int = option(10, "log metrics every K steps")
    tokenizer: str | None = option(None, "SentencePiece tokenizer.model (or a directory holding one) for text data")
    init_from: str | None = option(None, "initialize weights from this checkpoint directory")
    finetune: bool = option(
        False, "fine-tuning setup of appendix E: Adam, constant lr 1e-5, dropout 0.1, no stoch. depth"
    )
    zero_action_inputs: bool | None = option(
        None,
        "zero action-token input embeddings for parallel action sampling (app. G) (default: preset, or the "
        "checkpoint's with --init-from/--resume)",
        negatable=True,
    )
    zero_continuous_actions: bool | None = option(
        None,
        "with --zero-action-inputs, zero continuous action tokens too (appendix G); --no-zero-continuous-actions "
        "zeroes discrete ones only (default: preset, or the checkpoint's)",
        negatable=True,
    )
    value_embedding: bool | None = option(
        None,
        "continuous tokens add a learned linear term of their bin's value (config.value_embedding) "
        "(default: preset, or the checkpoint's)",
        negatable=True,
    )
    value_output: bool | None = option(
        None,
        "continuous bins' output rows add a learned parabola in their value (config.value_output) "
        "(default: preset, or the checkpoint's)",
        negatable=True,
    )
    kind_embedding: bool | None = option(
        None,
        "add a learned modality embedding per token kind (config.kind_embedding) (default: preset, or the "
        "checkpoint's)",
        negatable=True,
    )
    observation_lookup: bool | None = option(
        None,
        "continuous observation tokens' embeddings include their bin's lookup row; --no-observation-lookup "
        "keeps only the value term (config.observation_lookup) (default: preset, or the checkpoint's)",
        negatable=True,
    )
    value_octaves: int | None = option(
        None,
        "Fourier octaves of the value term (config.value_octaves; 0: linear in the mu-law code) "
        "(default: preset, or the checkpoint's)",
    )
    timestep_summary: bool | None = option(
        None,
        "add to each separator's embedding a linear map of its timestep's continuous observation values "
        "(config.timestep_summary) (default: preset, or the checkpoint's)",
        negatable=True,
    )
    summary_only: bool | None = option(
        None,
        "discrete and continuous observation tokens are read through their separator's summary only and leave "
        "the sequence, so windows hold seq-len tokens of the rest (config.summary_only; needs "
        "--timestep-summary) (default: preset, or the checkpoint's)",
        negatable=True,
    )
    loss_per_sequence: bool | None = option(
        None,
        "each sequence's targets share one unit of loss weight, so domain weights are loss weights; off: every "
        "target weighs one (eq. 2) (config.loss_per_sequence) (default: preset, or the checkpoint's)",
        negatable=True,
    )
    label_sigma: float | None = option(
        None,
        "continuous action targets: Gaussian over bins with this std in bins, 0 = one-hot "
        "(config.continuous_label_sigma) (default: preset, or the checkpoint's)",
    )
    output_sigma: float | None = option(
        None,
        "continuous bins' logits: a Gaussian of this std (value units) around a learned centre, 0 = the tied "
        "rows (config.continuous_output_sigma) (default: preset, or the checkpoint's)",
    )
    obs_text_targets: bool | None = option(
        None,
        "textual observations (e.g. BabyAI missions) are loss targets, as well as actions (default: preset)",
        negatable=True,
    )
    pack: bool | None = option(
        None,
        "fill a window longer than its episode with the task's following episodes instead of padding "
        "(gato.data.sampler) (default: preset)",
        negatable=True,
    )
    early_windows: float = option(
        0.0,
        "probability that a window starts at one of its episode's first --early-steps timesteps instead of any "
        "(0: uniform starts, the paper's reading; gato.data.sampler)",
    )
    early_steps: int = option(64, "the timesteps --early-windows draws its starts from")
    history_steps: tuple[str, ...] = option(
        (),
        "past timesteps a training token may attend to, per task, as gato eval --history-steps: N for every task "
        "or PATTERN=N for the tasks matching a glob (the last matching rule wins); 0 trains an action from its own "
        "timestep alone, the context gato eval --history-steps TASK=0 deploys (default: unlimited, the paper)",
        nargs="+",
        metavar="[PATTERN=]N",
    )
    live_vocab: bool | None = option(
        None,
        "the output leaves out the text ids past the text tokenizer's size (past the 1,024 discrete ids without "
        "one): no logit, no softmax term (config.text_vocab_size); --no-live-vocab keeps all 32,000, the literal "
        "reading (default: preset; a resumed run keeps its checkpoint's)",
        negatable=True,
    )
    schedule: str | None = option(
        None,
        "'steps': cosine over --decay-steps; 'time': the cosine's progress is the fraction of --max-minutes "
        "spent, so a run cut by the clock ends at the floor (default: time with --max-minutes on CPU presets)",
        choices=("steps", "time"),
    )
    no_rope: bool = option(False, "no rotary positions in attention (config.rope=False; the paper read literally)")
    precision: str = option(
        "auto",
        "auto (bf16 autocast where the hardware runs bf16 natively: CUDA, or a CPU with AMX or AVX512-BF16; "
        "fp32 elsewhere), bf16 or fp32",
        choices=PRECISIONS,
    )
    device: str = option("auto", "auto, cpu or cuda")
    compile: bool | None = option(
        None,
        "compile each transformer block with torch.compile (fixed shapes, compiled before the first step in "
        "10-40 s; eager, with a warning, where compilation fails; bench/train_throughput.py --compile measures "
        "the gain) (default: on for tiny and small, off for fine-tuning and the other presets)",
        negatable=True,
    )
    peak_flops: float | None = option(None, "peak FLOP/s per device for MFU (default: 1.97e12 bf16 on CPU)")
    num_threads: int = option(
        0, "torch CPU threads per process (0: PyTorch's default; shared cores run faster with fewer)"
    )
    progress: bool = option(True, "show a tqdm progress bar (rank 0)", negatable=True)

    def resolved(self) -> TrainConfig:
        """Fill preset-dependent defaults and validate. ``preset`` must be known by now."""
        if self.preset not in PRESET_DEFAULTS:
            raise ValueError(f"unknown preset {self.preset!r}; valid presets: {', '.join(PRESET_DEFAULTS)}")
        self.validate()  # the given values first: a 0 would otherwise be replaced by the preset's default
        d = PRESET_DEFAULTS[self.preset]
        cfg = replace(
            self,
            batch_size=self.batch_size or d["batch_size"],
            seq_len=self.seq_len or d["seq_len"],
            lr=self.lr if self.lr is not None else (FINETUNE_LR if self.finetune else d["lr"]),
            warmup_steps=self.warmup_steps
            if self.warmup_steps is not None
            else (0 if self.finetune else d["warmup_steps"]),
            decay_steps=self.decay_steps or d["decay_steps"] or self.steps,
            dropout=self.dropout if self.dropout is not None else (FINETUNE_DROPOUT if self.finetune else None),
            obs_text_targets=self.obs_text_targets if self.obs_text_targets is not None else d["obs_text_targets"],
            pack=self.pack if self.pack is not None else d["pack"],
            live_vocab=self.live_vocab if self.live_vocab is not None else d["live_vocab"],
            # fine-tuning trains in short calls (one per evaluation): each would pay the compilation again
            compile=self.compile if self.compile is not None else d["compile"] and not self.finetune,
            schedule=self.schedule
            or ("time" if self.max_minutes > 0 and not self.finetune and self.preset not in PAPER_PRESETS else "steps"),
        )
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Refuse bad numbers before any work (and before torch threads are set), naming the ``--flag``."""
        from gato.utils.checks import flag_of, require

        require(
            [
                (*flag_of(self, "max_minutes"), self.max_minutes >= 0, ">= 0 (0: no limit)"),
                (*flag_of(self, "stop_after_minutes"), self.stop_after_minutes >= 0, ">= 0 (0: no limit)"),
                (*flag_of(self, "num_threads"), self.num_threads >= 0, ">= 0 (0: PyTorch's default)"),
                *((*flag_of(self, k), getattr(self, k) >= 1, ">= 1") for k in ("steps", "save_every", "log_every")),
                # None means "the preset's value"; a 0 given on purpose must not silently become it
                (*flag_of(self, "batch_size"), self.batch_size is None or self.batch_size >= 1, ">= 1"),
                (*flag_of(self, "seq_len"), self.seq_len is None or self.seq_len >= 2, ">= 2 tokens"),
                (*flag_of(self, "lr"), self.lr is None or self.lr > 0, "> 0"),
                (*flag_of(self, "warmup_steps"), self.warmup_steps is None or self.warmup_steps >= 0, ">= 0"),
                (*flag_of(self, "decay_steps"), self.decay_steps is None or self.decay_steps >= 1, ">= 1"),
                (*flag_of(self, "min_lr_ratio"), 0 <= self.min_lr_ratio <= 1, "in [0, 1]"),
                (*flag_of(self, "early_windows"), 0 <= self.early_windows <= 1, "in [0, 1]"),
                (*flag_of(self, "early_steps"), self.early_steps >= 1, ">= 1"),
                (
                    *flag_of(self, "label_sigma"),
                    self.label_sigma is None or 0 <= self.label_sigma <= 256,
                    "in [0, 256] bins",
                ),
                (
                    *flag_of(self, "output_sigma"),
                    self.output_sigma is None or 0 <= self.output_sigma <= 2,
                    "in [0, 2] (value units)",
                ),
                *(
                    (*flag_of(self, k), getattr(self, k) >= 0, ">= 0")
                    for k in ("keep_last", "grad_clip", "weight_decay", "eps")
                ),
                *((*flag_of(self, k), 0 <= getattr(self, k) < 1, "in [0, 1)") for k in ("beta1", "beta2")),
                (*flag_of(self, "precision"), self.precision in PRECISIONS, "'auto', 'bf16' or 'fp32'"),
                (*flag_of(self, "device"), self.device in ("auto", "cpu", "cuda"), "'auto', 'cpu' or 'cuda'"),
            ]
        )
        self.domain_weight_map()
        history_rules(self.history_steps)  # raises naming the flag and the bad rule
        if self.schedule == "time" and self.max_minutes <= 0:
            raise ValueError("--schedule time needs --max-minutes M (the training-time budget the cosine spans)")
        if self.finetune and not (self.init_from or self.resume):
            raise ValueError("--finetune needs --init-from DIR (a pretrained checkpoint) or --resume")

    def domain_weight_map(self) -> dict[str, float]:
        """``--domain-weights`` as ``{domain: weight}`` (the sampler checks the domains exist)."""
        out: dict[str, float] = {}
        for item in self.domain_weights:
            name, sep, value = item.partition("=")
            try:
                w = float(value)
            except ValueError:
                w = float("nan")
            if not sep or not name or not w >= 0 or w == float("inf"):
                raise ValueError(f"TrainConfig.domain_weights: {item!r} is not DOMAIN=W with a finite W >= 0")
            if name in out:
                raise ValueError(f"TrainConfig.domain_weights: domain {name!r} given twice")
            out[name] = w
        return out

    def to_dict(self) -> dict:
        d = asdict(self)
        d["data"], d["domain_weights"] = list(d["data"]), list(d["domain_weights"])
        d["tasks_module"], d["history_steps"] = list(d["tasks_module"]), list(d["history_steps"])
        return d


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``gato train``: one per :class:`TrainConfig` field (:mod:`gato.utils.config_cli`)."""
    add_config_arguments(parser, TrainConfig)


def from_args(args: argparse.Namespace) -> TrainConfig:
    return config_from_args(args, TrainConfig)

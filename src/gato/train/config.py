"""Typed training configuration (CleanRL style): one dataclass whose field help builds the CLI.

Defaults follow appendix D (pretraining) and appendix E (fine-tuning); fields left ``None`` take the
per-preset value from :data:`PRESET_DEFAULTS` (paper table D.1 for the paper presets, higher learning rates
and shorter warm-ups for the CPU presets) when :meth:`TrainConfig.resolved` is called.
"""

from __future__ import annotations

import argparse
import types
import typing
from dataclasses import MISSING, asdict, dataclass, field, fields, replace

from gato.model.configuration_gato import PAPER_PRESETS, PRESETS
from gato.utils.checks import flag_name
from gato.utils.precision import PRECISIONS


def _f(default, help: str, **kw):
    return field(default=default, metadata={"help": help, **kw})


# Per-preset defaults: max_lr, warmup_steps, decay_steps (None = run length), global batch, seq_len, and whether
# textual observations are targets
_PAPER = dict(
    warmup_steps=15_000, decay_steps=1_000_000, batch_size=512, seq_len=1024, obs_text_targets=True, pack=False
)
PRESET_DEFAULTS: dict[str, dict] = {
    "debug": dict(
        lr=1e-3, warmup_steps=20, decay_steps=None, batch_size=4, seq_len=128, obs_text_targets=True, pack=False
    ),
    # textual observations are inputs only on the CPU presets: as targets they cut BabyAI GoToRedBall from 31.9
    # to 0.7 normalized; windows are packed with whole episodes (no padding; Pendulum -24.1 -> -11.6, DM Control
    # cartpole-balance 14.2 -> 18.8) (bench/learnability.py, docs/design.md)
    "tiny": dict(
        lr=1e-3, warmup_steps=100, decay_steps=None, batch_size=8, seq_len=1024, obs_text_targets=False, pack=True
    ),
    "small": dict(
        lr=6e-4, warmup_steps=200, decay_steps=None, batch_size=8, seq_len=1024, obs_text_targets=False, pack=True
    ),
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

    out: str = _f(MISSING, "run directory: checkpoints, metrics.jsonl and TensorBoard logs", required=True)
    preset: str | None = _f(None, f"model preset: {', '.join(PRESETS)} (taken from the checkpoint with --init-from)")
    data: tuple[str, ...] = _f((), "dataset directories for gato.data.sampler.MixtureSampler", nargs="+")
    tasks_module: tuple[str, ...] = _f(
        (), "modules imported first: yours that register tasks (gato.register_task) or data formats, as "
        "gato collect/eval --tasks-module (MODULE, MODULE:FUNCTION or a .py file; docs/byo_env.md)",
        nargs="+", metavar="MODULE",
    )  # fmt: skip
    domain_weights: tuple[str, ...] = _f(
        (), "mixture weights as DOMAIN=W, e.g. babyai=3 metaworld=3 (unlisted domains weigh 1; default uniform)",
        nargs="+", metavar="DOMAIN=W",
    )  # fmt: skip
    steps: int = _f(1000, "total optimizer steps of the run (a resumed run continues up to this step)")
    resume: bool = _f(False, "continue from RUN_DIR/latest if it exists (exact on the same world size)")
    seed: int = _f(0, "seed of the model init, data sampling and stochastic depth")
    batch_size: int | None = _f(None, "global batch size in sequences, split evenly over ranks (default: preset)")
    seq_len: int | None = _f(None, "sequence length L in tokens (default: preset)")
    lr: float | None = _f(None, "maximum learning rate (default: preset; 1e-5 with --finetune)")
    min_lr_ratio: float = _f(0.1, "cosine decay floor as a fraction of the maximum learning rate (appendix D)")
    warmup_steps: int | None = _f(None, "linear warm-up steps from 1e-7 (default: preset)")
    decay_steps: int | None = _f(None, "step at which the cosine reaches its floor (default: preset, else --steps)")
    weight_decay: float = _f(0.1, "AdamW weight decay (not on norms, biases, position tables)")
    beta1: float = _f(0.9, "Adam beta1")
    beta2: float = _f(0.95, "Adam beta2")
    eps: float = _f(1e-8, "Adam epsilon")
    grad_clip: float = _f(1.0, "global gradient-norm clipping threshold (0 disables)")
    dropout: float | None = _f(None, "dropout rate (default: 0 pretraining, 0.1 fine-tuning)")
    stochastic_depth: float | None = _f(None, "sub-layer skip probability (default: 0.1 pretraining, 0 fine-tuning)")
    max_minutes: float = _f(
        0.0, "training-time limit in minutes, then checkpoint (0: no limit); with --schedule steps it limits this "
        "invocation, with --schedule time it is the run's budget, which a resumed run continues",
    )  # fmt: skip
    stop_after_minutes: float = _f(0.0, "stop this invocation after S minutes and checkpoint (0: no limit)")
    save_every: int = _f(500, "checkpoint every K steps (and at the end)")
    keep_last: int = _f(0, "keep only the newest K checkpoints (0 keeps all)")
    log_every: int = _f(10, "log metrics every K steps")
    tokenizer: str | None = _f(None, "SentencePiece tokenizer.model (or a directory holding one) for text data")
    init_from: str | None = _f(None, "initialize weights from this checkpoint directory")
    finetune: bool = _f(False, "fine-tuning setup of appendix E: Adam, constant lr 1e-5, dropout 0.1, no stoch. depth")
    zero_action_inputs: bool | None = _f(
        None, "zero action-token input embeddings for parallel action sampling (app. G) (default: preset, or the "
        "checkpoint's with --init-from/--resume)", negatable=True,
    )  # fmt: skip
    value_embedding: bool | None = _f(
        None, "continuous tokens add a learned linear term of their bin's value (config.value_embedding) "
        "(default: preset, or the checkpoint's)", negatable=True,
    )  # fmt: skip
    value_output: bool | None = _f(
        None, "continuous bins' output rows add a learned Fourier function of their value (config.value_output) "
        "(default: preset, or the checkpoint's)", negatable=True,
    )  # fmt: skip
    kind_embedding: bool | None = _f(
        None, "add a learned modality embedding per token kind (config.kind_embedding) (default: preset, or the "
        "checkpoint's)", negatable=True,
    )  # fmt: skip
    observation_lookup: bool | None = _f(
        None, "continuous observation tokens' embeddings include their bin's lookup row; --no-observation-lookup "
        "keeps only the value term (config.observation_lookup) (default: preset, or the checkpoint's)",
        negatable=True,
    )  # fmt: skip
    value_octaves: int | None = _f(
        None, "Fourier octaves of the value term (config.value_octaves; 0: linear in the mu-law code) "
        "(default: preset, or the checkpoint's)",
    )  # fmt: skip
    timestep_summary: bool | None = _f(
        None, "add to each separator's embedding a linear map of its timestep's continuous observation values "
        "(config.timestep_summary) (default: preset, or the checkpoint's)", negatable=True,
    )  # fmt: skip
    label_sigma: float | None = _f(
        None, "continuous action targets: Gaussian over bins with this std in bins, 0 = one-hot "
        "(config.continuous_label_sigma) (default: preset, or the checkpoint's)",
    )  # fmt: skip
    obs_text_targets: bool | None = _f(
        None, "textual observations (e.g. BabyAI missions) are loss targets, as well as actions (default: preset)",
        negatable=True,
    )  # fmt: skip
    pack: bool | None = _f(
        None, "fill a window longer than its episode with the task's following episodes instead of padding "
        "(gato.data.sampler) (default: preset)", negatable=True,
    )  # fmt: skip
    schedule: str | None = _f(
        None, "'steps': cosine over --decay-steps; 'time': the cosine's progress is the fraction of --max-minutes "
        "spent, so a run cut by the clock ends at the floor (default: time with --max-minutes on CPU presets)",
        choices=("steps", "time"),
    )  # fmt: skip
    no_rope: bool = _f(False, "no rotary positions in attention (config.rope=False; the paper read literally)")
    precision: str = _f(
        "auto", "auto (bf16 autocast where the hardware runs bf16 natively: CUDA, or a CPU with AMX or AVX512-BF16; "
        "fp32 elsewhere), bf16 or fp32", choices=PRECISIONS,
    )  # fmt: skip
    device: str = _f("auto", "auto, cpu or cuda")
    compile: bool = _f(
        False, "compile each transformer block with torch.compile (fixed shapes; the first step pays ~30 s of "
        "compilation; bench/train_throughput.py --compile measures the gain)",
    )  # fmt: skip
    peak_flops: float | None = _f(None, "peak FLOP/s per device for MFU (default: 1.97e12 bf16 on CPU)")
    num_threads: int = _f(0, "torch CPU threads per process (0: PyTorch's default; shared cores run faster with fewer)")
    progress: bool = _f(True, "show a tqdm progress bar (rank 0)", negatable=True)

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
            schedule=self.schedule
            or ("time" if self.max_minutes > 0 and not self.finetune and self.preset not in PAPER_PRESETS else "steps"),
        )
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Refuse bad numbers before any work (and before torch threads are set), naming the ``--flag``."""
        from gato.utils.checks import flag_of, require

        require([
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
            (*flag_of(self, "label_sigma"), self.label_sigma is None or 0 <= self.label_sigma <= 256,
             "in [0, 256] bins"),
            *((*flag_of(self, k), getattr(self, k) >= 0, ">= 0")
              for k in ("keep_last", "grad_clip", "weight_decay", "eps")),
            *((*flag_of(self, k), 0 <= getattr(self, k) < 1, "in [0, 1)") for k in ("beta1", "beta2")),
            (*flag_of(self, "precision"), self.precision in PRECISIONS, "'auto', 'bf16' or 'fp32'"),
            (*flag_of(self, "device"), self.device in ("auto", "cpu", "cuda"), "'auto', 'cpu' or 'cuda'"),
        ])  # fmt: skip
        self.domain_weight_map()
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
        d["tasks_module"] = list(d["tasks_module"])
        return d


def _inner_type(tp):
    """``int | None`` -> int; ``tuple[str, ...]`` -> str."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return _inner_type(args[0])
    if typing.get_origin(tp) in (list, tuple):
        return args[0]
    return tp


def add_arguments(parser: argparse.ArgumentParser, cls=TrainConfig) -> None:
    """Add one ``--flag`` per dataclass field, help text and choices from the field metadata."""
    hints = typing.get_type_hints(cls)
    for f in fields(cls):
        flag = flag_name(f.name)
        meta, tp = dict(f.metadata), _inner_type(hints[f.name])
        help_text = meta.pop("help")
        negatable = meta.pop("negatable", False)
        if tp is bool:
            action = argparse.BooleanOptionalAction if negatable else "store_true"
            parser.add_argument(flag, action=action, default=f.default, help=help_text)
            continue
        default = None if f.default is MISSING else f.default
        if default not in (None, ()):
            help_text += f" (default: {default})"
        parser.add_argument(flag, type=tp, default=default, help=help_text, **meta)


def from_args(args: argparse.Namespace, cls=TrainConfig) -> TrainConfig:
    values = {f.name: getattr(args, f.name) for f in fields(cls)}
    values["data"] = tuple(values["data"] or ())
    values["tasks_module"] = tuple(values["tasks_module"] or ())
    values["domain_weights"] = tuple(values["domain_weights"] or ())
    return cls(**values)

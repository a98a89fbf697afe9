"""Gato model configuration and presets (paper appendix C.1, table C.1).

A :class:`GatoConfig` describes the architecture only; optimisation settings live in :mod:`gato.train.config`.
It round-trips through ``config.json`` so a checkpoint directory is self-describing.

Presets (parameter counts measured with ``GatoModel(get_preset(name)).num_parameters()``, tied embedding
counted once; ``trunk`` = transformer blocks only):

==============  ======  =====  =====  =====  ====  =============  =============
preset          blocks  heads  width  FFN    kv    total          trunk
==============  ======  =====  =====  =====  ====  =============  =============
``debug``       2       2      32     64     16    1,139,456      21,312
``tiny``        4       4      128    512    32    6,651,168      1,057,280
``small``       6       5      320    1280   64    24,038,336     9,863,040
``gato-79m``    8       24     768    3072   32    103,433,088    75,601,920
``gato-364m``   12      12     1536   6144   128   508,658,304    453,298,176
``gato-1.18b``  24      16     2048   8192   128   1,685,161,088  1,611,448,320
==============  ======  =====  =====  =====  ====  =============  =============

The paper presets follow table C.1 exactly (GEGLU with the listed feed-forward hidden size, key/value size
``head_dim``, attention projections ``width -> heads * head_dim``). Their measured totals exceed the paper's
names (79M, 364M, 1.18B): the paper does not say how it counted (a GEGLU FFN has 3 weight matrices, not 2),
so the names are kept as labels. ``debug``, ``tiny`` and ``small`` are sized for a 2-core CPU; most of their
parameters are the shared 33,025-entry embedding.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from gato.tokenizers.constants import (
    DISCRETE_VOCAB,
    MAX_OBS_POSITION,
    PATCH_SIZE,
    POSITION_BINS,
    TEXT_VOCAB,
    VOCAB_SIZE,
)

CONFIG_FILE = "config.json"


@dataclass(frozen=True)
class GatoConfig:
    """Architecture of a Gato decoder (paper §2.2, appendix C)."""

    name: str = "custom"
    """Preset name (informational)."""
    vocab_size: int = VOCAB_SIZE
    """Shared embedding / output vocabulary: text, discrete, continuous and separator ids (§2.1)."""
    n_layer: int = 2
    """Transformer blocks."""
    n_head: int = 2
    """Attention heads."""
    d_model: int = 32
    """Layer width (embedding size)."""
    d_ff: int = 64
    """GEGLU feed-forward hidden size."""
    head_dim: int = 16
    """Key/value size per head; attention projects ``d_model -> n_head * head_dim``."""
    patch_channels: int = 32
    """Channels of the image-patch ResNet v2 block (appendix C.2); GroupNorm uses gcd(32, channels) groups."""
    patch_stem: int = 4
    """Stride (and kernel) of the stem convolution before the ResNet block: 16x16 -> (16/stem)^2 grid."""
    position_bins: int = POSITION_BINS
    """Rows in each of the patch row / column position tables (appendix C.3)."""
    max_obs_positions: int = MAX_OBS_POSITION
    """Local observation positions; the table has one more row, the shared position (appendix C.3)."""
    dropout: float = 0.0
    """Dropout on embeddings, attention weights and residual branches (fine-tuning uses 0.1, appendix E)."""
    stochastic_depth: float = 0.1
    """Per-sample probability of skipping each attention and FFN sub-layer in training (appendix D)."""
    zero_action_inputs: bool = False
    """Zero the input embeddings of action tokens (``batch['is_action']``) for parallel action sampling
    (appendix G); the model applies it in training and inference alike."""
    zero_continuous_actions: bool = True
    """With ``zero_action_inputs``: continuous action tokens are zeroed too (appendix G). False zeroes discrete
    action tokens only, so a smooth controller still sees its previous action (the copycat shortcut that zeroing
    removes is a discrete-action failure, ``docs/results.md``); parallel sampling then serves discrete-action
    tasks only. True is appendix G's reading and that of the configs saved before the field existed."""
    rope: bool = True
    """Rotary position embeddings (RoPE, Su et al. 2021) over each row's token index in attention. The paper
    specifies only the embeddings it adds (local observation and patch positions, appendix C.3) and is silent on
    the transformer's own order signal; without one the model cannot tell the current timestep's observation from
    older ones (``docs/design.md``, measured). RoPE is relative, so a re-prefilled window stays exact.
    False reproduces the literal reading (no order signal) and the checkpoints saved before the field existed."""
    rope_base: float = 10000.0
    """RoPE frequency base."""
    value_embedding: bool = False
    """Add to each continuous token's lookup row a learned linear function of its bin's centre value ``c`` in
    [-1, 1] (the mu-law companded value for observations, the normalized value for actions):
    ``c * W[obs_pos]``, one direction per local observation position (appendix C.3's positions). Token ids,
    vocabulary and loss stay the paper's; a lookup row alone knows nothing of its bin's magnitude, so the model
    cannot interpolate between bins it has rarely seen (``docs/design.md``, measured). False: the paper's
    lookup only, and the configs saved before the field existed."""
    value_octaves: int = 0
    """With ``value_embedding``: besides ``c``, the value term takes ``sin(2^j pi c)`` and ``cos(2^j pi c)`` for
    ``j < value_octaves``, each with its own direction per local position. The mu-law code ``c`` is a log-warped
    value; a linear function of it cannot place a decision boundary finely away from 0, Fourier features can
    (``docs/design.md``, measured). 0: the linear term alone, and the configs saved before the field existed."""
    value_output: bool = False
    """Add ``c u + c^2 v`` (``c`` the bin's centre value, ``u, v`` learned) to each continuous bin's output row
    (the tied lookup row), so the logits over an action's 1024 bins hold a parabola in the value whose peak the
    model places linearly (a lookup row alone knows nothing of its neighbours). Ids and the loss stay the
    paper's. False: the paper's tied output, and the configs saved before the field existed."""
    continuous_output_sigma: float = 0.0
    """> 0: the logits of the continuous bins (what an action dimension is sampled from) are the log of a
    Gaussian of this std (in value units, the bins spanning [-1, 1]) centred at a learned linear read-out of
    the hidden state, in place of the tied lookup rows: 1024 independent rows learn each bin from its own
    rare examples, a Gaussian's centre learns from all of them as a regression does (``docs/design.md``,
    measured). Ids, sampling and the cross-entropy loss stay the paper's. 0: the tied rows (the paper), and
    the configs saved before the field existed."""
    kind_embedding: bool = False
    """Add a learned modality embedding (text, image, discrete, continuous, separator) to every token. The paper
    lets discrete values reuse text ids [0, 1024), so a grid cell's value 3 and the text piece 3 share one row;
    this tells them apart. False: the paper's reading, and the configs saved before the field existed."""
    observation_lookup: bool = True
    """A continuous *observation* token's input embedding includes its bin's lookup row (the paper). False drops
    that row for continuous observations (actions keep theirs; the tied output is unchanged), leaving the value
    term (``value_embedding``) and the positions: a lookup row of a bin rarely or never seen in training is
    near its random initialisation, so a closed-loop state between the stored ones adds noise that a smooth
    function of the value does not (``docs/design.md``, measured). Needs ``value_embedding``."""
    timestep_summary: bool = False
    """Add to each separator token's embedding the sum, over the observation tokens of its timestep, of
    ``c * U[obs_pos]`` for a continuous token (``c`` its bin's centre value, ``U`` a learned direction per local
    position) and of a learned row per (local position, value) for a discrete one: the token that predicts the
    action then holds a linear map of the whole observation vector (a one-hot grid for discrete values), as an
    MLP's first layer does, instead of having to gather it by attention. Ids and the loss stay the paper's. A
    chunk of a KV-cached forward must not split a timestep's observation from its separator (the policies
    append both in one forward). False: the paper's embedding, and the configs saved before the field existed."""
    summary_only: bool = False
    """With ``timestep_summary``: a timestep's discrete and continuous observation tokens are embedded, summed
    into its separator, and then leave the sequence, so the transformer sees ``[mission text, patches, '|',
    action]`` per timestep. Their ids, their tokenization (appendix B) and the loss stay the paper's; what
    changes is that an observation of 39 values (Meta-World) or 147 grid cells (BabyAI) costs the trunk one token
    instead of 39 or 147, so a window of the same length holds 9-15 times the timesteps and the action targets
    (``docs/design.md``, measured). Training windows are measured in the tokens the trunk sees (the sampler's
    ``summary_only``). False: every token enters the transformer (the paper), and the configs saved before the
    field existed. Needs ``timestep_summary``."""
    continuous_label_sigma: float = 0.0
    """Loss on continuous *action* targets: 0 is the paper's one-hot cross-entropy (§2.3, eq. 2); > 0 replaces
    the one-hot target by a Gaussian over the 1024 continuous bins with this standard deviation in bins
    (histogram loss, Imani & White 2018), crediting bins near the logged one. Only the training target changes."""
    loss_per_sequence: bool = False
    """Training objective: each sequence's targets share one unit of weight, so the batch loss is the mean over
    sequences of each one's mean target cross-entropy. False is eq. 2 read literally (every target weighs one),
    under which a domain's share of the gradient is its share of the *targets*: a 512-token text window holds
    511 targets, a BabyAI window 3 (its actions), so in the demo's mixture text took 54% of the loss and BabyAI
    0.7% whatever the domain weights (``bench/loss_share.py``). With this, the domain weights are the loss
    weights. Logged losses and ``GatoOutput.loss_sum / num_targets`` stay per target."""
    text_vocab_size: int = 0
    """Text ids the output covers: ids ``[text_vocab_size, 32000)`` get no logit (``-inf``: never a target, never
    sampled), so neither the loss nor sampling spends anything on pieces the text tokenizer does not have (the
    demo's has 8,000; data without text needs only the 1,024 ids discrete values share). With the paper's
    32,000-piece tokenizer nothing changes. Training time is dominated by the output layer and the softmax over
    the vocabulary at every target, so leaving 24,000 dead columns out speeds it up (``docs/design.md``,
    measured). The embedding table keeps every row, so a later run can widen it. 0: all 32,000 (the literal
    reading, and the configs saved before the field existed); else in [1024, 32000]."""
    layer_norm_eps: float = 1e-5
    init_std: float = 0.02
    """Std of the normal init of embeddings and linear layers (N(0, 1) embeddings cause denormals on CPU)."""

    def __post_init__(self) -> None:
        for key in ("vocab_size", "n_layer", "n_head", "d_model", "d_ff", "head_dim", "patch_channels", "patch_stem"):
            value = getattr(self, key)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"GatoConfig.{key} must be a positive int, got {value!r}")
        if PATCH_SIZE % self.patch_stem:
            raise ValueError(f"GatoConfig.patch_stem={self.patch_stem} must divide the patch size {PATCH_SIZE}")
        if not (isinstance(self.continuous_label_sigma, int | float) and 0.0 <= self.continuous_label_sigma <= 256):
            raise ValueError(
                f"GatoConfig.continuous_label_sigma must be in [0, 256] bins, got {self.continuous_label_sigma!r}"
            )
        sigma = self.continuous_output_sigma
        if not (isinstance(sigma, int | float) and 0.0 <= sigma <= 2.0):
            raise ValueError(f"GatoConfig.continuous_output_sigma must be in [0, 2] (value units), got {sigma!r}")
        if sigma > 0 and self.value_output:
            raise ValueError(
                "GatoConfig.continuous_output_sigma and value_output both set the continuous bins' logits; choose one"
            )
        for key in ("dropout", "stochastic_depth"):
            value = getattr(self, key)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"GatoConfig.{key} must be in [0, 1), got {value!r}")
        if not isinstance(self.value_octaves, int) or not 0 <= self.value_octaves <= 16:
            raise ValueError(f"GatoConfig.value_octaves must be an int in [0, 16], got {self.value_octaves!r}")
        if not self.observation_lookup and not self.value_embedding:
            raise ValueError(
                "GatoConfig.observation_lookup=False needs value_embedding=True (nothing else carries "
                "a continuous observation's value)"
            )
        if self.summary_only and not self.timestep_summary:
            raise ValueError(
                "GatoConfig.summary_only=True needs timestep_summary=True (the summary is what carries the "
                "dropped observation tokens)"
            )
        n = self.text_vocab_size
        if not isinstance(n, int) or not (n == 0 or DISCRETE_VOCAB <= n <= TEXT_VOCAB):
            raise ValueError(
                f"GatoConfig.text_vocab_size must be 0 (all {TEXT_VOCAB}) or in [{DISCRETE_VOCAB}, {TEXT_VOCAB}] "
                f"(discrete values share the first {DISCRETE_VOCAB} text ids), got {n!r}"
            )
        if self.vocab_size < VOCAB_SIZE:
            raise ValueError(f"GatoConfig.vocab_size={self.vocab_size} is smaller than the token layout's {VOCAB_SIZE}")

    @property
    def shared_position(self) -> int:
        """Index of the position-table row shared by actions, separators and text documents."""
        return self.max_obs_positions

    def replace(self, **changes) -> GatoConfig:
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise ValueError(f"unknown GatoConfig fields {unknown}; valid: {sorted(f.name for f in fields(self))}")
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> GatoConfig:
        valid = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - valid)
        if unknown:
            raise ValueError(f"unknown GatoConfig keys {unknown}; valid: {sorted(valid)}")
        d = {"rope": False, **d}  # configs saved before the field existed had no position signal in attention
        return cls(**d)

    def save(self, directory: str | Path) -> Path:
        path = Path(directory) / CONFIG_FILE
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> GatoConfig:
        """Load from a ``config.json`` file or a directory holding one."""
        p = Path(path)
        if p.is_dir():
            p = p / CONFIG_FILE
        if not p.is_file():
            raise FileNotFoundError(f"no {CONFIG_FILE} at {p}")
        return cls.from_dict(json.loads(p.read_text()))


# loss_per_sequence: in a mixture with text, eq. 2's per-target weighting gave BabyAI 0.7% of the loss; weighting
# sequences alike lifted three BabyAI tasks trained beside text from 16.0 / 22.0 to 46.4 / 57.4 normalized (two
# seeds, docs/results.md)
_CPU = dict(
    value_embedding=True,
    observation_lookup=False,
    timestep_summary=True,
    continuous_output_sigma=0.1,
    loss_per_sequence=True,
    summary_only=True,
)
PRESETS: dict[str, GatoConfig] = {
    "debug": GatoConfig(name="debug", n_layer=2, n_head=2, d_model=32, d_ff=64, head_dim=16, patch_channels=32),
    # the CPU presets add the value embedding (CartPole alone, 3 minutes: 12.1 normalized without, 99.6 with)
    # and embed continuous observations by it alone (LunarLander -34.8 -> -1.1, DM Control cartpole-balance
    # 14.2 -> 41.2) and give each separator a summary of its timestep's observation (LunarLander 4.6 -> 52.0,
    # BabyAI GoToRedBall 51.2 -> 76.4) and read a continuous action's bins as a Gaussian around a learned
    # centre (Meta-World reach 12.7 -> 46.4) and let observation tokens leave the sequence once summarized (the
    # demo's mixture, the same steps: IQM 55.2 against 44.4 and 42.7, BabyAI GoToLocal 42.8 against 10.1 and
    # 21.2; docs/design.md); debug stays the paper's reading for its golden losses
    "tiny": GatoConfig(name="tiny", n_layer=4, n_head=4, d_model=128, d_ff=512, head_dim=32, patch_channels=32, **_CPU),
    "small": GatoConfig(
        name="small", n_layer=6, n_head=5, d_model=320, d_ff=1280, head_dim=64, patch_channels=64, **_CPU
    ),
    # Table C.1
    "gato-79m": GatoConfig(
        name="gato-79m", n_layer=8, n_head=24, d_model=768, d_ff=3072, head_dim=32, patch_channels=128
    ),
    "gato-364m": GatoConfig(
        name="gato-364m", n_layer=12, n_head=12, d_model=1536, d_ff=6144, head_dim=128, patch_channels=128
    ),
    "gato-1.18b": GatoConfig(
        name="gato-1.18b", n_layer=24, n_head=16, d_model=2048, d_ff=8192, head_dim=128, patch_channels=128
    ),
}

PAPER_PRESETS = ("gato-79m", "gato-364m", "gato-1.18b")


def get_preset(name: str, **overrides) -> GatoConfig:
    """The named preset, optionally with fields replaced. Unknown names raise ``ValueError`` listing the valid ones."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]

"""The training loop: pretraining (appendix D) and fine-tuning (appendix E), one process or ``torchrun``.

Data comes from any object with the ``MixtureSampler`` interface (``next_batch()``, ``state_dict()``,
``load_state_dict(d)``, ``domains``, ``text_tokenizer``); batch i must be a pure function of the sampler
state, so restoring the state and the RNGs makes a resumed run repeat the uninterrupted one exactly.

Loss normalization: each step minimizes eq. 2 of §2.3 divided by the number of target tokens in the
*global* batch, so 1 process and N processes with the same global batch compute the same update.
"""

from __future__ import annotations

import math
import time
import warnings
from contextlib import nullcontext
from dataclasses import replace
from pathlib import Path

import torch

from gato.model.configuration_gato import PAPER_PRESETS, GatoConfig, get_preset
from gato.model.modeling_gato import GatoModel
from gato.tokenizers.constants import DISCRETE_VOCAB, TEXT_VOCAB
from gato.train import checkpoint as ckpt_io
from gato.train.compiling import compile_blocks
from gato.train.config import TrainConfig
from gato.train.distributed import DistInfo, all_reduce_sum, cleanup, init_distributed, unwrap, wrap_model
from gato.train.metrics import LossStats, MetricsWriter, default_peak_flops
from gato.train.optim import build_optimizer, lr_at, lr_at_fraction, set_lr, warmup_lr
from gato.utils.precision import precision_line, resolve_precision

TIME_WARMUP_FRACTION = 0.05  # the time schedule's warm-up ends after warmup_steps or 5% of the budget


def build_sampler(cfg: TrainConfig, info: DistInfo, text_tokenizer=None, summary_only: bool = False):
    """The project's ``MixtureSampler`` over ``cfg.data`` for this rank (imported lazily); ``summary_only``: the
    model's ``config.summary_only`` (windows counted in the tokens it keeps)."""
    from gato.data.sampler import MixtureSampler

    if not cfg.data:
        raise ValueError("no training data: pass --data DIR [DIR ...]")
    return MixtureSampler(
        list(cfg.data),
        seq_len=cfg.seq_len,
        batch_size=cfg.batch_size // info.world_size,
        seed=cfg.seed,
        rank=info.rank,
        world_size=info.world_size,
        text_tokenizer=text_tokenizer,
        train=True,
        obs_text_targets=cfg.obs_text_targets,
        pack=cfg.pack,
        early_windows=cfg.early_windows,
        early_steps=cfg.early_steps,
        history_steps=list(cfg.history_steps),
        domain_weights=cfg.domain_weight_map() or None,
        summary_only=summary_only,
    )


def _base_model_config(cfg: TrainConfig, resume_dir: Path | None) -> GatoConfig:
    if resume_dir is not None:
        return GatoConfig.load(resume_dir)
    if cfg.init_from:
        return GatoConfig.load(cfg.init_from)
    if cfg.preset is None:
        raise ValueError("--preset is required (or --init-from DIR / --resume)")
    return get_preset(cfg.preset)


def _model_config(base: GatoConfig, cfg: TrainConfig) -> GatoConfig:
    """``base`` with the resolved config's regularization and parallel-sampling options applied."""
    changes = {}
    if cfg.dropout is not None:
        changes["dropout"] = cfg.dropout
    if cfg.stochastic_depth is not None:
        changes["stochastic_depth"] = cfg.stochastic_depth
    elif cfg.finetune:
        changes["stochastic_depth"] = 0.0  # appendix E: dropout only
    for flag, key in (
        ("zero_action_inputs", "zero_action_inputs"),
        ("zero_continuous_actions", "zero_continuous_actions"),
        ("value_embedding", "value_embedding"),
        ("value_output", "value_output"),
        ("kind_embedding", "kind_embedding"),
        ("observation_lookup", "observation_lookup"),
        ("timestep_summary", "timestep_summary"),
        ("summary_only", "summary_only"),
        ("value_octaves", "value_octaves"),
        ("label_sigma", "continuous_label_sigma"),
        ("output_sigma", "continuous_output_sigma"),
        ("loss_per_sequence", "loss_per_sequence"),
    ):
        if getattr(cfg, flag) is not None:  # None keeps the preset's (or the checkpoint's) value
            changes[key] = getattr(cfg, flag)
    if cfg.no_rope:
        changes["rope"] = False
    return base.replace(**changes) if changes else base


def _text_vocab_size(cfg: TrainConfig, base: GatoConfig, tokenizer) -> int:
    """``config.text_vocab_size`` of a new run: 0 (all text ids) unless ``--live-vocab``, else the tokenizer's
    size (at least the 1,024 ids discrete values share), and never narrower than an ``--init-from`` checkpoint's
    (whose embedding table holds every row, so widening it is free)."""
    if not cfg.live_vocab or (cfg.init_from and base.text_vocab_size == 0):
        return 0
    need = max(DISCRETE_VOCAB, tokenizer.vocab_size if tokenizer is not None else 0, base.text_vocab_size)
    return 0 if need >= TEXT_VOCAB else need


def _load_tokenizer(cfg: TrainConfig, resume_dir: Path | None):
    from gato.tokenizers.text import MODEL_FILE, TextTokenizer

    if cfg.tokenizer:
        return TextTokenizer.load(cfg.tokenizer)
    for d in (resume_dir, cfg.init_from):
        if d is not None and (Path(d) / MODEL_FILE).is_file():
            return TextTokenizer.load(d)
    return None


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def train(cfg: TrainConfig, sampler=None) -> list[dict]:
    """Train until ``cfg.steps``; returns ``[{'step', 'loss'}, ...]`` for the steps run in this call (global
    loss per step). ``sampler``: an object with the MixtureSampler interface for this rank (default: built
    from ``cfg.data``)."""
    cfg.validate()  # before anything is set up (torch threads among it)
    info = init_distributed(cfg.device)
    precision, why = resolve_precision(cfg.precision, info.device)
    if info.is_main:
        print(f"gato train: {precision_line(precision, why)}", flush=True)
    cfg = replace(cfg, precision=precision)  # trainer_state.json records the resolved value, never "auto"
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    try:
        return _train(cfg, sampler, info)
    finally:
        cleanup(info)


def _train(cfg: TrainConfig, sampler, info: DistInfo) -> list[dict]:
    run_dir = Path(cfg.out)
    resume_dir = ckpt_io.latest_checkpoint(run_dir) if cfg.resume else None
    if not cfg.resume and ckpt_io.latest_checkpoint(run_dir) is not None:
        raise ValueError(f"{run_dir} already holds checkpoints: pass --resume or choose another --out")
    base = _base_model_config(cfg, resume_dir)
    cfg = replace(cfg, preset=cfg.preset or base.name).resolved()
    mc = _model_config(base, cfg)
    if cfg.batch_size % info.world_size:
        raise ValueError(f"batch size {cfg.batch_size} is not divisible by world size {info.world_size}")
    per_rank = cfg.batch_size // info.world_size

    if sampler is None:  # before the model: the text tokenizer (the sampler's, when it trains one) sizes the output
        sampler = build_sampler(cfg, info, _load_tokenizer(cfg, resume_dir), summary_only=mc.summary_only)
    tokenizer = getattr(sampler, "text_tokenizer", None)
    if resume_dir is None:
        mc = mc.replace(text_vocab_size=_text_vocab_size(cfg, base, tokenizer))
    torch.manual_seed(cfg.seed)  # identical initial weights on every rank
    if cfg.init_from and resume_dir is None:
        keys = (
            "dropout",
            "stochastic_depth",
            "zero_action_inputs",
            "zero_continuous_actions",
            "continuous_label_sigma",
            "text_vocab_size",
            "loss_per_sequence",
        )  # fields this run may set on the checkpoint's config
        model = GatoModel.from_pretrained(cfg.init_from, **{k: getattr(mc, k) for k in keys})
    else:
        model = GatoModel(mc)
    model.to(info.device)
    autocast = (
        torch.autocast(device_type=info.device.type, dtype=torch.bfloat16) if cfg.precision == "bf16" else nullcontext()
    )
    if cfg.compile:  # in place: parameter names, checkpoints and the optimizer see the eager modules
        took = compile_blocks(model, per_rank, cfg.seq_len, autocast, masked=bool(cfg.history_steps))
        if took is not None and info.is_main:
            print(f"gato train: compiled the {mc.n_layer} blocks in {took:.1f} s (--no-compile: eager)", flush=True)
    torch.manual_seed(cfg.seed + 1 + info.rank)  # dropout / stochastic depth draws differ per rank
    domains = list(getattr(sampler, "domains", []) or [])

    wrapped = wrap_model(model, info, fsdp=mc.name in PAPER_PRESETS)
    betas = (cfg.beta1, cfg.beta2)
    opt = build_optimizer(
        wrapped, finetune=cfg.finetune, lr=cfg.lr, weight_decay=cfg.weight_decay, betas=betas, eps=cfg.eps
    )
    start, prior_s, warm_end_s = 0, 0.0, None
    if resume_dir is not None:
        state, rank_state = ckpt_io.load_checkpoint(resume_dir, wrapped, opt, info)
        start = int(state["step"])
        prior_s, warm_end_s = float(state.get("train_seconds", 0.0)), state.get("warmup_end_seconds")
        if rank_state is None:
            warnings.warn(
                f"{resume_dir} was written by world size {state.get('world_size')}, now {info.world_size}: "
                "RNG and sampler states are re-seeded, the run will not repeat the original exactly",
                stacklevel=2,
            )
            torch.manual_seed(cfg.seed + 1 + info.rank + 7919 * start)
        else:
            ckpt_io.set_rng_state(rank_state["rng"])
            sampler.load_state_dict(rank_state["sampler"])

    writer = MetricsWriter(run_dir, info, resume_step=start if resume_dir is not None else None)
    stats = LossStats(domains)
    peak = cfg.peak_flops or default_peak_flops(info.device, cfg.precision)
    schedule = dict(
        max_lr=cfg.lr,
        warmup_steps=cfg.warmup_steps,
        decay_steps=cfg.decay_steps,
        min_lr_ratio=cfg.min_lr_ratio,
        constant=cfg.finetune,
    )
    budget_s = cfg.max_minutes * 60.0 if cfg.schedule == "time" else None
    if info.is_main:
        print(
            f"gato train: {mc.name} {model.num_parameters():,} params ({model.num_parameters(True):,} trunk) | "
            f"effective batch {per_rank} x {info.world_size} ranks = {per_rank * info.world_size} sequences x "
            f"{cfg.seq_len} tokens | {'fine-tuning (Adam)' if cfg.finetune else 'pretraining (AdamW)'} "
            f"lr {cfg.lr:g} | {info.device} {cfg.precision} | steps {start} -> {cfg.steps}"
            + (f" | time schedule: cosine to the floor at {cfg.max_minutes:g} min of training" if budget_s else ""),
            flush=True,
        )
    from tqdm.auto import tqdm

    show = info.is_main and cfg.progress
    if budget_s is not None:  # on the clock the step count is open-ended: the bar counts training seconds
        fmt = "{l_bar}{bar}| {n:.0f}/{total:.0f} s of training{postfix}"
        bar = tqdm(total=budget_s, initial=min(prior_s, budget_s), disable=not show, dynamic_ncols=True, bar_format=fmt)
    else:
        bar = tqdm(total=cfg.steps, initial=start, disable=not show, dynamic_ncols=True)
    history: list[dict] = []
    t_last, tokens_since, flops_since = time.perf_counter(), 0, 0.0
    t0 = time.perf_counter()
    if budget_s is not None:  # the run's budget: a resumed run continues the clock of the earlier invocations
        deadline = t0 + max(budget_s - prior_s, 0.0)
    else:
        deadline = t0 + cfg.max_minutes * 60.0 if cfg.max_minutes > 0 else None
    limit = f"--max-minutes {cfg.max_minutes:g}"
    if cfg.stop_after_minutes > 0 and (deadline is None or t0 + cfg.stop_after_minutes * 60.0 < deadline):
        deadline, limit = t0 + cfg.stop_after_minutes * 60.0, f"--stop-after-minutes {cfg.stop_after_minutes:g}"
    try:
        for step in range(start, cfg.steps):
            if budget_s is None:
                lr = lr_at(step, **schedule)
            else:  # warm-up ends at warmup_steps or 5% of the budget, whichever comes first; then a timed cosine
                now_s = prior_s + time.perf_counter() - t0
                ramp = (
                    1.0
                    if warm_end_s is not None
                    else max(step / max(cfg.warmup_steps, 1e-9), now_s / (TIME_WARMUP_FRACTION * budget_s))
                )
                if ramp < 1.0:
                    lr = warmup_lr(ramp, cfg.lr)
                else:
                    warm_end_s = now_s if warm_end_s is None else warm_end_s
                    lr = lr_at_fraction((now_s - warm_end_s) / max(budget_s - warm_end_s, 1e-9), **schedule)
            set_lr(opt, lr)
            batch = _to_device(sampler.next_batch(), info.device)
            b, t = batch["tokens"].shape
            if b != per_rank:
                raise ValueError(f"sampler returned batch size {b}, expected {per_rank} per rank")
            wrapped.train()
            with autocast:
                out = wrapped(batch)
            # one collective for the targets (the FLOPs) and the objective's denominator over every rank: the
            # targets, or the sequences with a target (loss_per_sequence)
            counts = torch.tensor([out.num_targets, out.loss_weight], dtype=torch.float64, device=info.device)
            n_global, w_global = all_reduce_sum(counts, info).tolist()
            denom = max(w_global, 1.0)
            loss = out.weighted_loss_sum * (info.world_size / denom)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = None
            if cfg.grad_clip > 0:
                grad_norm = torch.nn.utils.clip_grad_norm_(wrapped.parameters(), cfg.grad_clip)
                grad_norm = float(grad_norm.full_tensor() if hasattr(grad_norm, "full_tensor") else grad_norm)
            opt.step()

            loss_global = float(all_reduce_sum(out.weighted_loss_sum.detach().double(), info)) / denom
            if not math.isfinite(loss_global):
                raise FloatingPointError(f"non-finite loss {loss_global} at step {step + 1}; last checkpoint kept")
            stats.update(out, batch)
            history.append({"step": step + 1, "loss": loss_global})
            t = out.trunk_tokens or t  # the tokens the transformer saw a row (fewer with config.summary_only)
            tokens_since += b * t * info.world_size
            flops_since += unwrap(wrapped).flops_per_step(b * t * info.world_size, t, int(n_global))
            if budget_s is None:
                bar.update(1)
            else:
                bar.update(min(prior_s + time.perf_counter() - t0, budget_s) - bar.n)

            done = step + 1
            out_of_time = False
            if deadline is not None:  # every rank must agree, so the decision is reduced
                late = torch.tensor(float(time.perf_counter() > deadline), dtype=torch.float64, device=info.device)
                out_of_time = float(all_reduce_sum(late, info)) > 0
            if done % cfg.log_every == 0 or done == cfg.steps or out_of_time:
                now = time.perf_counter()
                elapsed, t_last = now - t_last, now
                record = {"step": done, **stats.reduce(info), "lr": lr}
                record["loss"] = record.get("loss", loss_global)
                if grad_norm is not None:
                    record["grad_norm"] = grad_norm
                record["tokens_per_s"] = tokens_since / elapsed
                if peak:
                    record["mfu"] = flops_since / elapsed / (peak * info.world_size)
                tokens_since, flops_since = 0, 0.0
                writer.write(record)
                bar.set_postfix(
                    step=done,
                    loss=f"{record['loss']:.4f}",
                    tok_s=f"{record['tokens_per_s']:.0f}",
                    **({"mfu": f"{record['mfu']:.1%}"} if "mfu" in record else {}),
                )
            if done % cfg.save_every == 0 or done == cfg.steps or out_of_time:
                ckpt_io.save_checkpoint(
                    run_dir,
                    done,
                    wrapped,
                    opt,
                    info,
                    config=mc,
                    trainer_state={
                        "train_config": cfg.to_dict(),
                        "domains": domains,
                        "lr": lr,
                        "schedule": schedule,
                        "train_seconds": prior_s + time.perf_counter() - t0,
                        "warmup_end_seconds": warm_end_s,
                    },
                    sampler_state=sampler.state_dict(),
                    tokenizer=tokenizer,
                    keep_last=cfg.keep_last,
                )
                t_last = time.perf_counter()  # checkpoint time is not training throughput
            if out_of_time:
                if info.is_main:
                    print(f"gato train: {limit} reached at step {done}", flush=True)
                break
    finally:
        bar.close()
        writer.close()
    return history

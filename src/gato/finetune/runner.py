"""Few-shot fine-tuning on a held-out task (paper §5.2, appendix E), one run per (task, subset size, seed).

1. Check the protocol: the checkpoint must not have been trained on the task (:mod:`gato.finetune.protocol`).
2. Draw cascade series ``seed`` of the task's episodes and write level ``N`` as a dataset dir
   (:mod:`gato.finetune.subsets`, ``OUT/data/<task>``).
3. Train with the trainer's fine-tuning mode (``TrainConfig(finetune=True, init_from=...)``: Adam, constant
   lr 1e-5, dropout 0.1, no stochastic depth, appendix E) in segments of ``eval_every`` steps. Each segment
   resumes the previous one's checkpoint exactly (model, optimizer, RNG and sampler state), so the segmented
   run is the uninterrupted run, evaluated every ``eval_every`` steps.
4. Each evaluation is the average of ``eval_episodes`` rollouts (appendix E: 10) prompted with a demonstration
   from the few-shot subset; the score is the expert-normalized return (§4.1) when the card gives random and
   expert returns, else the raw mean return. Final score: maximum of the 5-evaluation moving average
   (:mod:`gato.finetune.smoothing`).

``from_scratch`` trains the same architecture from a random initialization (seeded by ``seed``), same data,
steps, optimizer and regularization, at a higher constant learning rate: the preset's pretraining peak rate
(:data:`gato.train.config.PRESET_DEFAULTS`, table D.1 for the paper presets; 1e-4 for unknown configs). The
paper gives no scratch rate (appendix E's 1e-5 barely moves a random init in a few thousand steps).

Batch size: the paper's 64 sequences on a GPU; on CPU the preset's pretraining batch (``debug`` 4,
``tiny``/``small`` 8). Sequence length: the checkpoint's training length (the paper's 1024).
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from gato.utils.config_cli import option
from gato.utils.precision import PRECISIONS, precision_line, resolve_precision
from gato.utils.seeds import EVAL_SEED_BASE

RESULTS_FILE = "finetune_results.json"
GPU_BATCH = 64  # appendix E
SCRATCH_FALLBACK_LR = 1e-4


@dataclass
class FinetuneConfig:
    checkpoint: str = option(help="pretrained checkpoint dir (model.safetensors) or a training run dir")
    task: str = option(help="task id to fine-tune on (held out from the checkpoint's pretraining)")
    data: str = option(help="dataset dir holding the task's episodes (the task dir or its parent)")
    episodes: int = option(help="few-shot subset size N: a level of the cascade 1000, 100, 10, 5, 3, 1")
    out: str = option(help="output dir: finetune_results.json, data/ (the subset), train/ (checkpoints)")
    steps: int = option(10_000, "gradient steps (appendix E: 10,000)")
    eval_every: int = option(100, "evaluate every K steps (appendix E: 100)")
    eval_episodes: int = option(10, "rollouts averaged per evaluation (appendix E: 10)")
    eval_batch: int | None = option(None, "environments stepped at once (default: min(16, eval episodes))")
    eval_seed: int = option(
        EVAL_SEED_BASE,
        f"evaluation k uses episode seeds EVAL_SEED + k * E + i (default: {EVAL_SEED_BASE}, apart from the "
        "collection seeds)",
    )
    from_scratch: bool = option(False, "same architecture from random init (higher constant lr)")
    seed: int = option(0, "cascade series (appendix E uses 3: 0, 1, 2) and training seed")
    batch_size: int | None = option(None, "sequences per step (default: 64 on GPU, the preset's on CPU)")
    seq_len: int | None = option(None, "tokens per sequence (default: the checkpoint's training length)")
    lr: float | None = option(None, "constant Adam lr (default: 1e-5; scratch: the preset's pretraining lr)")
    max_context: int | None = option(None, "evaluation context in tokens (default: --seq-len)")
    preselect: int = option(2000, "best episodes by return kept before the cascade (appendix E)")
    window: int = option(5, "moving-average window over evaluations (appendix E: 5)")
    tokenizer: str | None = option(None, "SentencePiece model for text observations (default: the checkpoint's)")
    device: str = option(
        "auto", "torch device: auto (CUDA when available), cpu or cuda", choices=("auto", "cpu", "cuda")
    )
    precision: str = option(
        "auto",
        "auto (default): bf16 where the device runs it natively (CUDA, a CPU with AMX or AVX512-BF16), else fp32",
        choices=PRECISIONS,
    )
    allow_seen_task: bool = option(False, "skip the check that the checkpoint never trained on --task")
    num_threads: int = option(0, "torch CPU threads (0: PyTorch's default)")

    def validate(self) -> None:
        from gato.utils.checks import flag_of, require

        positive = ("episodes", "steps", "eval_every", "eval_episodes", "preselect", "window")
        require(
            [
                *((*flag_of(self, k), getattr(self, k) >= 1, ">= 1") for k in positive),
                *(
                    (*flag_of(self, k), getattr(self, k) is None or getattr(self, k) >= 1, ">= 1")
                    for k in ("eval_batch", "batch_size", "seq_len", "max_context")
                ),
                (*flag_of(self, "lr"), self.lr is None or self.lr > 0, "> 0"),
                (*flag_of(self, "num_threads"), self.num_threads >= 0, ">= 0 (0: PyTorch's default)"),
                (*flag_of(self, "precision"), self.precision in PRECISIONS, "'auto', 'bf16' or 'fp32'"),
            ]
        )


def scratch_lr(preset: str) -> float:
    """Constant learning rate of a from-scratch run: the preset's pretraining peak rate."""
    from gato.train.config import PRESET_DEFAULTS

    return float(PRESET_DEFAULTS[preset]["lr"]) if preset in PRESET_DEFAULTS else SCRATCH_FALLBACK_LR


def default_batch_size(preset: str, device: str) -> int:
    import torch

    from gato.train.config import PRESET_DEFAULTS

    if device == "cuda" or (device == "auto" and torch.cuda.is_available()):
        return GPU_BATCH
    return int(PRESET_DEFAULTS.get(preset, PRESET_DEFAULTS["tiny"])["batch_size"])


def source_task_dir(data, task_id: str) -> Path:
    """The task dir of ``task_id``: ``data`` itself (its card names the task) or ``data/<task dir name>``."""
    from gato.data.store import CARD, read_card, task_dir_name

    d = Path(data)
    if (d / CARD).is_file():
        if read_card(d).get("task") != task_id:
            raise ValueError(f"--data {d} holds task {read_card(d).get('task')!r}, not {task_id!r}")
        return d
    cand = d / task_dir_name(task_id)
    if not (cand / CARD).is_file():
        raise ValueError(f"--data {d}: no task dir {cand.name!r} with a card.json for {task_id!r}")
    return cand


def _write(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1) + "\n")
    tmp.replace(path)


def run_finetune(cfg: FinetuneConfig, log=print) -> dict:
    """Run one few-shot fine-tuning experiment (module docstring); writes and returns ``OUT/finetune_results.json``."""
    import numpy as np
    import torch

    from gato.data.sampler import MixtureSampler
    from gato.finetune import protocol, subsets
    from gato.finetune.evaluation import TaskEvaluator
    from gato.finetune.smoothing import moving_average, smoothed_steps
    from gato.inference.checkpoint import load_pretrained
    from gato.model import GatoModel
    from gato.tokenizers.text import MODEL_FILE
    from gato.train import TrainConfig, latest_checkpoint, train
    from gato.train.config import FINETUNE_LR, PRESET_DEFAULTS

    cfg.validate()
    precision, why = resolve_precision(cfg.precision, cfg.device)
    log(f"gato finetune: {precision_line(precision, why)}")
    cfg = replace(cfg, precision=precision)  # finetune_results.json and the trainer record the resolved value
    t0 = time.perf_counter()
    out = Path(cfg.out)
    if (out / RESULTS_FILE).exists() or (out / "train").exists():
        raise ValueError(f"--out {out} already holds a fine-tuning run; choose another directory")
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    # loaded before anything is written, so a wrong path or a bad file leaves no empty --out; training loads
    # the weights again from init_from, so only what describes them is kept here
    pre = load_pretrained(cfg.checkpoint, tokenizer=cfg.tokenizer)
    ckpt, config, tokenizer, trained_len = pre.path, pre.config, pre.tokenizer, pre.seq_len
    del pre
    tok_path = Path(cfg.tokenizer) if cfg.tokenizer else (ckpt if tokenizer is not None else None)
    out.mkdir(parents=True, exist_ok=True)
    verified = False
    if not cfg.allow_seen_task:
        verified = protocol.assert_checkpoint_heldout(ckpt, cfg.task)
        if not verified:
            log(f"warning: {ckpt} records no training tasks; cannot verify that {cfg.task} was held out")

    # few-shot subset (appendix E)
    src = source_task_dir(cfg.data, cfg.task)
    idx, rets = subsets.episode_returns(src)
    chosen = subsets.subset_indices(idx, rets, cfg.episodes, seed=cfg.seed, preselect_k=cfg.preselect)
    subset_dir = subsets.write_subset(
        src,
        out / "data",
        chosen,
        extra={"cascade_seed": cfg.seed, "cascade": list(subsets.CASCADE), "preselect": cfg.preselect},
    )
    ret_of = dict(zip(idx.tolist(), rets.tolist()))
    log(f"few-shot subset: {len(chosen)} episodes of {cfg.task} (cascade seed {cfg.seed}) -> {subset_dir}")

    init = ckpt
    if cfg.from_scratch:
        init = out / "scratch-init"
        torch.manual_seed(cfg.seed)
        GatoModel(config).save_pretrained(init)
        if tokenizer is not None:
            tokenizer.save(init)
    preset = config.name if config.name in PRESET_DEFAULTS else "tiny"  # every preset-dependent field is set below
    lr = cfg.lr if cfg.lr is not None else (scratch_lr(config.name) if cfg.from_scratch else FINETUNE_LR)
    batch = cfg.batch_size or default_batch_size(config.name, cfg.device)
    seq_len = cfg.seq_len or trained_len
    sampler = MixtureSampler(
        [str(subset_dir)],
        seq_len=seq_len,
        batch_size=batch,
        seed=cfg.seed,
        text_tokenizer=tokenizer,
        train=True,
        summary_only=config.summary_only,
    )
    if tokenizer is None and sampler.text_tokenizer is not None:
        raise ValueError(f"{cfg.task} has text observations but {ckpt} has no {MODEL_FILE}: pass --tokenizer")
    tcfg = TrainConfig(
        out=str(out / "train"),
        preset=preset,
        data=(str(subset_dir),),
        steps=1,
        resume=True,
        seed=cfg.seed,
        batch_size=batch,
        seq_len=seq_len,
        lr=lr,
        init_from=str(init),
        finetune=True,
        save_every=cfg.eval_every,
        keep_last=1,
        log_every=min(cfg.eval_every, 10),
        precision=cfg.precision,
        device=cfg.device,
        progress=False,
        tokenizer=str(tok_path) if tok_path else None,
    )
    device = "cuda" if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()) else "cpu"
    eval_batch = cfg.eval_batch or min(16, cfg.eval_episodes)
    results = {
        "task": cfg.task,
        "episodes": cfg.episodes,
        "seed": cfg.seed,
        "init": "scratch" if cfg.from_scratch else "pretrained",
        "checkpoint": str(ckpt),
        "model": config.name,
        "config": asdict(cfg),
        "score_key": None,
        "final_score": None,
        "window": cfg.window,
        "train": {
            "lr": lr,
            "batch_size": batch,
            "seq_len": seq_len,
            "steps": cfg.steps,
            "eval_every": cfg.eval_every,
            "optimizer": "Adam (constant lr)",
            "dropout": 0.1,
            "device": device,
            "precision": cfg.precision,
        },
        "protocol": {"heldout_verified": verified, "allow_seen_task": cfg.allow_seen_task},
        "subset": {
            "dir": str(subset_dir),
            "episode_indices": chosen.tolist(),
            "returns": [ret_of[i] for i in chosen.tolist()],
        },
        "evals": [],
        "smoothed": [],
    }
    steps = sorted({min(k * cfg.eval_every, cfg.steps) for k in range(1, math.ceil(cfg.steps / cfg.eval_every) + 1)})
    max_context = cfg.max_context or seq_len
    evaluator = TaskEvaluator(
        {cfg.task: subset_dir},
        episodes=cfg.eval_episodes,
        batch=eval_batch,
        seed=cfg.eval_seed,
        max_context=max_context,
        text_tokenizer=tokenizer,
        log=log,
    )
    with evaluator:
        results["eval"] = {
            "episodes_per_eval": cfg.eval_episodes,
            "batch": eval_batch,
            "max_context": max_context,
            "seed_base": cfg.eval_seed,
            "references": evaluator.refs[cfg.task],
            "prompt": evaluator.meta[cfg.task]["prompt"],
        }
        for step in steps:
            history = train(replace(tcfg, steps=step), sampler=sampler)
            model = GatoModel.from_pretrained(latest_checkpoint(out / "train"), map_location=device)
            ev = evaluator.evaluate(model)
            t = ev["tasks"][cfg.task]
            if results["score_key"] is None:
                results["score_key"] = "normalized_score" if t["normalized_score"] is not None else "mean_return"
            score = t[results["score_key"]]
            loss = float(np.mean([h["loss"] for h in history])) if history else None
            results["evals"].append(
                {
                    "step": step,
                    "score": score,
                    "mean_return": t["mean_return"],
                    "normalized_score": t["normalized_score"],
                    "success_rate": t["success_rate"],
                    "episodes": t["episodes"],
                    "failures": len(t["failures"]),
                    "seed": ev["seed"],
                    "train_loss": loss,
                }
            )
            log(
                f"step {step}/{cfg.steps}: train loss {results['evals'][-1]['train_loss']:.4f}, "
                f"{results['score_key']} {'n/a' if score is None else f'{score:.3f}'}"
            )
            _write(out / RESULTS_FILE, results)
    scores = [e["score"] for e in results["evals"] if e["score"] is not None]
    if scores:
        ok_steps = [e["step"] for e in results["evals"] if e["score"] is not None]
        sm = moving_average(scores, cfg.window)
        results["smoothed"] = [
            {"step": int(s), "score": float(v)} for s, v in zip(smoothed_steps(ok_steps, cfg.window), sm)
        ]
        results["final_score"] = float(sm.max())
    shutil.rmtree(out / "scratch-init", ignore_errors=True)
    results["wall_s"] = round(time.perf_counter() - t0, 2)
    _write(out / RESULTS_FILE, results)
    return results

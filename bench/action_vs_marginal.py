"""Has a checkpoint learned to condition its actions on observations, or only the actions' marginal?

For each task directory, draws windows from its episodes the way training does (``MixtureSampler``, no
prompts, interval-mean patch positions), runs the checkpoint and scores only the *action* targets:

- ``action_loss``: mean cross-entropy (nats) of the logged action tokens;
- ``marginal_entropy``: entropy of those same action tokens' empirical distribution, i.e. the loss of a model
  that knows only how often each action token occurs in the task (per task, so it is a lower bound for a
  model that ignores observations and context);
- ``accuracy``: greedy (argmax over the whole vocabulary) next-token accuracy on action targets,
  ``majority_accuracy``: what always predicting the task's most frequent action token gets, and
  ``repeat_last_accuracy``: what repeating the previous timestep's (logged, teacher-forced) action gets. A
  model can score well here by copying the action history, which helps nothing in closed loop, where the
  history holds its own actions (the "copycat" failure of behaviour cloning).

A model that reads its observations has ``action_loss`` well under ``marginal_entropy``; one whose greedy
policy is one constant action has ``accuracy`` close to ``majority_accuracy``.

    python bench/action_vs_marginal.py [--checkpoint demo/run] [--data demo/data] [--batches 4]

The last line is one JSON object with the per-task figures and their means.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from _checkpoint import load_for_diagnosis
from _machine import machine_info

from gato.data.sampler import MixtureSampler
from gato.data.store import find_task_dirs
from gato.model.modeling_gato import GatoModel


def previous_actions(batch: dict) -> torch.Tensor:
    """(B, T) the token at the same index of the previous timestep's action, -1 where there is none (a
    window's first timestep, or a previous action of another length): the "repeat the last action" guess.
    A timestep's action tokens are contiguous and observation tokens separate them (§2.1)."""
    tokens, is_action = batch["tokens"], batch["is_action"]
    prev = torch.full_like(tokens, -1)
    for b in range(tokens.shape[0]):
        pos = is_action[b].nonzero().squeeze(-1)  # positions of this row's action tokens
        if pos.numel() == 0:
            continue
        cut = ((pos[1:] != pos[:-1] + 1).nonzero().squeeze(-1) + 1).tolist()
        blocks = torch.tensor_split(pos, cut)
        for before, now in zip(blocks, blocks[1:]):
            if before.numel() == now.numel():
                prev[b, now] = tokens[b, before]
    return prev


def task_figures(model: GatoModel, task_dir, tokenizer, *, batches: int, batch_size: int, seq_len: int) -> dict | None:
    """Action loss, marginal entropy and accuracies of ``model`` on windows of one task (see module doc);
    None for a task without action targets (text, captions)."""
    sampler = MixtureSampler(
        [str(task_dir)],
        seq_len=seq_len,
        batch_size=batch_size,
        seed=1234,
        text_tokenizer=tokenizer,
        train=False,
        prompt_prob=0.0,
    )
    losses, hits, targets, copies = [], [], [], []
    for _ in range(batches):
        batch = sampler.next_batch()
        with torch.no_grad():
            out = model(batch)
        b, t = out.target_index.unbind(-1)
        is_action = batch["is_action"][b, t]  # (N,) which targets are action tokens
        if not bool(is_action.any()):
            return None
        tgt = batch["tokens"][b, t][is_action]
        losses.append(out.token_loss[is_action])
        hits.append(out.logits[is_action].argmax(-1) == tgt)
        targets.append(tgt)
        copies.append(previous_actions(batch)[b, t][is_action])
    loss, hit, tgt, prev = torch.cat(losses), torch.cat(hits), torch.cat(targets).numpy(), torch.cat(copies).numpy()
    _, counts = np.unique(tgt, return_counts=True)
    p = counts / counts.sum()
    return {
        "action_targets": int(tgt.size),
        "action_loss": float(loss.mean()),
        "marginal_entropy": float(-(p * np.log(p)).sum()),
        "accuracy": float(hit.float().mean()),
        "majority_accuracy": float(p.max()),
        # over the targets that have a previous action of the same length in their window
        "repeat_last_accuracy": float((prev == tgt)[prev >= 0].mean()) if (prev >= 0).any() else float("nan"),
        "distinct_action_tokens": int(counts.size),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default="demo/run", help="a checkpoint or run directory (default: make demo's)")
    ap.add_argument("--data", nargs="+", default=["demo/data"], help="task directories, or folders holding them")
    ap.add_argument("--batches", type=int, default=4, help="batches per task")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--seq-len", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    ckpt, model, tokenizer = load_for_diagnosis(args.checkpoint, args.data, args.threads)
    t0 = time.perf_counter()
    tasks = {}
    for d in find_task_dirs(args.data):
        fig = task_figures(model, d, tokenizer, batches=args.batches, batch_size=args.batch_size, seq_len=args.seq_len)
        if fig is None:
            print(f"{d.name:50s} skipped: no action targets", flush=True)
            continue
        tasks[d.name] = fig
        print(
            f"{d.name:50s} action loss {fig['action_loss']:.3f}  marginal {fig['marginal_entropy']:.3f}  "
            f"accuracy {fig['accuracy']:.2f}  majority {fig['majority_accuracy']:.2f}  "
            f"repeat-last {fig['repeat_last_accuracy']:.2f}  "
            f"({fig['action_targets']} targets)",
            flush=True,
        )
    keys = ("action_loss", "marginal_entropy", "accuracy", "majority_accuracy", "repeat_last_accuracy")
    mean = {k: float(np.nanmean([f[k] for f in tasks.values()])) for k in keys}
    print("mean " + "  ".join(f"{k} {v:.3f}" for k, v in mean.items()))
    result = {"checkpoint": str(ckpt), "tasks": tasks, "mean": mean, "seconds": time.perf_counter() - t0}
    result["machine"] = machine_info()
    print(json.dumps(result))


if __name__ == "__main__":
    main()

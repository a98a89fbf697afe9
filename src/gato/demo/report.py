"""``demo/report.md``: per-task and per-domain normalized scores, figure 5, training curve, samples."""

from __future__ import annotations

import json
import platform
from pathlib import Path

from gato.evaluate.report import domain_table_markdown, task_table_markdown
from gato.utils.precision import read_cpu_info
from gato.viz.training import plot_training


def cpu_model() -> str:
    return read_cpu_info()[0] or platform.processor() or "unknown"


def write_report(out: Path, cfg, *, train_minutes: float, metrics: list[dict], samples: dict) -> Path:
    info = json.loads((out / "eval" / "eval_info.json").read_text())
    curve = plot_training(metrics, out / "training_loss.png") if metrics else None
    lines = [
        "# Gato demo report",
        "",
        f"Machine: {platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}. "
        f"CPU: {cpu_model()}. Preset `{cfg.preset}`: {metrics[-1]['step'] if metrics else 0} steps in "
        f"{train_minutes:.1f} min of training (time-based cosine: the steps are what this machine ran in the "
        f"budget); seed {cfg.seed}. Evaluation precision: {info['config'].get('precision')} "
        f"({info['config'].get('precision_reason', 'reason not recorded')}). Context: "
        f"{_context_line(info['config'])}.",
        "",
        "Normalized score = 100 × (mean return − random return) / (expert return − random return) (§4.1); "
        "random and expert returns come from each task's dataset card, measured at collection.",
        "",
        "## Per task",
        "",
        task_table_markdown(info),
    ]
    cut = info["config"].get("episodes_not_run") or {}
    if cut:
        lines += [
            "",
            f"**The evaluation reached its deadline** (`gato eval --max-minutes {info['config'].get('max_minutes')}`, "
            f"the budget left after training): {sum(cut.values())} episodes were not run or were cut "
            f"({', '.join(f'{k} {v}' for k, v in sorted(cut.items()))}), so those tasks are scored on fewer "
            "episodes.",
        ]
    lines += ["", "## Per domain (beside the published scores)", "", domain_table_markdown(info)]
    fig5 = out / "eval" / "figure5.png"
    if fig5.exists():
        lines += ["", "## Tasks above each expert-score threshold (figure 5)", "", "![figure 5](eval/figure5.png)"]
    if curve:
        lines += ["", "## Training", "", "![training loss](training_loss.png)"]
        last = metrics[-1]
        lines += [
            "",
            f"Final logged loss {last['loss']:.3f} at step {last['step']}; {last.get('tokens_per_s', 0):.0f} tokens/s.",
        ]
    lines += ["", "## Vision and language samples", ""]
    for section, items in samples.items():
        lines += [f"### {section}", ""]
        lines += [f"- {item}" for item in items]
        lines.append("")
    lines += ["", "## Stage timings (s)", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in cfg.timings.items()]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _context_line(config: dict) -> str:
    """What the evaluated policy saw, from ``eval_info.json``'s config (``gato eval --prompt-tokens``,
    ``--history-steps``)."""
    prompt = config.get("prompt_tokens")
    part = "no prompt" if prompt == 0 else f"a prompt of up to {prompt} tokens" if prompt else "the default prompt"
    rules = config.get("history_steps")
    if not rules:
        return f"{part}, then as much of the episode as the window holds"
    return f"{part}; past timesteps kept (gato eval --history-steps): {' '.join(rules)}, others all that fit"

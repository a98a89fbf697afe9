"""``demo/report.md``: per-task and per-domain normalized scores, figure 5, training curve, samples."""

from __future__ import annotations

import json
import platform
from pathlib import Path

from gato.evaluate.report import domain_table_markdown


def _fmt(x, spec: str = ".1f") -> str:
    return "–" if x is None else format(x, spec)


def plot_training_curve(metrics: list[dict], path: Path) -> Path | None:
    if not metrics:
        return None
    from gato.utils.plotting import save, subplots

    fig, ax = subplots(figsize=(6, 3.5))
    ax.plot([m["step"] for m in metrics], [m["loss"] for m in metrics], lw=1.5)
    ax.set_xlabel("step")
    ax.set_ylabel("masked next-token loss (nats)")
    ax.set_title("training loss (text + action targets, §2.3 eq. 2)")
    ax.grid(alpha=0.3)
    return save(fig, path)


def write_report(out: Path, cfg, *, steps: int, step_s: float, metrics: list[dict], samples: dict) -> Path:
    info = json.loads((out / "eval" / "eval_info.json").read_text())
    curve = plot_training_curve(metrics, out / "training_loss.png")
    lines = [
        "# Gato demo report",
        "",
        f"Machine: {platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}. "
        f"Preset `{cfg.preset}`: planned {steps} steps from a measured {step_s:.2f} s/step; trained "
        f"{metrics[-1]['step'] if metrics else 0} (the time budget stops training early on a slower machine); "
        f"seed {cfg.seed}.",
        "",
        "Normalized score = 100 × (mean return − random return) / (expert return − random return) (§4.1); "
        "random and expert returns come from each task's dataset card, measured at collection.",
        "",
        "## Per task",
        "",
        "| task | episodes | mean return | random | expert | success | normalized |",
        "|---|---|---|---|---|---|---|",
    ]
    for tid, t in info["tasks"].items():
        sr = t.get("success_rate")
        lines.append(
            f"| {tid} | {t['episodes']} | {_fmt(t['mean_return'], '.2f')} | {_fmt(t['random_return'], '.2f')} | "
            f"{_fmt(t['expert_return'], '.2f')} | {'–' if sr is None else f'{100 * sr:.0f}%'} | "
            f"{_fmt(t['normalized_score'])} |"
        )
    lines += ["", "## Per domain (beside the published scores)", "", domain_table_markdown(info)]
    fig5 = out / "eval" / "figure5.png"
    if fig5.exists():
        lines += ["", "## Tasks above each expert-score threshold (figure 5)", "", "![figure 5](eval/figure5.png)"]
    if curve:
        lines += ["", "## Training", "", "![training loss](training_loss.png)"]
        last = metrics[-1]
        lines += ["", f"Final logged loss {last['loss']:.3f} at step {last['step']}; "
                  f"{last.get('tokens_per_s', 0):.0f} tokens/s."]  # fmt: skip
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

"""Training curves of a run: the masked loss (§2.3 eq. 2) overall and per domain, from ``metrics.jsonl``."""

from __future__ import annotations

import json
from pathlib import Path

DOMAIN_PREFIX = "loss/domain/"


def read_metrics(run_dir: str | Path) -> list[dict]:
    """The logged records of ``RUN/metrics.jsonl`` (one JSON object per line; a resumed run repeats no step:
    the last record of each step wins)."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise ValueError(f"{path} not found: pass a run directory written by `gato train --out`")
    by_step: dict[int, dict] = {}
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}:{i}: not JSON ({e.msg})") from None
            if "step" in rec and "loss" in rec:
                by_step[int(rec["step"])] = rec
    if not by_step:
        raise ValueError(f"{path} holds no record with 'step' and 'loss'")
    return [by_step[s] for s in sorted(by_step)]


def plot_training(metrics: list[dict], path: str | Path, *, title: str = "") -> Path:
    """Overall loss (black) and one line per domain (``loss/domain/<name>``) against the step."""
    from gato.utils.plotting import save, subplots

    fig, ax = subplots(figsize=(7.5, 4.2))
    steps = [m["step"] for m in metrics]
    domains = sorted({k[len(DOMAIN_PREFIX) :] for m in metrics for k in m if k.startswith(DOMAIN_PREFIX)})
    for d in domains:
        pts = [(m["step"], m[DOMAIN_PREFIX + d]) for m in metrics if m.get(DOMAIN_PREFIX + d) is not None]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1.2, label=d)
    ax.plot(steps, [m["loss"] for m in metrics], color="black", lw=2.0, label="all")
    ax.set_xlabel("step")
    ax.set_ylabel("masked next-token loss (nats)")
    ax.set_title(title or "training loss per domain (§2.3 eq. 2)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save(fig, path)

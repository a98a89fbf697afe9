"""``gato tasks``: list the registered tasks (:mod:`gato.data.registry`)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

from gato.utils.config_cli import add_config_arguments, config_from_args, option

NAME = "tasks"
HELP = "list registered tasks: id, domain, expert availability, max steps, notes"


@dataclass
class TasksConfig:
    """Options of ``gato tasks`` (``--tasks-module`` is :class:`gato.commands._options.TaskModules`)."""

    patterns: list[str] = option(
        factory=lambda: ["all"], help="'all' (default), 'DOMAIN/*' or task ids", positional=True, nargs="*"
    )
    json: bool = option(False, "print one JSON list instead of a table")
    tokens: bool = option(
        False,
        "also build each env and report Gato tokens per timestep (text excluded) and how many "
        "whole timesteps fit in a 1024-token context",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.commands._options import TaskModules

    add_config_arguments(parser, TasksConfig)
    TaskModules.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from gato.commands._options import TaskModules
    from gato.data import registry

    cfg = config_from_args(args, TasksConfig)
    TaskModules.load(args)
    rows, failed = [], []
    patterns = list(cfg.patterns)
    if patterns == ["all"]:  # per domain, so one broken domain does not hide the others (it is still reported)
        patterns = [f"{d}/*" for d in sorted(registry.DOMAINS)] + (["*"] if registry.providers() else [])
    ids: dict[str, None] = {}
    for pat in patterns:
        try:
            if pat == "*":  # the extra providers' tasks
                ids.update(dict.fromkeys(registry.provider_tasks()))
            else:
                ids.update(dict.fromkeys(registry.resolve_patterns([pat])))
        except (registry.DomainImportError, ValueError) as e:
            failed.append(f"{pat}: {e}")
    for tid in ids:
        t = registry.get_task(tid)
        rows.append(
            {
                "id": t.id,
                "domain": t.domain,
                "expert": t.make_expert is not None,
                "max_episode_steps": t.max_episode_steps,
                "episode_timeout_s": t.episode_timeout_s,
                "success_key": t.success_key,
                "notes": t.notes,
                "tags": list(t.tags),
            }
        )
        if cfg.tokens:
            from gato.tokenizers.spec import TimestepSpec

            env = t.make_env()
            spec = TimestepSpec(env.observation_space, env.action_space)
            env.close()
            rows[-1]["tokens_per_timestep"] = spec.tokens_per_timestep
            rows[-1]["timesteps_in_1024"] = 1024 // spec.tokens_per_timestep
    if cfg.json:
        print(json.dumps(rows, indent=1))
    else:
        tok_head = f" {'tok/step':>8s} {'in 1024':>7s}" if cfg.tokens else ""
        print(f"{'id':48s} {'domain':10s} {'expert':6s} {'max steps':>9s}{tok_head}  notes")
        for r in rows:
            expert = "yes" if r["expert"] else "no"
            tok = f" {r['tokens_per_timestep']:8d} {r['timesteps_in_1024']:7d}" if cfg.tokens else ""
            print(f"{r['id']:48s} {r['domain']:10s} {expert:6s} {r['max_episode_steps']:9d}{tok}  {r['notes']}")
        print(f"{len(rows)} tasks, {sum(r['expert'] for r in rows)} with an expert", file=sys.stderr)
    for msg in failed:
        print(f"error: {msg}", file=sys.stderr)
    return 1 if failed else 0

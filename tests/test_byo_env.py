"""``docs/byo_env.md`` runs as printed, smaller: its ``mytasks.py`` and its collect -> train -> eval commands
(through :func:`gato.cli.main`, so with ``--tasks-module`` and the spawned collection workers), with a few
episodes, the ``debug`` preset and a few steps."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "byo_env.md"

SMALLER = {
    "collect": {"--episodes": "6", "--random-episodes": "3", "--workers": "1", "--no-progress": None},
    "train": {"--preset": "debug", "--steps": "3", "--batch-size": "2", "--seq-len": "64", "--no-progress": None},
    "eval": {"--episodes": "2", "--batch": "2", "--max-context": "64"},
}


def _smaller(argv: list[str]) -> list[str]:
    """``argv`` with the values of :data:`SMALLER` for its command (flags it lacks are added)."""
    argv = list(argv)
    for flag, value in SMALLER[argv[0]].items():
        if flag in argv:
            i = argv.index(flag)
            argv[i + 1] = value
        else:
            argv += [flag] if value is None else [flag, value]
    return argv


@pytest.fixture
def user_dir(tmp_path, monkeypatch):
    """A working directory holding the page's ``mytasks.py``; the registry, ``sys.path`` and the environment
    are restored afterwards."""
    from gato.data import registry

    text = DOC.read_text()
    code = re.search(r"```python\n# mytasks.py\n(.*?)```", text, re.S)
    assert code, "docs/byo_env.md lost its mytasks.py example"
    (tmp_path / "mytasks.py").write_text(code.group(1))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.setenv(registry.PROVIDERS_ENV, "")  # restored afterwards, unlike a delenv of an unset one
    yield tmp_path
    registry.unregister_task("mine/Corridor-v0")
    registry.clear_cache()
    sys.modules.pop("mytasks", None)


def test_collect_train_eval_on_a_user_env(user_dir, one_torch_thread, capsys):
    from gato.cli import main

    block = re.search(r"```bash\n(.*?)```", DOC.read_text(), re.S).group(1)
    commands = [shlex.split(line)[1:] for line in block.splitlines() if line.startswith("gato ")]
    assert [c[0] for c in commands] == ["collect", "train", "eval"]
    for argv in commands:
        assert "--tasks-module" in argv
        assert main(_smaller(argv)) == 0, argv
    card = json.loads((user_dir / "data" / "mine__Corridor-v0" / "card.json").read_text())
    assert card["task"] == "mine/Corridor-v0" and card["episodes"] == 6 and card["success_rate"] == 1.0
    info = json.loads((user_dir / "eval" / "mine" / "eval_info.json").read_text())
    task = info["tasks"]["mine/Corridor-v0"]
    assert task["episodes"] == 2 and task["failures"] == [] and task["prompt"] is not None
    assert task["returns_source"] == {"random": "card", "expert": "card"}
    assert task["expert_return"] == card["expert_return"]


def test_the_page_env_passes_check_env(user_dir):
    from gymnasium.utils.env_checker import check_env

    from gato.data import registry

    registry.load_task_modules(["mytasks.py"])
    env = registry.get_task("mine/Corridor-v0").make_env()
    check_env(env, skip_render_check=True)

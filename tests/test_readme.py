"""The README's "Bring your own env" example runs as printed: its ``mytasks.py`` module, named with
``--tasks-module``, collects expert episodes in worker processes (which import the module too), and the same
module named in ``GATO_TASK_PROVIDERS`` does the same without the flag."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_lists_the_two_commands_and_stays_short():
    text = README.read_text()
    assert "make demo" in text and "make test" in text
    assert len(text.splitlines()) <= 200


@pytest.fixture
def readme_example(tmp_path, monkeypatch):
    """``(collect argv, task id)`` of the README's example, with its ``mytasks.py`` in the working directory."""
    from gato.data import registry

    text = README.read_text().split("## Bring your own env")[1]
    code = re.search(r"```python\n# mytasks.py\n(.*?)```", text, re.S)
    assert code, "README lost its mytasks.py example"
    (tmp_path / "mytasks.py").write_text(code.group(1))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.setenv(registry.PROVIDERS_ENV, "")  # restored afterwards, unlike a delenv of an unset one
    argv = shlex.split(re.search(r"^gato (collect .*)$", text, re.M).group(1))
    argv[argv.index("--episodes") + 1] = "3"
    yield [*argv, "--random-episodes", "2", "--workers", "1", "--no-progress"], argv[1]
    registry.unregister_task(argv[1])
    registry.clear_cache()
    sys.modules.pop("mytasks", None)


def _card(root: Path) -> dict:
    return json.loads(next(root.glob("*/card.json")).read_text())


def test_bring_your_own_env_example_collects(readme_example, tmp_path):
    from gato.cli import main

    argv, task_id = readme_example
    assert "--tasks-module" in argv
    assert main(argv) == 0
    card = _card(tmp_path / "data")
    assert card["task"] == task_id and card["episodes"] == 3


def test_the_provider_variable_does_the_same(readme_example, tmp_path, monkeypatch):
    from gato.cli import main

    argv, task_id = readme_example
    i = argv.index("--tasks-module")
    monkeypatch.setenv("GATO_TASK_PROVIDERS", argv[i + 1])
    monkeypatch.syspath_prepend(str(tmp_path))  # what PYTHONPATH=. gives a shell
    assert main([*argv[:i], *argv[i + 2 :], "--out", "env-data"]) == 0
    assert _card(tmp_path / "env-data")["task"] == task_id

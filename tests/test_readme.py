"""The README's "Bring your own env" example runs as printed: its provider module collects expert episodes
in worker processes (which see the provider through ``GATO_TASK_PROVIDERS``)."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_lists_the_two_commands_and_stays_short():
    text = README.read_text()
    assert "make demo" in text and "make test" in text
    assert len(text.splitlines()) <= 200


def test_bring_your_own_env_example_collects(tmp_path, monkeypatch, use_task_provider):
    code = re.search(r"```python\n# mytasks.py\n(.*?)```", README.read_text(), re.S)
    assert code, "README lost its mytasks.py example"
    (tmp_path / "mytasks.py").write_text(code.group(1))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))  # the collection workers import it too
    provider = re.search(r"GATO_TASK_PROVIDERS=(\S+)", README.read_text()).group(1)
    use_task_provider(provider)
    task_id = re.search(r"gato collect (\S+)", README.read_text().split("# mytasks.py")[1]).group(1)
    from gato.data.collect import collect_task

    collect_task(task_id, tmp_path / "data", episodes=3, seed=0, workers=1, progress=False)
    card = json.loads(next((tmp_path / "data").glob("*/card.json")).read_text())
    assert card["task"] == task_id and card["episodes"] == 3
    sys.modules.pop("mytasks", None)

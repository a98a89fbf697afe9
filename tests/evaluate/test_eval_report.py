"""Normalized scores (§4.1), IQM and bootstrap intervals, figure-5 counts, eval_info.json."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import trim_mean

from gato.evaluate.report import (
    bootstrap_ci,
    coverage,
    domain_summaries,
    domain_table_markdown,
    iqm,
    merge_reports,
    normalized_score,
    task_summary,
    task_table_markdown,
    threshold_counts,
    write_report,
)
from gato.evaluate.runner import EpisodeResult


def test_normalized_score_formula():
    assert normalized_score(60.0, 10.0, 110.0) == pytest.approx(50.0)
    assert normalized_score(10.0, 10.0, 110.0) == 0.0
    assert normalized_score(110.0, 10.0, 110.0) == pytest.approx(100.0)
    assert normalized_score(-1062.0, -963.0, -123.0) == pytest.approx(100 * (-1062 + 963) / (-123 + 963))
    with pytest.raises(ValueError, match="must be finite and differ"):
        normalized_score(1.0, 5.0, 5.0)


def test_iqm_by_hand_and_against_scipy():
    assert iqm([1, 2, 3, 4]) == 2.5  # drop 1 each side
    assert iqm(list(range(8))) == 3.5  # mean of 2, 3, 4, 5
    assert iqm([7.0]) == 7.0
    assert iqm([0, 0, 0, 100, 1000]) == pytest.approx(100 / 3)  # drop 0 and 1000
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 5, 9, 10, 33):
        x = rng.normal(size=n) * 50
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25))
    with pytest.raises(ValueError):
        iqm([])


def test_bootstrap_by_hand():
    # Two tasks: resamples are {0,0}, {0,100}, {100,100} with probabilities 1/4, 1/2, 1/4 (IQM of 2 = mean).
    lo, hi = bootstrap_ci([0.0, 100.0], resamples=2000, seed=0)
    assert (lo, hi) == (0.0, 100.0)
    assert bootstrap_ci([42.0] * 5) == (42.0, 42.0)
    x = np.random.default_rng(1).normal(50, 10, size=40)
    a, b = bootstrap_ci(x, seed=3), bootstrap_ci(x, seed=3)
    assert a == b and a[0] < iqm(x) < a[1]
    narrow = bootstrap_ci(x, confidence=0.5, seed=3)
    assert a[0] <= narrow[0] <= narrow[1] <= a[1]


def test_figure5_counts():
    scores = [10.0, 50.0, 50.0, 100.0, -5.0]
    assert threshold_counts(scores, [0, 10, 50, 51, 100, 101]).tolist() == [4, 4, 3, 1, 1, 0]


def _eps(task, returns, failures=()):
    out = [EpisodeResult(task, i, i, "ok", r, 6, r > 0) for i, r in enumerate(returns)]
    out += [
        EpisodeResult(task, len(returns) + j, len(returns) + j, st, None, 2, None, error=e)
        for j, (st, e) in enumerate(failures)
    ]
    return out


def test_task_summary_and_report(tmp_path):
    src = {"random": "card", "expert": "card"}
    tasks = {
        "a/one": task_summary(
            _eps("a/one", [2.0, 4.0], [("timeout", "too slow")]),
            random_return=1.0,
            expert_return=5.0,
            has_success=True,
            returns_source=src,
        ),
        "a/two": task_summary(
            _eps("a/two", [10.0]), random_return=0.0, expert_return=10.0, has_success=False, returns_source=src
        ),
        "b/three": task_summary(
            _eps("b/three", [0.0]),
            random_return=0.0,
            expert_return=None,
            has_success=False,
            returns_source={"random": "card", "expert": "unavailable"},
        ),
    }
    one = tasks["a/one"]
    assert one["episodes"] == 2 and one["attempted"] == 3 and one["mean_return"] == 3.0
    assert one["normalized_score"] == pytest.approx(50.0) and one["success_rate"] == 1.0
    assert one["failures"] == [{"episode": 2, "seed": 2, "status": "timeout", "error": "too slow"}]
    assert tasks["a/two"]["success_rate"] is None and tasks["b/three"]["normalized_score"] is None
    info = write_report(tmp_path, tasks, config={"x": 1})
    on_disk = json.loads((tmp_path / "eval_info.json").read_text())
    assert on_disk["domains"] == json.loads(json.dumps(info["domains"]))
    assert set(on_disk["domains"]) == {"a", "all"}  # b has no normalized score
    assert on_disk["domains"]["a"]["mean"] == pytest.approx(75.0) and on_disk["domains"]["a"]["tasks"] == 2
    assert (tmp_path / "figure5.png").stat().st_size > 0


def test_domain_summaries_group_by_domain_prefix():
    tasks = {
        f"{d}/t{i}": {"normalized_score": float(s)}
        for d, ss in (("x", [0, 10, 20, 30]), ("y", [100]))
        for i, s in enumerate(ss)
    }
    out = domain_summaries(tasks, resamples=200)
    assert out["x"]["iqm"] == 15.0 and out["y"]["iqm"] == 100.0
    assert out["all"]["tasks"] == 5 and out["all"]["iqm"] == pytest.approx(20.0)  # middle of 0,10,20,30,100


def test_merge_reports_unions_tasks_and_recomputes_domains(tmp_path):
    src = {"random": "card", "expert": "card"}

    def summary(tid, r):
        return task_summary(_eps(tid, r), random_return=0.0, expert_return=10.0, has_success=False, returns_source=src)

    cfg = {"checkpoint_resolved": "runs/x/checkpoint-5", "seed": 3}
    write_report(tmp_path / "p", {"babyai/a": summary("babyai/a", [5.0, 5.0])}, config=cfg)
    write_report(
        tmp_path / "q",
        {"babyai/b": summary("babyai/b", [10.0]), "c/d": summary("c/d", [0.0])},
        config=cfg,
        vl={"text/t": {"bits_per_byte": 2.0}},
    )
    info = merge_reports([tmp_path / "p", tmp_path / "q"], tmp_path / "m")
    assert set(info["tasks"]) == {"babyai/a", "babyai/b", "c/d"} and info["vl"] == {"text/t": {"bits_per_byte": 2.0}}
    assert info["domains"]["babyai"]["mean"] == pytest.approx(75.0) and info["domains"]["all"]["tasks"] == 3
    assert json.loads((tmp_path / "m" / "eval_info.json").read_text())["config"]["merged_from"][1].endswith("q")
    table = domain_table_markdown(info)
    assert "| babyai | 2 | 1–2 | 75.0 |" in table and "| 93.2 | 99.0 |" in table  # beside the paper and JAT
    assert "| babyai/b | 1 | 6 | 10.00 | 0.00 | 10.00 | – | 100.0 |" in task_table_markdown(info)
    with pytest.raises(ValueError, match="babyai/a"):
        merge_reports([tmp_path / "p", tmp_path / "p"], tmp_path / "m2")
    write_report(tmp_path / "r", {"e/f": summary("e/f", [1.0])}, config={"checkpoint_resolved": "other"})
    with pytest.raises(ValueError, match="different checkpoints"):
        merge_reports([tmp_path / "p", tmp_path / "r"], tmp_path / "m3")
    with pytest.raises(FileNotFoundError, match="gato eval --out"):
        merge_reports([tmp_path / "nothing"], tmp_path / "m4")


def test_coverage_counts_scored_registered_tasks_and_names_the_missing(tmp_path):
    src = {"random": "card", "expert": "card"}
    tasks = {
        "babyai/a": task_summary(
            _eps("babyai/a", [5.0]), random_return=0.0, expert_return=10.0, has_success=False, returns_source=src
        ),
        "babyai/b": {"episodes": 0, "normalized_score": None},  # attempted, every episode failed
    }
    registered = {"babyai": ["babyai/a", "babyai/b", "babyai/c"], "atari": ["atari/p"]}
    cov = coverage(tasks, registered)
    assert cov["babyai"] == {"registered": 3, "scored": 1, "missing": ["babyai/b", "babyai/c"]}
    assert cov["atari"] == {"registered": 1, "scored": 0, "missing": ["atari/p"]}
    assert cov["all"]["registered"] == 4 and cov["all"]["scored"] == 1
    info = write_report(tmp_path / "r", tasks, config={}, registered=registered, resamples=50)
    on_disk = json.loads((tmp_path / "r" / "eval_info.json").read_text())
    assert on_disk["coverage"]["all"]["missing"] == ["atari/p", "babyai/b", "babyai/c"]
    table = domain_table_markdown(info).splitlines()
    assert table[2].startswith("| atari | 0 of 1 | – | – |")  # a registered domain with nothing scored is shown
    assert table[3].startswith("| babyai | 1 of 3 | 1 | 50.0 |") and table[-1].startswith("| all | 1 of 4 |")
    assert "of" not in domain_table_markdown(write_report(tmp_path / "s", tasks, config={}, resamples=50))


def test_eval_merge_cli_coverage_counts_only_tasks_with_an_expert(tmp_path, monkeypatch, capsys):
    import argparse
    from types import SimpleNamespace

    from gato.commands import eval_merge
    from gato.data import registry

    fake = {
        "babyai/a": SimpleNamespace(domain="babyai", make_expert=object),
        "babyai/z": SimpleNamespace(domain="babyai", make_expert=None),  # no expert: not counted
        "sokoban/s": SimpleNamespace(domain="sokoban", make_expert=object),
    }
    monkeypatch.setattr(registry, "all_tasks", lambda: fake)
    src = {"random": "card", "expert": "card"}
    t = task_summary(
        _eps("babyai/a", [5.0]), random_return=0.0, expert_return=10.0, has_success=False, returns_source=src
    )
    write_report(tmp_path / "p", {"babyai/a": t}, config={"checkpoint_resolved": "c"})
    args = argparse.Namespace(dirs=[str(tmp_path / "p")], out=str(tmp_path / "m"), markdown=True, coverage=True)
    assert eval_merge.run(args) == 0
    out = capsys.readouterr().out
    assert "coverage: 1 of 2 registered tasks with an expert are scored" in out
    assert "| sokoban | 0 of 1 | – |" in out and "| babyai | 1 of 1 |" in out
    info = json.loads((tmp_path / "m" / "eval_info.json").read_text())
    assert info["coverage"]["sokoban"]["missing"] == ["sokoban/s"]

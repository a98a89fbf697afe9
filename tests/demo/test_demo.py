"""A shortened demo end to end: collect → train → resume → eval → report (the main job, issue 'demo')."""

import json

import pytest

from gato.demo.pipeline import DEMO_KEEP_CHECKPOINTS, MIN_EVAL_S, DemoConfig, run_demo, validate
from gato.train.checkpoint import latest_checkpoint
from gato.utils.precision import resolve_precision


def test_short_demo_end_to_end(tmp_path):
    cfg = DemoConfig(
        out=str(tmp_path / "demo"),
        minutes=1.0,
        preset="debug",
        tasks=("control/CartPole-v1", "sokoban/Sokoban-6x6-1box"),
        episodes=3,
        eval_episodes=2,
        batch_size=2,  # not the debug preset's 4: the demo passes its own batch size on to gato train
        text_sources="python-docs",
    )
    report = run_demo(cfg)
    out = tmp_path / "demo"
    text = report.read_text()
    for task in cfg.tasks:
        assert task in text
    info = json.loads((out / "eval" / "eval_info.json").read_text())
    assert set(info["tasks"]) == set(cfg.tasks)
    assert all(t["normalized_score"] is not None for t in info["tasks"].values())
    precision = resolve_precision("auto", "cpu")[0]  # the demo resolves auto once and passes the result on
    assert info["config"]["precision"] == precision and f"Evaluation precision: {precision}" in text
    # what the policy sees: no prompt; control acts on its current observation, Sokoban keeps its history
    assert info["config"]["prompt_tokens"] == 0 and "control/*=0" in info["config"]["history_steps"]
    assert info["tasks"]["control/CartPole-v1"]["history_steps"] == 0
    assert "history_steps" not in info["tasks"]["sokoban/Sokoban-6x6-1box"]
    assert "Context: no prompt; past timesteps kept" in text
    steps = [json.loads(line)["step"] for line in (out / "run" / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(set(steps))  # the resumed half continues the first, no repeated steps
    latest = latest_checkpoint(out / "run")
    assert latest is not None and latest.name == f"checkpoint-{steps[-1]}"
    assert len(list((out / "run").glob("checkpoint-*"))) >= 2  # one per half at least
    # on the clock the step count depends on the machine's load; the warm-up ends at 5% of the budget at the latest
    assert steps[-1] >= 4
    assert json.loads((latest / "config.json").read_text())["zero_action_inputs"]  # the demo's recipe
    train_config = json.loads((latest / "trainer_state.json").read_text())["train_config"]
    assert train_config["batch_size"] == 2 and train_config["keep_last"] == DEMO_KEEP_CHECKPOINTS
    assert {"collect", "train (first half)", "train (resumed, second half)", "evaluate"} <= set(cfg.timings)
    assert info["config"]["max_minutes"] >= MIN_EVAL_S / 60  # the evaluation's deadline: what the budget left
    lrs = [json.loads(line)["lr"] for line in (out / "run" / "metrics.jsonl").read_text().splitlines()]
    peak = lrs.index(max(lrs))  # on the clock: the learning rate only falls after its warm-up
    assert lrs[-1] < max(lrs) and all(a >= b for a, b in zip(lrs[peak:], lrs[peak + 1 :]))
    assert "## Per domain" in text and "control" in text
    assert "| task | episodes | mean length |" in text  # the per-task table `gato eval-merge --markdown` prints
    assert (out / "training_loss.png").stat().st_size > 0 and "![training loss](training_loss.png)" in text
    # the same command again: collection and training resume, and the evaluation is of the newest checkpoint
    (latest / "model.safetensors").touch()  # as if training had gone on: the old journal's key no longer matches
    run_demo(DemoConfig(**{**cfg.__dict__, "timings": {}}))
    again = json.loads((out / "eval" / "eval_info.json").read_text())
    assert again["config"]["episodes_resumed"] == 0 and set(again["tasks"]) == set(cfg.tasks)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"preset": "nosuch"}, "--preset 'nosuch': must be one of debug, "),
        ({"text_sources": "shakespeare,bogus"}, r"--text-sources: unknown \['bogus'\]"),
        ({"eval_episodes": -1}, "--eval-episodes -1: must be >= 0"),
        ({"batch_size": -2}, "--batch-size -2: must be >= 0"),
        ({"tasks": ("control/NoSuch-v0",)}, "matches no task"),
        ({"minutes": 0}, "--minutes 0: must be > 0"),
        ({"precision": "fp16"}, "--precision 'fp16': must be 'auto', 'bf16' or 'fp32'"),
    ],
)
def test_bad_demo_settings_fail_before_collection(change, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        run_demo(DemoConfig(out=str(tmp_path / "demo"), **change))
    assert not (tmp_path / "demo").exists()  # nothing was started


def test_fresh_deletes_only_a_demo_directory(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "report.md").write_text("old report")
    validate(DemoConfig(out=str(tmp_path), fresh=True))  # a demo's own entries: may be deleted
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=r"--fresh would delete .* holds more than a demo \(notes.txt\)"):
        validate(DemoConfig(out=str(tmp_path), fresh=True))
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_the_report_says_when_the_evaluation_reached_its_deadline(tmp_path):
    from gato.demo.report import write_report as demo_report
    from gato.evaluate.report import task_summary
    from gato.evaluate.report import write_report as eval_report
    from gato.evaluate.runner import EpisodeResult

    def tasks(n):
        eps = [EpisodeResult("control/CartPole-v1", i, i, "ok", 100.0 + i, 100) for i in range(n)]
        return {
            "control/CartPole-v1": task_summary(
                eps,
                random_return=20.0,
                expert_return=500.0,
                has_success=False,
                returns_source={"random": "card", "expert": "card"},
            )
        }

    cfg = DemoConfig(out=str(tmp_path), timings={"evaluate": 90.0})
    eval_report(tmp_path / "eval", tasks(4), config={"max_minutes": 1.5, "episodes_not_run": {}})
    assert "deadline" not in demo_report(tmp_path, cfg, train_minutes=1.0, metrics=[], samples={}).read_text()
    config = {"max_minutes": 1.5, "episodes_not_run": {"control/CartPole-v1": 6}}
    eval_report(tmp_path / "eval", tasks(4), config=config)
    text = demo_report(tmp_path, cfg, train_minutes=1.0, metrics=[], samples={}).read_text()
    assert "**The evaluation reached its deadline** (`gato eval --max-minutes 1.5`" in text
    assert "6 episodes were not run or were cut (control/CartPole-v1 6)" in text

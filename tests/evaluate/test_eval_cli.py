"""``gato eval`` end to end: prompts and card returns from --data, measured returns without a card."""

from __future__ import annotations

import json

import pytest
import torch

from gato.cli import main


@pytest.fixture
def checkpoint(tmp_path):
    from gato.model import GatoModel, get_preset

    torch.manual_seed(0)
    GatoModel(get_preset("debug")).save_pretrained(tmp_path / "ckpt")
    return tmp_path / "ckpt"


def test_gato_eval_end_to_end(toy_provider, checkpoint, tmp_path, capsys):
    from gato.data.collect import collect_task
    from gato.data.store import read_card

    data = tmp_path / "data"
    collect_task("toy/Match-v0", data, episodes=4, random_episodes=4, progress=False)
    card = read_card(data / "toy__Match-v0")
    out = tmp_path / "out"
    args = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "toy/Hang-v0",
        "--episodes",
        "3",
        "--out",
        str(out),
        "--data",
        str(data),
        "--batch",
        "4",
        "--timeout-s",
        "1",
        "--reference-episodes",
        "2",
        "--max-context",
        "64",
    ]
    assert main(args) == 0
    info = json.loads((out / "eval_info.json").read_text())
    match, hang = info["tasks"]["toy/Match-v0"], info["tasks"]["toy/Hang-v0"]
    assert match["returns_source"] == {"random": "card", "expert": "card"}
    assert (match["random_return"], match["expert_return"]) == (card["random_return"], card["expert_return"])
    expected = 100 * (match["mean_return"] - card["random_return"]) / (card["expert_return"] - card["random_return"])
    assert match["normalized_score"] == pytest.approx(expected)
    assert 0 < match["prompt"]["tokens"] <= 32 and match["prompt"]["where"] == "start"  # max_context / 2
    assert match["success_rate"] is not None and match["episodes"] == 3 and match["failures"] == []
    assert hang["prompt"] is None and hang["returns_source"]["random"].startswith("measured here")
    assert hang["expert_return"] == 6.0  # measured with the expert (the hanging seed times out)
    assert [f["status"] for f in hang["failures"]] == ["timeout"] and hang["episodes"] == 2
    assert info["domains"]["toy"]["tasks"] == 2 and (out / "figure5.png").is_file()
    assert "IQM" in capsys.readouterr().out


def test_max_minutes_ends_the_rollouts_and_a_rerun_runs_the_rest(toy_provider, checkpoint, tmp_path, capsys):
    from gato.data.collect import collect_task

    data, out = tmp_path / "data", tmp_path / "out"
    collect_task("toy/Match-v0", data, episodes=2, random_episodes=2, progress=False)
    args = ["eval", "--checkpoint", str(checkpoint), "--tasks", "toy/Match-v0", "toy/TorchExpert-v0"]
    args += ["--episodes", "3", "--out", str(out), "--data", str(data), "--reference-episodes", "2"]
    assert main([*args, "--max-minutes", "1e-6"]) == 0  # spent before the first round ends
    info = json.loads((out / "eval_info.json").read_text())
    assert info["config"]["stopped_at_deadline"] and info["config"]["max_minutes"] == 1e-6
    assert info["config"]["episodes_not_run"] == {"toy/Match-v0": 3, "toy/TorchExpert-v0": 3}
    assert all(t["episodes"] == 0 and t["normalized_score"] is None for t in info["tasks"].values())
    assert "--max-minutes 1e-06 ended the rollouts with 6 of 6 episodes not run or cut" in capsys.readouterr().out
    assert main(args) == 0  # no deadline: the same --out runs what the deadline left
    info = json.loads((out / "eval_info.json").read_text())
    assert not info["config"]["stopped_at_deadline"] and info["config"]["episodes_not_run"] == {}
    assert [t["episodes"] for t in info["tasks"].values()] == [3, 3]


def test_gato_eval_rejects_parallel_actions_without_zero_action_training(toy_provider, checkpoint, tmp_path):
    args = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "--episodes",
        "1",
        "--out",
        str(tmp_path / "o"),
        "--parallel-actions",
        "--reference-episodes",
        "1",
    ]
    with pytest.raises(ValueError, match="zero_action_inputs"):
        main(args)


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--episodes", "0"], "--episodes 0: must be >= 1"),
        (["--envs-per-worker", "0"], "--envs-per-worker 0: must be >= 1"),
        (["--timeout-s", "-1"], "--timeout-s -1.0: must be > 0 seconds"),
        (["--max-context", "0"], "--max-context 0: must be >= 2 tokens"),
        (["--reference-episodes", "-1"], "--reference-episodes -1: must be >= 1"),
        (["--video-episodes", "-1"], "--video-episodes -1: must be >= 0"),
        (["--max-minutes", "0"], "--max-minutes 0.0: must be > 0 minutes"),
        (["--history-steps", "-1"], "--history-steps -1: each rule is N or PATTERN=N"),
        (["--history-steps", "control/*=x"], r"--history-steps control/\*=x: each rule"),
    ],
)
def test_bad_eval_settings_are_refused_before_any_work(flags, message, tmp_path):
    args = ["eval", "--checkpoint", str(tmp_path / "nothing"), "--tasks", "toy/Match-v0", "--out", str(tmp_path)]
    with pytest.raises(ValueError, match=message):  # before the (missing) checkpoint is even looked at
        main([*args, *flags])


def test_eval_data_takes_a_dataset_root_or_one_tasks_directory(toy_provider, checkpoint, tmp_path, capsys):
    from gato.data.collect import collect_task

    data = tmp_path / "data"
    collect_task("toy/Match-v0", data, episodes=2, random_episodes=2, progress=False)
    args = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "--episodes",
        "1",
        "--max-context",
        "64",
        "--reference-episodes",
        "1",
    ]
    with pytest.raises(FileNotFoundError, match="--data .*nope: no such directory"):
        main([*args, "--out", str(tmp_path / "o"), "--data", str(tmp_path / "nope")])
    assert main([*args, "--out", str(tmp_path / "one"), "--data", str(data / "toy__Match-v0")]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                *args,
                "--out",
                str(tmp_path / "root"),
                "--data",
                str(data),
                "--tasks",
                "toy/Match-v0",
                "toy/Hang-v0",
                "--timeout-s",
                "1",
            ]
        )
        == 0
    )
    assert "has no task dir for 1 task(s) (toy/Hang-v0): they run unprompted" in capsys.readouterr().out
    one, root = (
        json.loads((tmp_path / d / "eval_info.json").read_text())["tasks"]["toy/Match-v0"] for d in ("one", "root")
    )
    assert one["prompt"] == root["prompt"] and one["prompt"] is not None
    assert one["returns_source"] == root["returns_source"] == {"random": "card", "expert": "card"}


def test_missing_checkpoint_is_reported(tmp_path):
    with pytest.raises(FileNotFoundError, match="no model.safetensors"):
        main(["eval", "--checkpoint", str(tmp_path), "--tasks", "control/CartPole-v1", "--out", str(tmp_path / "o")])


def test_max_steps_caps_episodes_and_measures_references_under_the_cap(toy_provider, checkpoint, tmp_path):
    from gato.data.collect import collect_task

    data = tmp_path / "data"
    collect_task("toy/Match-v0", data, episodes=2, random_episodes=2, progress=False)
    common = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "--episodes",
        "2",
        "--data",
        str(data),
        "--batch",
        "2",
        "--reference-episodes",
        "2",
        "--max-context",
        "64",
    ]
    assert main([*common, "--out", str(tmp_path / "capped"), "--max-steps", "2"]) == 0
    match = json.loads((tmp_path / "capped" / "eval_info.json").read_text())["tasks"]["toy/Match-v0"]
    assert match["max_steps"] == 2 and 0 <= match["mean_return"] <= 2.0
    assert match["expert_return"] == 2.0  # the expert is right on both steps it is allowed
    assert all("capped at max_steps=2" in s for s in match["returns_source"].values())
    assert match["card_returns_uncapped"]["expert_return"] == 6.0
    # a cap above the task's own (6 steps) changes nothing: card returns, full episodes
    assert main([*common, "--out", str(tmp_path / "loose"), "--max-steps", "100"]) == 0
    loose = json.loads((tmp_path / "loose" / "eval_info.json").read_text())["tasks"]["toy/Match-v0"]
    assert loose["max_steps"] == 6 and loose["returns_source"] == {"random": "card", "expert": "card"}
    with pytest.raises(ValueError, match="--max-steps 0: must be >= 1 env step"):
        main([*common, "--out", str(tmp_path / "bad"), "--max-steps", "0"])


def test_a_stopped_eval_resumes_from_its_journal(toy_provider, checkpoint, tmp_path, capsys):
    common = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "--episodes",
        "4",
        "--batch",
        "2",
        "--reference-episodes",
        "2",
        "--max-context",
        "64",
    ]
    full = tmp_path / "full"
    assert main([*common, "--out", str(full)]) == 0
    want = json.loads((full / "eval_info.json").read_text())["tasks"]["toy/Match-v0"]
    lines = (full / "episodes.jsonl").read_text().splitlines()
    head = [ln for ln in lines if '"episode"' not in ln and '"reference_episode"' not in ln]  # key, references
    refs = [ln for ln in lines if '"reference_episode"' in ln]  # 2 random and 2 expert rollouts
    eps = [ln for ln in lines if '"episode"' in ln]
    assert len(head) == 2 and len(refs) == 4 and len(eps) == 4
    # a run stopped after two episodes, while it wrote the third
    part = tmp_path / "part"
    part.mkdir()
    (part / "episodes.jsonl").write_text("\n".join([*head, eps[0], eps[1]]) + "\n" + eps[2][:30])
    capsys.readouterr()
    assert main([*common, "--out", str(part)]) == 0
    out = capsys.readouterr().out
    assert "2 of 4 episodes done" in out and "measuring" not in out  # reference returns come from the journal
    info = json.loads((part / "eval_info.json").read_text())
    got = info["tasks"]["toy/Match-v0"]
    assert got["returns"] == want["returns"] and got["normalized_score"] == want["normalized_score"]
    assert (info["config"]["episodes_resumed"], info["config"]["episodes_run"]) == (2, 2)
    assert len((part / "episodes.jsonl").read_text().splitlines()) == 2 + 4  # the cut line was dropped
    assert main([*common, "--out", str(part)]) == 0  # all done: nothing runs
    assert "4 of 4 episodes done" in capsys.readouterr().out
    with pytest.raises(ValueError, match=r"different evaluation \(seed: 2000000000 there, 7 now\)"):
        main([*common, "--out", str(part), "--seed", "7"])
    with pytest.raises(ValueError, match=r"different evaluation \(history_steps: None there, \[.0.\] now\)"):
        main([*common, "--out", str(part), "--history-steps", "0"])
    # a run stopped during its reference rollouts keeps the ones that finished
    early = tmp_path / "early"
    early.mkdir()
    (early / "episodes.jsonl").write_text("\n".join([head[0], *refs[:3]]) + "\n")
    capsys.readouterr()
    assert main([*common, "--out", str(early)]) == 0
    out = capsys.readouterr().out
    assert "(2 episodes resumed from the journal)" in out and "(1 episodes resumed from the journal)" in out
    lines = (early / "episodes.jsonl").read_text().splitlines()
    assert sum('"reference_episode"' in ln for ln in lines) == 4  # only the missing one ran
    got = json.loads((early / "eval_info.json").read_text())["tasks"]["toy/Match-v0"]
    for k in ("random_return", "expert_return", "returns", "normalized_score"):
        assert got[k] == want[k], k


def test_a_resumed_eval_reruns_failed_reference_rollouts(toy_provider, checkpoint, tmp_path, capsys):
    """toy/Hang-v0 hangs on odd seeds: reference rollout 1 of each policy times out, and runs again on resume."""
    args = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Hang-v0",
        "--episodes",
        "1",
        "--batch",
        "2",
        "--timeout-s",
        "1",
        "--reference-episodes",
        "2",
        "--max-context",
        "64",
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(args) == 0
    journal = tmp_path / "o" / "episodes.jsonl"
    n_refs = journal.read_text().count('"reference_episode"')
    assert n_refs == 4
    capsys.readouterr()
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.count("(1 episodes resumed from the journal)") == 2  # random and expert: only the failed one ran
    assert journal.read_text().count('"reference_episode"') == n_refs + 2
    hang = json.loads((tmp_path / "o" / "eval_info.json").read_text())["tasks"]["toy/Hang-v0"]
    assert hang["expert_return"] == 6.0 and "1 failed" in hang["returns_source"]["expert"]


def test_a_journal_cut_in_its_first_line_or_of_other_data_is_handled(
    toy_provider, checkpoint, tmp_path, capsys, monkeypatch
):
    from gato.data.collect import collect_task

    data = tmp_path / "data"
    collect_task("toy/Match-v0", data, episodes=2, random_episodes=2, progress=False)
    out = tmp_path / "o"
    out.mkdir()
    (out / "episodes.jsonl").write_text('{"journal": 1, "ke')  # stopped while writing its header
    args = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "--episodes",
        "2",
        "--batch",
        "2",
        "--data",
        str(data),
        "--max-context",
        "64",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    assert json.loads((out / "eval_info.json").read_text())["tasks"]["toy/Match-v0"]["episodes"] == 2
    monkeypatch.chdir(checkpoint.parent)  # the same checkpoint named by a relative path resumes the same run
    capsys.readouterr()
    assert main([a if a != str(checkpoint) else checkpoint.name for a in args]) == 0
    assert "2 of 2 episodes done" in capsys.readouterr().out
    card = data / "toy__Match-v0" / "card.json"
    c = json.loads(card.read_text())
    card.write_text(json.dumps(c | {"expert_return": c["expert_return"] + 1}))  # data changed under the same path
    with pytest.raises(ValueError, match=r"different evaluation \(inputs: "):
        main(args)


def test_a_journal_of_the_older_key_still_resumes(toy_provider, checkpoint, tmp_path, capsys, monkeypatch):
    """Journals written before the key held per-task inputs and an absolute checkpoint path resume."""
    out = tmp_path / "o"
    args = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "--episodes",
        "2",
        "--batch",
        "2",
        "--reference-episodes",
        "1",
        "--max-context",
        "64",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    del header["key"]["inputs"]
    header["key"]["checkpoint"] = checkpoint.name  # relative to the directory the old run started in
    (out / "episodes.jsonl").write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    monkeypatch.chdir(checkpoint.parent)
    capsys.readouterr()
    assert main(args) == 0
    assert "2 of 2 episodes done" in capsys.readouterr().out


def test_default_eval_seeds_are_disjoint_from_collection_seeds(capsys):
    from gato.cli import build_parser
    from gato.data.collect import RANDOM_SEED_OFFSET
    from gato.evaluate.runner import REFERENCE_SEED_OFFSET
    from gato.evaluate.suite import SuiteConfig
    from gato.finetune.evaluation import TaskEvaluator
    from gato.finetune.runner import FinetuneConfig
    from gato.utils.seeds import EVAL_SEED_BASE

    parser = build_parser()
    assert parser.parse_args(["collect", "toy/Match-v0", "--episodes", "1", "--out", "o"]).seed == 0
    assert parser.parse_args(["eval", "--checkpoint", "c", "--tasks", "t", "--out", "o"]).seed == EVAL_SEED_BASE
    assert SuiteConfig(checkpoint="c", tasks=["t"], episodes=1, out="o").seed == EVAL_SEED_BASE
    assert parser.parse_args(["finetune"]).eval_seed == EVAL_SEED_BASE
    assert FinetuneConfig(checkpoint="c", task="t", data="d", episodes=1, out="o").eval_seed == EVAL_SEED_BASE
    assert TaskEvaluator.__init__.__kwdefaults__["seed"] == EVAL_SEED_BASE
    # collection with its default base: expert episodes 0 + i, random episodes 1e9 + j (j < 1e9)
    assert EVAL_SEED_BASE >= 2 * RANDOM_SEED_OFFSET
    # evaluation episodes and their reference rollouts stay inside int32 for 10^8 episodes
    assert EVAL_SEED_BASE + REFERENCE_SEED_OFFSET + 10**8 < 2**31 - 1
    assert EVAL_SEED_BASE % 2 == 0  # parity kept: toy/Hang-v0 and friends hang on odd seeds as before
    with pytest.raises(SystemExit):
        parser.parse_args(["eval", "--help"])
    assert str(EVAL_SEED_BASE) in capsys.readouterr().out  # the default is visible in gato eval --help


def test_eval_records_its_seed_and_precision_and_warns_on_collection_seeds(toy_provider, checkpoint, tmp_path, capsys):
    from gato.data.collect import collect_task
    from gato.utils.precision import resolve_precision
    from gato.utils.seeds import EVAL_SEED_BASE

    data = tmp_path / "data"
    collect_task("toy/Match-v0", data, episodes=2, random_episodes=2, progress=False)  # seeds 0 + i
    common = [
        "eval",
        "--checkpoint",
        str(checkpoint),
        "--tasks",
        "toy/Match-v0",
        "--episodes",
        "2",
        "--batch",
        "2",
        "--data",
        str(data),
        "--max-context",
        "64",
    ]
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "default")]) == 0
    lines = capsys.readouterr().out.splitlines()
    precision, why = resolve_precision("auto", "cpu")
    assert lines[0] == f"gato eval: precision: {precision} ({why})"  # the first line says which and why
    assert not any("warning" in ln for ln in lines)
    info = json.loads((tmp_path / "default" / "eval_info.json").read_text())
    assert info["config"]["seed"] == EVAL_SEED_BASE and "seed + i" in info["config"]["seed_rule"]
    assert info["config"]["precision"] == precision and info["config"]["precision_reason"] == why
    journal = (tmp_path / "default" / "episodes.jsonl").read_text().splitlines()
    seeds = [json.loads(ln)["episode"]["seed"] for ln in journal if '"episode"' in ln]
    assert sorted(seeds) == [EVAL_SEED_BASE, EVAL_SEED_BASE + 1]
    # the journal key holds the resolved precision: naming it resumes the same evaluation
    assert main([*common, "--out", str(tmp_path / "default"), "--precision", precision]) == 0
    assert "2 of 2 episodes done" in capsys.readouterr().out
    # an explicit --seed equal to the card's collection base replays the training episodes' initial states
    assert main([*common, "--out", str(tmp_path / "replay"), "--seed", "0"]) == 0
    out = capsys.readouterr().out
    assert "warning: evaluation seeds 0 + i meet the collection seeds of toy/Match-v0" in out
    assert "replays the training episodes' initial states" in out
    assert json.loads((tmp_path / "replay" / "eval_info.json").read_text())["config"]["seed"] == 0


def test_collection_overlap_covers_the_stored_and_failed_expert_episodes():
    from gato.utils.seeds import collection_overlap

    card = {"task": "t", "episodes": 10, "failures": {"count": 2}, "seeds": {"base": 100}}
    assert collection_overlap(100, 1, card) and collection_overlap(111, 5, card)  # 100..111 were tried
    assert collection_overlap(90, 11, card) and not collection_overlap(90, 10, card)
    assert not collection_overlap(112, 5, card) and not collection_overlap(2_000_000_000, 50, card)
    assert collection_overlap(0, 50, {"seeds": {}}) is None and collection_overlap(0, 50, {}) is None


def test_history_rules_pick_the_last_matching_rule():
    from gato.utils.history import history_steps_of

    rules = ["2", "control/*=0", "control/Cart*=5"]
    assert history_steps_of(rules, "babyai/BabyAI-GoToLocal-v0") == 2
    assert history_steps_of(rules, "control/LunarLander-v3") == 0
    assert history_steps_of(rules, "control/CartPole-v1") == 5
    assert history_steps_of(["metaworld/*=0"], "sokoban/Sokoban-6x6-1box") is None  # no rule: no limit
    assert history_steps_of(None, "control/CartPole-v1") is None

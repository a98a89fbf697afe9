"""The console script: every subcommand is discovered, and building the parser stays light (no torch)."""

import subprocess
import sys

import pytest

from gato.cli import build_parser, main


def test_all_subcommands_registered():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    expected = {"caption", "chat", "collect", "demo", "eval", "finetune", "import", "scaling", "tasks", "train"}
    assert expected | {"viz", "vl-data"} <= set(sub.choices)


def test_help_does_not_import_torch():
    code = "import sys, gato.cli; gato.cli.build_parser(); assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_console_errors_are_one_line_and_tracebacks_on_request(tmp_path, monkeypatch, capsys):
    argv = [
        "gato",
        "eval",
        "--checkpoint",
        str(tmp_path / "nope"),
        "--tasks",
        "control/CartPole-v1",
        "--out",
        str(tmp_path / "o"),
    ]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.delenv("GATO_TRACEBACK", raising=False)
    assert main() == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("gato eval: error: --checkpoint ") and "no model.safetensors" in err[0]
    assert "Traceback" not in "\n".join(err)
    monkeypatch.setenv("GATO_TRACEBACK", "1")
    with pytest.raises(FileNotFoundError):
        main()


def test_heldout_dirs_refuses_a_heldout_pattern_that_matches_nothing(tmp_path, capsys):
    import json

    from gato.data.store import CARD

    for tid in ("control/CartPole-v1", "metaworld/reach-v3"):
        (tmp_path / tid.replace("/", "__")).mkdir()
        (tmp_path / tid.replace("/", "__") / CARD).write_text(json.dumps({"task": tid}))
    assert main(["finetune", "heldout-dirs", "--data", str(tmp_path), "--heldout", "metaworld/reahc-v3"]) == 2
    assert "--heldout metaworld/reahc-v3: matches no registered task" in capsys.readouterr().err
    # a real task that the data does not hold: nothing to remove, not an error
    assert main(["finetune", "heldout-dirs", "--data", str(tmp_path), "--heldout", "atari/Breakout"]) == 0
    assert len(capsys.readouterr().out.split()) == 2
    assert main(["finetune", "heldout-dirs", "--data", str(tmp_path), "--heldout", "metaworld/reach-*"]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "control__CartPole-v1")]


BAD_FLAGS = [
    (["collect", "control/CartPole-v1", "--episodes", "0"], "--episodes 0: must be >= 1"),
    (["collect", "control/CartPole-v1", "--workers", "0"], "--workers 0: must be >= 1"),
    (["collect", "control/CartPole-v1", "--random-episodes", "-1"], "--random-episodes -1: must be >= 0"),
    (["experts", "train", "control/CartPole-v1", "--threads", "0"], "--threads 0: must be >= 1"),
    (["experts", "train", "control/CartPole-v1", "--budget-minutes", "0"], "--budget-minutes 0.0: must be > 0"),
    (["chat", "--checkpoint", "CK", "--temperature", "-1"], r"--temperature -1.0: must be >= 0 \(0: greedy\)"),
    (["chat", "--checkpoint", "CK", "--max-context", "1"], "--max-context 1: must be >= 2 tokens"),
    (["caption", "--checkpoint", "CK", "x.png", "--image-size", "40"], "--image-size 40: must be a positive multiple"),
    (["caption", "--checkpoint", "CK", "x.png", "--max-tokens", "0"], "--max-tokens 0: must be >= 1"),
    (["viz", "training", "--run", "R", "--last", "0"], "--last 0: must be >= 1"),
    (
        ["viz", "attention", "--checkpoint", "CK", "--data", "D", "--task", "t", "--timesteps", "0"],
        "--timesteps 0: must be >= 1",
    ),
    (["viz", "embeddings", "--checkpoint", "CK", "--data", "D", "--window", "1"], "--window 1: must be >= 2 tokens"),
    (["vl-data", "--out", "out", "--n-heldout", "0"], "--n-heldout 0: must be >= 1"),
    (["vl-data", "--out", "out", "--vocab-size", "1"], "--vocab-size 1: must be >= 2"),
    (
        ["finetune", "--checkpoint", "CK", "--task", "control/CartPole-v1", "--data", "D", "--episodes", "0"],
        "--episodes 0: must be >= 1",
    ),
    (
        [
            "finetune",
            "--checkpoint",
            "CK",
            "--task",
            "control/CartPole-v1",
            "--data",
            "D",
            "--episodes",
            "2",
            "--lr",
            "0",
        ],
        "--lr 0.0: must be > 0",
    ),
]


@pytest.mark.parametrize("argv, message", BAD_FLAGS, ids=[" ".join(a[:2]) + " " + a[-2] for a, _ in BAD_FLAGS])
def test_bad_flags_name_the_flag_before_any_work(argv, message, tmp_path, monkeypatch, capsys):
    """Every subcommand refuses an out-of-range number with one message naming flag, value and range,
    before it loads a checkpoint or starts work (CK, R and D do not exist: reaching them would fail otherwise).
    ``main(argv)`` raises it, or (``viz``, ``finetune``) prints it and returns 2."""
    import re

    monkeypatch.chdir(tmp_path)
    extra = {
        "collect": ["--out", "out", *(["--episodes", "1"] if "--episodes" not in argv else [])],
        "experts": ["--out", "out"],
        "viz": ["--out", "out/v.png"],
        "finetune": ["--out", "out"],
    }
    try:
        rc = main([*argv, *extra.get(argv[0], [])])
    except ValueError as e:
        text = str(e)
    else:
        text = capsys.readouterr().err
        assert rc == 2, text
    assert re.search(message, text), text
    assert not (tmp_path / "out").exists()


def test_require_refuses_nan_and_names_the_first_failure():
    from gato.utils.checks import require

    require([("--a", 1, True, ">= 1")])
    with pytest.raises(ValueError, match=r"^--lr nan: must be > 0$"):
        x = float("nan")
        require([("--ok", 1, True, ""), ("--lr", x, x > 0, "> 0"), ("--b", 0, False, "never reached")])

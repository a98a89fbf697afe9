"""The console script: every subcommand is discovered, and building the parser stays light (no torch)."""

import subprocess
import sys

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
    import pytest

    argv = ["gato", "eval", "--checkpoint", str(tmp_path / "nope"), "--tasks", "control/CartPole-v1",
            "--out", str(tmp_path / "o")]  # fmt: skip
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

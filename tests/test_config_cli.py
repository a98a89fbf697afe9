"""Every subcommand with a config dataclass takes its flags from the fields (:mod:`gato.utils.config_cli`): a
flag per field and a field per flag, the field's help and default, and argv -> config -> the same values."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from dataclasses import MISSING, dataclass

import pytest

from gato.cli import build_parser, main
from gato.utils.checks import flag_name
from gato.utils.config_cli import add_config_arguments, cli_fields, config_from_args, flag_help, option


def _cases():
    from gato.commands import caption, chat, collect, eval_merge, experts, import_data, tasks, viz
    from gato.demo.pipeline import DemoConfig
    from gato.evaluate.config import SuiteConfig
    from gato.finetune.runner import FinetuneConfig
    from gato.finetune.scaling import ScalingConfig
    from gato.train.config import TrainConfig
    from gato.vl.build import VLDataConfig

    # (command, dataclass, flags of the command that are no field of it)
    return [
        ("train", TrainConfig, set()),
        ("eval", SuiteConfig, {"tasks_module"}),
        ("demo", DemoConfig, set()),
        ("finetune", FinetuneConfig, {"tasks_module"}),
        ("scaling", ScalingConfig, set()),
        ("collect", collect.CollectConfig, {"tasks_module"}),
        ("tasks", tasks.TasksConfig, {"tasks_module"}),
        ("caption", caption.CaptionConfig, set()),
        ("chat", chat.ChatConfig, set()),
        ("eval-merge", eval_merge.EvalMergeConfig, set()),
        ("import", import_data.ImportConfig, set()),
        ("vl-data", VLDataConfig, set()),
        *((f"viz {a}", cls, set()) for a, (cls, _) in viz.ACTIONS.items()),
        *((f"experts {a}", cls, set()) for a, (cls, _) in experts.ACTIONS.items()),
    ]


CASES = _cases()
IDS = [c[0] for c in CASES]


def _subparser(command: str) -> argparse.ArgumentParser:
    """The parser of ``command``, or of a sub-action (``"viz attention"``)."""
    parser = build_parser()
    for word in command.split():
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return parser


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """Flags and positionals of ``parser`` by dest (not ``--help`` nor a choice of sub-actions)."""
    skip = (argparse._HelpAction, argparse._SubParsersAction)
    return {a.dest: a for a in parser._actions if not isinstance(a, skip)}


def _default(f: dataclasses.Field):
    if f.default_factory is not MISSING:
        return f.default_factory()
    return None if f.default is MISSING else f.default


@pytest.mark.parametrize("command, cls, others", CASES, ids=IDS)
def test_flags_are_the_fields_with_their_help_and_default(command, cls, others):
    options = _options(_subparser(command))
    flagged = {f.name: (f, m) for f, m in cli_fields(cls)}
    assert set(options) - others == set(flagged)
    for name, (f, m) in flagged.items():
        action = options[name]
        assert action.option_strings == [] if m.get("positional") else action.option_strings[0] == flag_name(name)
        assert action.help == flag_help(f, m).replace("%", "%%")
        assert action.help.startswith(str(m["help"]).replace("%", "%%"))
        assert action.default == _default(f), name


@pytest.mark.parametrize("command", ["collect", "eval", "finetune", "tasks"])
def test_tasks_module_is_one_shared_field(command):
    from gato.commands._options import TaskModules

    ((f, m),) = cli_fields(TaskModules)
    action = _options(_subparser(command))["tasks_module"]
    assert (action.option_strings, action.help, action.nargs, action.metavar) == (
        ["--tasks-module"],
        flag_help(f, m),
        "+",
        "MODULE",
    )


def test_suite_config_fields_are_all_settings():
    from gato.evaluate.config import SuiteConfig

    assert "extra" not in {f.name for f in dataclasses.fields(SuiteConfig)}


def _sample(f: dataclasses.Field, tp, m) -> object:
    """A value of field ``f`` other than its default."""
    default = _default(f)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        return origin([3, 5] if typing.get_args(tp)[0] is int else [f"{f.name}-a", f"{f.name}-b"])
    if tp is bool:
        return not default
    if "choices" in m:
        return next(c for c in m["choices"] if c != default)
    return {int: 7 if default != 7 else 8, float: 0.25 if default != 0.25 else 0.5, str: f"{f.name}-v"}[tp]


def _argv(values: dict, cls) -> list[str]:
    """Command-line words of ``values`` of ``cls``'s fields: positionals first, then the flags."""
    positional = [f.name for f, m in cli_fields(cls) if m.get("positional")]  # in field order, as argparse reads them
    argv = [str(w) for name in positional if name in values for w in _words(values[name])]
    for name, value in values.items():
        if name in positional:
            continue
        if isinstance(value, bool):
            argv += [flag_name(name)] if value else ["--no-" + name.replace("_", "-")]
        elif isinstance(value, list | tuple):
            argv += [flag_name(name), *map(str, value)]
        else:
            argv += [flag_name(name), str(value)]
    return argv


def _words(value) -> list:
    return list(value) if isinstance(value, list | tuple) else [value]


@pytest.mark.parametrize("command, cls, others", CASES, ids=IDS)
def test_argv_to_config_round_trips(command, cls, others):
    hints = typing.get_type_hints(cls)
    values = {f.name: _sample(f, hints[f.name], m) for f, m in cli_fields(cls)}
    parser = build_parser()
    assert config_from_args(parser.parse_args([*command.split(), *_argv(values, cls)]), cls) == cls(**values)
    # only the required flags given: every other field keeps the dataclass default
    required = {f.name: values[f.name] for f, _ in cli_fields(cls) if f.default is f.default_factory is MISSING}
    assert config_from_args(parser.parse_args([*command.split(), *_argv(required, cls)]), cls) == cls(**required)


BAD = [
    (["train", "--out", "OUT", "--preset", "debug", "--steps", "0"], "--steps 0: must be >= 1"),
    (
        ["eval", "--checkpoint", "CK", "--tasks", "control/CartPole-v1", "--out", "OUT", "--batch", "0"],
        "--batch 0: must be >= 1",
    ),
    (["demo", "--out", "OUT", "--minutes", "0"], "--minutes 0.0: must be > 0"),
    (
        ["scaling", "--presets", "tiny", "--tokens", "100000", "--data", "D", "--out", "OUT", "--batch-size", "0"],
        "--batch-size 0: must be >= 1 (omit it for the preset's)",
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
            "1",
            "--out",
            "OUT",
            "--eval-every",
            "0",
        ],
        "--eval-every 0: must be >= 1",
    ),
    (
        ["finetune", "--checkpoint", "CK", "--task", "control/CartPole-v1", "--data", "D", "--out", "OUT"],
        "the following arguments are required: --episodes",
    ),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[f"{a[0]} {a[-2]}" for a, _ in BAD])
def test_bad_values_give_the_one_line_error_before_any_work(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["gato", *argv])
    monkeypatch.delenv("GATO_TRACEBACK", raising=False)
    assert main() == 2
    err = capsys.readouterr().err
    assert err.splitlines()[0] == f"gato {argv[0]}: error: {message}" and "Traceback" not in err
    assert not (tmp_path / "OUT").exists()


def test_choices_come_from_the_field(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["eval", "--checkpoint", "c", "--tasks", "t", "--out", "o", "--precision", "fp16"])
    assert "argument --precision: invalid choice: 'fp16'" in capsys.readouterr().err


@pytest.fixture
def user_tasks(monkeypatch, tmp_path):
    """A ``--tasks-module`` file registering ``usr/lean``; the registry is restored afterwards."""
    from gato.data import registry

    monkeypatch.setattr(registry, "_REGISTERED", {})
    monkeypatch.setenv(registry.PROVIDERS_ENV, "")
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.chdir(tmp_path)
    registry.clear_cache()
    path = tmp_path / "cfgcli_user_tasks.py"
    path.write_text(
        "import gato\n\nclass Lean:\n    def reset(self, env, obs, info): pass\n    def act(self, obs): return 0\n\n"
        "gato.register_task('usr/lean', 'CartPole-v1', Lean, max_episode_steps=40, notes='mine')\n"
    )
    yield path
    registry.clear_cache()
    sys.modules.pop("cfgcli_user_tasks", None)


def test_tasks_lists_a_tasks_module(user_tasks, capsys):
    import json

    assert main(["tasks", "usr/*", "--json", "--tasks-module", str(user_tasks)]) == 0
    assert [r["id"] for r in json.loads(capsys.readouterr().out)] == ["usr/lean"]


def test_finetune_imports_its_tasks_module_first(user_tasks, tmp_path, capsys):
    from gato.data import registry

    argv = [
        "finetune",
        "--checkpoint",
        str(tmp_path / "nope"),
        "--task",
        "usr/lean",
        "--data",
        str(tmp_path),
        "--episodes",
        "1",
        "--out",
        str(tmp_path / "out"),
        "--tasks-module",
        str(user_tasks),
    ]
    with pytest.raises(FileNotFoundError):  # the missing checkpoint, after the module was imported
        main(argv)
    assert registry.get_task("usr/lean").notes == "mine"
    assert main([*argv[:-1], "nothere"]) == 2  # finetune prints its ValueErrors as one line
    assert capsys.readouterr().err.startswith("gato finetune: error: --tasks-module nothere: no module")


# ---- the helper itself ------------------------------------------------------------------------------------------
@dataclass
class _Toy:
    name: str = option(MISSING, "a required name")
    rate: float | None = option(None, "80% of it (default: the other's)")
    tags: tuple[str, ...] = option((), "tags", metavar="TAG")
    pats: list[str] | None = option(None, "patterns", nargs="*")
    mode: str = option("a", "mode", choices=("a", "b"))
    fast: bool = option(False, "a switch")
    bar: bool = option(True, "on unless --no-bar", negatable=True)
    state: dict = dataclasses.field(default_factory=dict, metadata={"cli": False})


def _toy_parser(**kw) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_config_arguments(p, _Toy, **kw)
    return p


def test_types_defaults_and_switches():
    p = _toy_parser()
    cfg = config_from_args(p.parse_args("--name n --rate 0.5 --tags x y --pats --mode b --fast --no-bar".split()), _Toy)
    assert cfg == _Toy(name="n", rate=0.5, tags=("x", "y"), pats=[], mode="b", fast=True, bar=False)
    assert config_from_args(p.parse_args(["--name", "n"]), _Toy) == _Toy(name="n")
    assert "state" not in vars(p.parse_args(["--name", "n"]))
    help_text = p.format_help()
    assert "80% of it (default: the other's)" in help_text and "(default: a)" in help_text
    with pytest.raises(SystemExit):
        p.parse_args([])  # --name is required


def test_required_false_leaves_missing_fields_to_the_command():
    from gato.utils.config_cli import missing_flags

    args = _toy_parser(required=False).parse_args([])
    assert args.name is None and missing_flags(args, _Toy) == ["--name"]


def test_a_flag_without_help_is_refused():
    @dataclass
    class NoHelp:
        x: int = 1

    with pytest.raises(TypeError, match=r"NoHelp.x has no help text for --x"):
        add_config_arguments(argparse.ArgumentParser(), NoHelp)

    @dataclass
    class OnSwitch:
        on: bool = option(True, "cannot be turned off without negatable")

    with pytest.raises(TypeError, match="must be negatable"):
        add_config_arguments(argparse.ArgumentParser(), OnSwitch)


@dataclass
class _Operands:
    source: str = option(help="where from", positional=True, choices=["a", "b"])
    paths: tuple[str, ...] = option(help="inputs", positional=True, metavar="PATH")
    rest: list[str] = option(factory=lambda: ["all"], help="the rest (default: all)", positional=True, nargs="*")
    out: str = option("o", "output")


def test_positional_fields():
    p = argparse.ArgumentParser()
    add_config_arguments(p, _Operands)
    assert config_from_args(p.parse_args("b x y --out z".split()), _Operands) == _Operands("b", ("x", "y"), out="z")
    assert [a.option_strings for a in p._actions[1:]] == [[], [], [], ["--out"]]
    assert "PATH [PATH ...]" in p.format_usage() and "inputs" in p.format_help()
    with pytest.raises(SystemExit):
        p.parse_args(["c", "x"])  # not a choice

    @dataclass
    class Switch:
        on: bool = option(False, "a switch", positional=True)

    with pytest.raises(TypeError, match="cannot be positional"):
        add_config_arguments(argparse.ArgumentParser(), Switch)

"""``gato.register_task`` and ``--tasks-module``: tasks of the user's own modules, seen by worker processes."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import gymnasium as gym
import pytest

from gato.data import registry
from gato.envs.base import Task

MODULE = """
import gymnasium as gym
import gato

class Lean:
    def reset(self, env, obs, info): pass
    def act(self, obs): return int(obs[2] + obs[3] > 0)

gato.register_task("{domain}/lean", "CartPole-v1", Lean, max_episode_steps=40, notes="from {name}")

def more():
    return [gato.Task("{domain}/more", lambda seed=None, render_mode=None: gym.make("CartPole-v1"), Lean, 30)]
"""


@pytest.fixture
def clean(monkeypatch, tmp_path):
    """No registered task, no provider, ``sys.path`` and the working directory restored afterwards."""
    monkeypatch.setattr(registry, "_REGISTERED", {})
    monkeypatch.setenv(registry.PROVIDERS_ENV, "")  # restored afterwards, unlike a delenv of an unset one
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.chdir(tmp_path)
    registry.clear_cache()
    names = []

    def write(name: str, domain: str = "usr", folder=None):
        path = (folder or tmp_path) / f"{name}.py"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(MODULE.format(domain=domain, name=name)))
        names.append(name)
        return path

    yield write
    registry.clear_cache()
    for name in names:
        sys.modules.pop(name, None)


def test_importing_gato_stays_light():
    code = "import sys, gato; assert 'torch' not in sys.modules and 'gymnasium' not in sys.modules; print(gato.__all__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "register_task" in out
    import gato

    assert gato.register_task is registry.register_task and gato.Task is Task


def test_a_module_by_name_registers_and_names_itself_for_workers(clean):
    clean("usertasks_a")
    assert registry.load_task_modules(["usertasks_a"]) == ["usertasks_a"]
    task = registry.get_task("usr/lean")
    assert task.max_episode_steps == 40 and task.notes == "from usertasks_a"
    assert registry.providers() == ["usertasks_a"]  # what spawned workers import
    assert registry.resolve_patterns(["usr/*"]) == ["usr/lean"]
    env = task.make_env()
    assert isinstance(env.action_space, gym.spaces.Discrete)
    env.close()


def test_a_file_path_and_a_function_entry(clean, tmp_path):
    path = clean("usertasks_b", folder=tmp_path / "elsewhere")
    assert registry.load_task_modules([str(path)]) == ["usertasks_b"]
    assert str(path.parent) in sys.path  # spawned workers inherit it
    registry.load_task_modules([f"{path.parent}/usertasks_b.py", "usertasks_b:more"])
    assert sorted(registry.provider_tasks()) == ["usr/lean", "usr/more"]
    assert registry.providers() == ["usertasks_b", "usertasks_b:more"]


def test_the_provider_variable_takes_a_module_too(clean, tmp_path, monkeypatch):
    clean("usertasks_c", domain="envvar")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(registry.PROVIDERS_ENV, "usertasks_c")
    assert registry.get_task("envvar/lean").notes == "from usertasks_c"


def test_tasks_module_errors_name_what_is_wrong(clean, tmp_path):
    with pytest.raises(ValueError, match=r"--tasks-module nothere: no module 'nothere' in .*PYTHONPATH"):
        registry.load_task_modules(["nothere"])
    with pytest.raises(FileNotFoundError, match="--tasks-module .*missing.py: no such file"):
        registry.load_task_modules([str(tmp_path / "missing.py")])
    with pytest.raises(ValueError, match="'module' or 'module:function'"):
        registry.load_task_modules(["not a module"])
    clean("usertasks_d")
    with pytest.raises(registry.DomainImportError, match="usertasks_d:nope"):
        registry.load_task_modules(["usertasks_d:nope"])
    with pytest.raises(ValueError, match="unknown task 'mine/x': no domain 'mine'.*--tasks-module"):
        registry.get_task("mine/x")


class NoRenderEnv(gym.Env):
    observation_space = gym.spaces.Discrete(2)
    action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self.made = True


def _made_with(seed=None, render_mode=None):
    env = NoRenderEnv()
    env.args = (seed, render_mode)
    return env


def test_register_task_builds_a_task_from_its_fields(clean):
    task = registry.register_task("usr/norender", NoRenderEnv, None, max_episode_steps=5, success_key="ok")
    assert registry.get_task("usr/norender") is task and task.success_key == "ok" and task.make_expert is None
    assert task.make_env().made and task.make_env(seed=3).made  # a constructor without seed still works
    with pytest.raises(ValueError, match="takes no render_mode"):
        task.make_env(render_mode="rgb_array")
    given = registry.register_task("usr/args", _made_with, None, max_episode_steps=5)
    assert given.make_env(seed=3, render_mode="rgb_array").args == (3, "rgb_array")
    whole = Task("usr/whole", _made_with, None, 7)
    assert registry.register_task(whole) is whole
    assert registry.providers() == [__name__]  # the calling module, for workers to import


@pytest.mark.parametrize(
    "args, kwargs, message",
    [
        (("control/mine", NoRenderEnv), {"max_episode_steps": 5}, "built-in domain 'control'"),
        (("nodomain", NoRenderEnv), {"max_episode_steps": 5}, "is not 'domain/name'"),
        (("usr/a__b", NoRenderEnv), {"max_episode_steps": 5}, "is not 'domain/name'"),
        (("usr/x", NoRenderEnv), {"max_episode_steps": 0}, "max_episode_steps 0: must be an int >= 1"),
        (("usr/x", None), {"max_episode_steps": 5}, "make_env must be a Gymnasium id or an env constructor"),
        (("usr/x", NoRenderEnv, "bot"), {"max_episode_steps": 5}, "make_expert must be an expert factory"),
        (
            ("usr/x", NoRenderEnv),
            {"max_episode_steps": 5, "succes_key": "ok"},
            r"unknown Task field\(s\) \['succes_key'\]",
        ),
        ((Task("usr/x", _made_with, None, 7), NoRenderEnv), {}, "takes no other arguments"),
    ],
)
def test_bad_registrations_are_refused(clean, args, kwargs, message):
    with pytest.raises(ValueError, match=message):
        registry.register_task(*args, **kwargs)


def test_an_id_of_another_module_is_refused_and_the_same_module_replaces(clean):
    clean("usertasks_e")
    registry.load_task_modules(["usertasks_e"])
    with pytest.raises(ValueError, match="'usr/lean' is already registered by module 'usertasks_e'"):
        registry.register_task("usr/lean", NoRenderEnv, None, max_episode_steps=5)
    first = registry.register_task("usr/mine", NoRenderEnv, None, max_episode_steps=5)
    again = registry.register_task("usr/mine", NoRenderEnv, None, max_episode_steps=6)
    assert registry.get_task("usr/mine") is again is not first

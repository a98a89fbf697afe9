"""BabyAI (minigrid 3.3): every registered ``BabyAI-*`` level as a :class:`~gato.envs.base.Task`.

Paper appendix F.7: "We generate data for these levels with the built-in BabyAI bot. The bot has access to
extra information which is used to execute optimal solutions". The bot here is minigrid's port,
:class:`minigrid.utils.baby_ai_bot.BabyAIBot`; it reads the *unwrapped* environment's state (grid, carried
object, instruction tree), not the agent's observation.

Observations are minigrid's dict ``{image: (7, 7, 3) uint8 symbolic view, direction: 0..3, mission: str}``
declared with standard Gymnasium spaces (minigrid's ``MissionSpace`` is not one): ``mission`` is a
:class:`gymnasium.spaces.Text`. Actions are ``Discrete(7)`` (left, right, forward, pickup, drop, toggle, done).

Success is the episode terminating with positive reward (BabyAI pays ``1 - 0.9 * steps / max_steps`` on
success and 0 on failure); the wrapper sets ``info["success"]`` on every step.

Expert caveats, measured on minigrid 3.3 (numbers in ``docs/expert_quality_babyai_metaworld.json``): the bot
fails on every seed of the levels in :data:`BOT_FAILS` (registered with ``make_expert=None``). On
``UnlockToUnlock`` minigrid's ``replan()`` can loop forever on about half the seeds; :class:`BabyAIBotExpert`
runs the same planner with its loop bounded, so such an episode raises :class:`BabyAIBotStuckError` within
milliseconds. :attr:`Task.episode_timeout_s` stays as a backstop for the collector to enforce from outside
(a subprocess or ``signal.alarm``: a loop inside the bot cannot be interrupted from within).
"""

from __future__ import annotations

import contextlib
import io
import string
from typing import Any

import gymnasium as gym
import minigrid  # noqa: F401  (registers the BabyAI-* ids)
import numpy as np
from gymnasium import spaces

from gato.envs.base import Task

DOMAIN = "babyai"

MISSION_MAX_LENGTH = 512
"""``Text`` bound on mission length; the longest mission over 50 resets of every level was 108 characters
(BabyAI-MiniBossLevel-v0). A longer mission raises ValueError rather than silently violating the space."""

MISSION_CHARSET = frozenset(string.ascii_letters + string.digits + " ,.'")
"""Characters a BabyAI mission may contain (the grammar uses lowercase words, spaces and commas)."""

EPISODE_TIMEOUT_S = 20.0
"""Wall-clock backstop per episode, at least: a BossLevel bot episode takes well under 1 s here."""

STEP_TIMEOUT_S = 0.02
"""Per-step share of the budget for long levels (:func:`episode_timeout_s`). An evaluation worker holding 4 envs
answers each step after up to 4 env steps of ~2 ms each (measured with both cores busy), so a policy that never
finishes BossLevel (4,608 steps) needed 20-40 s of env time and 20 s timed it out; 0.02 s per step leaves a 2-5x
margin and still stops a hung env."""


def episode_timeout_s(max_steps: int) -> float:
    """A level's episode budget: ``max(EPISODE_TIMEOUT_S, STEP_TIMEOUT_S * max_steps)`` (92 s for BossLevel)."""
    return max(EPISODE_TIMEOUT_S, STEP_TIMEOUT_S * max_steps)


_CARRYING = "the agent starts carrying the object to move and the bot searches the grid for it (AssertionError)"
BOT_FAILS: dict[str, str] = {
    "BabyAI-KeyInBox-v0": "BabyAIBot fails on every seed: the key is hidden in a box and the bot's first replan() "
    "asserts that some key is on the grid (AssertionError).",
    "BabyAI-PutNextS5N2Carrying-v1": f"BabyAIBot fails on every seed: {_CARRYING}.",
    "BabyAI-PutNextS6N3Carrying-v1": f"BabyAIBot fails on every seed: {_CARRYING}.",
    "BabyAI-PutNextS7N4Carrying-v1": f"BabyAIBot fails on every seed: {_CARRYING}.",
}
"""Levels where the bot was verified to fail on every seed tried (``make_expert=None``)."""

BOT_PARTIAL: dict[str, str] = {
    "BabyAI-UnlockToUnlock-v0": "BabyAIBot gets stuck on about half the seeds (it keeps exploring towards the "
    "locked door whose key it is looking for); BabyAIBotExpert.act then raises BabyAIBotStuckError. "
    "Successful episodes are optimal-bot episodes, but only from layouts the bot can solve.",
}
"""Levels with a working but unreliable bot; the collector discards the episodes that raise."""


def babyai_env_ids() -> list[str]:
    """All registered ``BabyAI-*`` Gymnasium ids (96 in minigrid 3.3), in registration order."""
    return [env_id for env_id in gym.registry if env_id.startswith("BabyAI-")]


class BabyAIEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A BabyAI level with standard spaces, quiet resets, ``info["success"]`` and a seedable factory.

    ``env`` is a level id (``"BabyAI-GoToLocal-v0"``, built here with ``render_mode``) or an env made from one.
    The second form, with the constructor arguments recorded (:class:`~gymnasium.utils.RecordConstructorArgs`),
    is what lets Gymnasium rebuild the wrapper from ``env.spec`` (``gymnasium.make(env.spec)``, ``check_env``).

    ``seed`` given at construction seeds the first ``reset()`` that has no seed of its own, so that
    ``make_env(seed=s)`` followed by ``reset()`` is reproducible; ``reset(seed=s)`` always is.
    """

    def __init__(self, env: str | gym.Env, seed: int | None = None, render_mode: str | None = None):
        if isinstance(env, str):
            if not env.startswith("BabyAI-") or env not in gym.registry:
                raise ValueError(f"env_id={env!r} is not a registered BabyAI level")
            env = gym.make(env, render_mode=render_mode, disable_env_checker=True)
        elif render_mode is not None:
            raise ValueError("BabyAIEnv(env, render_mode=...): render_mode applies to a level id; make the env with it")
        gym.utils.RecordConstructorArgs.__init__(self, seed=seed)
        super().__init__(env)
        self.env_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        self._pending_seed = seed
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (7, 7, 3), np.uint8),
                "direction": spaces.Discrete(4),
                "mission": spaces.Text(max_length=MISSION_MAX_LENGTH, charset=MISSION_CHARSET),
            }
        )
        self.action_space = spaces.Discrete(7)
        if seed is not None:
            self.action_space.seed(seed)

    def _convert(self, obs: dict[str, Any]) -> dict[str, Any]:
        mission = obs["mission"]
        if len(mission) > MISSION_MAX_LENGTH:
            raise ValueError(f"{self.env_id}: mission of {len(mission)} chars exceeds {MISSION_MAX_LENGTH}")
        return {"image": obs["image"], "direction": int(obs["direction"]), "mission": mission}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed
        self._pending_seed = None
        # Rejection sampling in RoomGridLevel._gen_grid prints "Sampling rejected: ..." to stdout.
        with contextlib.redirect_stdout(io.StringIO()):
            obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        info["success"] = False
        return self._convert(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(int(action))
        info = dict(info)
        info["success"] = bool(terminated and reward > 0)
        return self._convert(obs), float(reward), terminated, truncated, info


MAX_SUBGOAL_ITERATIONS = 100
"""Cap on subgoal expansions inside one ``replan()`` (the most any level needed was 5, over 5 episodes per level)."""


class BabyAIBotStuckError(RuntimeError):
    """The bot's planning loop did not settle on an action (it would otherwise loop forever)."""


def _guarded_bot_class():
    from minigrid.utils.baby_ai_bot import BabyAIBot

    class GuardedBabyAIBot(BabyAIBot):
        """minigrid's bot with its ``replan()`` loop bounded by :data:`MAX_SUBGOAL_ITERATIONS`.

        Same body as ``BabyAIBot.replan`` (minigrid 3.3), so every action it returns is the original bot's.
        On ``UnlockToUnlock`` the original can cycle forever between exploring towards the locked door it
        needs a key for and looking for that key (the stack grows without bound); here that raises
        :class:`BabyAIBotStuckError` within milliseconds instead of hanging.
        """

        def replan(self, action_taken=None):
            self._process_obs()
            self._check_erroneous_box_opening(action_taken)
            for subgoal in self.stack:
                subgoal.update_agent_attributes()
            if self.stack:
                self.stack[-1].replan_after_action(action_taken)
            while self.stack and self.stack[-1].is_exploratory():
                self.stack.pop()
            suggested_action = None
            iterations = 0
            while self.stack:
                iterations += 1
                if iterations > MAX_SUBGOAL_ITERATIONS:
                    raise BabyAIBotStuckError(
                        f"BabyAIBot.replan() expanded {MAX_SUBGOAL_ITERATIONS} subgoals without choosing an action "
                        f"(stack depth {len(self.stack)})"
                    )
                suggested_action = self.stack[-1].replan_before_action()
                if suggested_action is not None:
                    break
            if not self.stack:
                suggested_action = self.mission.unwrapped.actions.done
            self._remember_current_state()
            return suggested_action

    return GuardedBabyAIBot


class BabyAIBotExpert:
    """The BabyAI bot (paper appendix F.7), rebuilt from the unwrapped env at every episode start.

    ``act`` raises (``AssertionError`` from the bot, :class:`BabyAIBotStuckError`) when the bot gives up;
    the collector should count such an episode as failed and move on.
    """

    _bot_class = None

    def __init__(self) -> None:
        self.bot = None
        self._taken = None

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        if BabyAIBotExpert._bot_class is None:
            BabyAIBotExpert._bot_class = _guarded_bot_class()
        self.bot = BabyAIBotExpert._bot_class(env.unwrapped)
        self._taken = None

    def executed(self, action: Any) -> None:
        """The env executed ``action`` instead of the last suggestion (noise injection, ``gato collect --noise``)."""
        self._taken = int(action)

    def act(self, obs: Any) -> int:
        if self.bot is None:
            raise RuntimeError("BabyAIBotExpert.act() called before reset(env, obs, info)")
        # replan(None) assumes the previous suggestion was executed; replan(a) replans after another action a
        # (e.g. plans to undo a pickup the bot did not ask for)
        taken, self._taken = self._taken, None
        return int(self.bot.replan(taken))


def max_steps_bound(env_id: str) -> int:
    """Upper bound on the level's own time limit, which minigrid recomputes at every reset.

    ``RoomGridLevel`` sets ``max_steps = num_navs * room_size**2 * num_rows * num_cols`` where ``num_navs``
    counts 1 per action instruction and 2 per ``PutNext``. Levels with a fixed limit keep it. ``LevelGen``
    levels nest at most ``seq(and(a, b), and(c, d))``: 4 actions. Checked against 50 resets per level.
    """
    from minigrid.envs.babyai.core.levelgen import LevelGen
    from minigrid.envs.babyai.putnext import PutNextLocal

    level = gym.make(env_id, disable_env_checker=True).unwrapped
    try:
        if level.fixed_max_steps:
            return int(level.max_steps)
        nav_time = level.room_size**2 * level.num_rows * level.num_cols
        if isinstance(level, LevelGen):
            kinds = set(level.instr_kinds)
            actions = 4 if "seq" in kinds else 2 if "and" in kinds else 1
            per_action = 2 if "putnext" in level.action_kinds else 1
        else:
            actions, per_action = 1, 2 if isinstance(level, PutNextLocal) else 1
        return int(actions * per_action * nav_time)
    finally:
        level.close()


def _make_env_factory(env_id: str):
    def make_env(seed: int | None = None, render_mode: str | None = None) -> BabyAIEnv:
        return BabyAIEnv(env_id, seed=seed, render_mode=render_mode)

    make_env.__name__ = f"make_{env_id}"
    return make_env


def babyai_tasks() -> list[Task]:
    """One :class:`Task` per registered BabyAI level, id ``babyai/<env id>``."""
    tasks = []
    for env_id in babyai_env_ids():
        fails = BOT_FAILS.get(env_id)
        notes = fails or BOT_PARTIAL.get(env_id, "")
        tasks.append(
            Task(
                id=f"{DOMAIN}/{env_id}",
                make_env=_make_env_factory(env_id),
                make_expert=None if fails else BabyAIBotExpert,
                max_episode_steps=(cap := max_steps_bound(env_id)),
                episode_timeout_s=episode_timeout_s(cap),
                success_key="success",
                notes=notes,
                tags=("babyai", "text-instruction", "discrete-action"),
            )
        )
    return tasks

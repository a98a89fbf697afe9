"""ALE Atari games (ale-py, ROMs bundled) as :class:`~gato.envs.base.Task` s (paper §3.1, appendix F.1).

Preprocessing, fixed for data collection, expert training and Gato evaluation alike (the Mnih et al. 2015
protocol that RL-Zoo's Atari hyperparameters were tuned for):

* ``ALE/<Game>-v5`` with ``frameskip=1`` and ``repeat_action_probability=0.0`` (no sticky actions), the
  game's minimal action set, at most 108,000 frames (27,000 agent steps) per episode;
* ``gymnasium.wrappers.AtariPreprocessing``: up to 30 no-op actions at reset, action repeat 4 with the max
  over the last two frames, greyscale, area-resized to 84×84. Full games: no end-of-life termination and no
  reward clipping (those two are training-only signals, added by :mod:`gato.experts.zoo`).

The observation is one ``(84, 84, 1)`` uint8 frame. Gato tokenizes it as image patches (appendix B): 84 is
padded (grey, never cropped) to 96, giving 6×6 = 36 patches of 16×16, so one timestep costs 36 image tokens,
one action token and the separator: 38 tokens, 26 whole timesteps in a 1024-token context. Frames are not
stacked: the transformer sees the history in its context. The RL experts, which have no memory, stack the
last 4 frames themselves (:class:`gato.experts.policy.KeptExpert`).

Tasks are registered for :data:`ATARI_GAMES`; a task has an expert when a trained one is kept under
``gato/assets/experts/atari/<Game>`` (``gato experts train atari/<Game>`` makes one).
"""

from __future__ import annotations

import functools

import gymnasium as gym

from gato.envs.base import Task

DOMAIN = "atari"

ATARI_GAMES: tuple[str, ...] = (
    "Breakout",
    "Freeway",
    "KungFuMaster",
    "Krull",
    "Qbert",
    "Amidar",
    "Enduro",
    "SpaceInvaders",
)
"""Games registered: ones where PPO makes measurable progress within ~10^5 agent steps (Kaiser et al. 2020,
table 1, PPO at 100k steps), which is what a CPU budget of minutes affords. RoadRunner was tried and dropped:
after 102k steps (9 min) its expert scored 0.0 against random's 20.0."""

MAX_EPISODE_STEPS = 27_000
"""108,000 frames at action repeat 4: the ALE v5 default cap."""

SCREEN_SIZE = 84
FRAME_SKIP = 4


def make_atari_env(game: str, seed: int | None = None, render_mode: str | None = None) -> gym.Env:
    """``ALE/<game>-v5`` with the preprocessing above; observation ``Box(0, 255, (84, 84, 1), uint8)``."""
    import ale_py

    gym.register_envs(ale_py)
    env = gym.make(
        f"ALE/{game}-v5",
        frameskip=1,
        repeat_action_probability=0.0,
        full_action_space=False,
        max_num_frames_per_episode=MAX_EPISODE_STEPS * FRAME_SKIP,
        render_mode=render_mode,
    )
    env = gym.wrappers.AtariPreprocessing(
        env,
        noop_max=30,
        frame_skip=FRAME_SKIP,
        screen_size=SCREEN_SIZE,
        terminal_on_life_loss=False,
        grayscale_obs=True,
        grayscale_newaxis=True,
        scale_obs=False,
    )
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def atari_tasks() -> list[Task]:
    from gato.experts.policy import kept_expert_factory

    tasks = []
    for game in ATARI_GAMES:
        tid = f"{DOMAIN}/{game}"
        factory = kept_expert_factory(tid)
        tasks.append(
            Task(
                id=tid,
                make_env=functools.partial(make_atari_env, game),
                make_expert=factory,
                max_episode_steps=MAX_EPISODE_STEPS,
                episode_timeout_s=600.0,
                notes="PPO expert trained here (gato experts)" if factory else "no kept expert: gato experts train",
                tags=("atari", "image"),
            )
        )
    return tasks

"""Captioned frames from a control domain: BabyAI top-down renders paired with their mission (task
``vision/babyai-frames``; paper §3.2 trains on image-text pairs, here the text is true by construction).

Each example is a freshly reset single-room level rendered headless with minigrid's ``get_frame`` (full grid,
no view highlighting, ``tile_size`` pixels per cell: 8x8 rooms at 8 px -> 64x64, 16 patches) and the
mission text of that reset (e.g. "put the green ball next to the green key"), whose objects are all in the
frame. Training examples use seeds ``0 .. n-1`` of each level and held-out ones seeds from
:data:`HELDOUT_SEED_OFFSET`, so held-out layouts are unseen.
"""

from __future__ import annotations

import contextlib
import io
import time
from pathlib import Path

import numpy as np

from gato.vl.store import ImageTextExample, write_examples

TASK_FRAMES = "vision/babyai-frames"
LEVELS = (
    "BabyAI-GoToLocal-v0",
    "BabyAI-GoToObj-v0",
    "BabyAI-PickupLoc-v0",
    "BabyAI-PutNextLocal-v0",
    "BabyAI-GoToRedBlueBall-v0",
)
"""Single-room 8x8 levels: every mission object is visible in the full frame."""
HELDOUT_SEED_OFFSET = 10_000_000
LICENCE = "Rendered with minigrid (Apache-2.0) by this project; no third-party content."


def babyai_frame_examples(n: int, split: str, levels=LEVELS, tile_size: int = 8, start: int = 0):
    """``n`` examples cycling through ``levels``: example ``i`` resets level ``i % len(levels)`` with seed
    ``i // len(levels)`` (plus :data:`HELDOUT_SEED_OFFSET` for ``split == "heldout"``)."""
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers BabyAI-*)

    if split not in ("train", "heldout"):
        raise ValueError(f"unknown split {split!r}; splits: ['heldout', 'train']")
    unknown = [lv for lv in levels if lv not in gym.registry]
    if unknown or not levels:
        raise ValueError(f"unknown BabyAI levels {unknown or levels}")
    envs = [gym.make(lv, disable_env_checker=True) for lv in levels]
    offset = HELDOUT_SEED_OFFSET if split == "heldout" else 0
    out = []
    try:
        for i in range(start, start + n):
            k, seed = i % len(levels), offset + i // len(levels)
            with contextlib.redirect_stdout(io.StringIO()):  # reset() prints "Sampling rejected..."
                obs, _ = envs[k].reset(seed=seed)
            frame = envs[k].unwrapped.get_frame(highlight=False, tile_size=tile_size)
            meta = {"level": levels[k], "seed": seed, "tile_size": tile_size}
            out.append(ImageTextExample(i, np.ascontiguousarray(frame, np.uint8), [str(obs["mission"])], meta=meta))
    finally:
        for e in envs:
            e.close()
    return out


def build_babyai_frames(
    out_dir, n_train: int = 10_000, n_heldout: int = 1_000, levels=LEVELS, tile_size: int = 8
) -> Path:
    """Write ``vision/babyai-frames`` (train + held-out, format ``image-text``, kind ``captions``)."""
    t0 = time.perf_counter()
    splits = {
        "train": babyai_frame_examples(n_train, "train", levels, tile_size),
        "heldout": babyai_frame_examples(n_heldout, "heldout", levels, tile_size),
    }
    from importlib.metadata import version

    extra = {
        "licence": LICENCE,
        "generator": "gato.vl.frames",
        "levels": list(levels),
        "tile_size": tile_size,
        "minigrid": version("minigrid"),
        "heldout_seed_offset": HELDOUT_SEED_OFFSET,
        "build_s": round(time.perf_counter() - t0, 2),
    }
    return write_examples(out_dir, TASK_FRAMES, "captions", splits, extra)

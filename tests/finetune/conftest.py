"""Fixtures for the fine-tuning tests: the toy provider on sys.path, toy datasets, a pretrained debug run."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # spawned evaluation workers inherit sys.path


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread(one_torch_thread):
    """Every test here runs with torch on one thread (``one_torch_thread`` in tests/conftest.py)."""


@pytest.fixture
def toy_provider(use_task_provider):
    from gato_finetune_toy_tasks import PROVIDER

    return use_task_provider(PROVIDER)


@pytest.fixture(scope="session")
def toy_data(tmp_path_factory):
    """DATA/ftoy__Pick-v0 (40 episodes) and DATA/ftoy__Other-v0 (8 episodes)."""
    from gato_finetune_toy_tasks import write_dataset

    root = tmp_path_factory.mktemp("data")
    write_dataset(root, "ftoy/Pick-v0", 40, seed=1)
    write_dataset(root, "ftoy/Other-v0", 8, seed=2)
    return root


@pytest.fixture(scope="session")
def pretrained(toy_data, tmp_path_factory):
    """A debug-preset run pretrained 2 steps on ftoy/Other-v0 only (its checkpoint records that task)."""
    from gato.finetune.protocol import heldout_pretraining_dirs
    from gato.train import TrainConfig, latest_checkpoint, train

    run = tmp_path_factory.mktemp("pretrain")
    dirs = heldout_pretraining_dirs([toy_data], ["ftoy/Pick-v0"])
    train(
        TrainConfig(
            out=str(run),
            preset="debug",
            data=tuple(map(str, dirs)),
            steps=2,
            batch_size=2,
            seq_len=64,
            progress=False,
            log_every=1,
        )
    )
    return latest_checkpoint(run)

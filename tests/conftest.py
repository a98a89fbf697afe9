"""Fixtures shared by several test folders; each folder's ``conftest.py`` opts in to what it needs."""

from __future__ import annotations

import pytest
from hypothesis import settings

# Property tests check values, not speed: a loaded 2-core machine (or CI) can take a first example past
# hypothesis' 200 ms deadline, which it then reports as a flaky failure.
settings.register_profile("gato", deadline=None)
settings.load_profile("gato")

# Modules whose tests run whole pipelines (the demo, CLI trainings and evaluations in worker processes, expert
# collection, learning checks): marked ``e2e``, so ``make test-fast`` (``-m "not slow and not e2e"``) runs the
# unit tests in about a minute; ``make test`` runs them all.
E2E_MODULES = {
    "demo/test_demo.py",
    "evaluate/test_eval_cli.py",
    "evaluate/test_eval_runner.py",
    "experts/test_experts.py",
    "data/test_data_collect.py",
    "model/test_model_order.py",
    "train/test_train_schedule.py",
    "train/test_train_resume.py",
    "train/test_train_ddp.py",
    "bench/test_mlp_floor.py",
    "vl/test_vl_cli.py",
    "envs/test_check_env.py",
    "test_byo_env.py",
    "test_readme.py",
}


def pytest_collection_modifyitems(config, items):
    root = config.rootpath / "tests"
    for item in items:
        if item.path.relative_to(root).as_posix() in E2E_MODULES:
            item.add_marker(pytest.mark.e2e)


@pytest.fixture
def use_task_provider(monkeypatch):
    """``use(spec)`` makes ``spec`` (``"module"`` or ``"module:function"``, see :mod:`gato.data.registry`) the
    extra task provider for this test through ``GATO_TASK_PROVIDERS`` (which worker processes inherit) and
    returns it. The registry's cache is cleared when a provider is set and after the test."""
    from gato.data import registry

    def use(provider: str) -> str:
        monkeypatch.setenv(registry.PROVIDERS_ENV, provider)
        registry.clear_cache()
        return provider

    yield use
    registry.clear_cache()


@pytest.fixture(scope="session")
def one_torch_thread():
    """torch on one intra-op thread from the first test that asks until the session ends (then restored):
    tiny models on a shared 2-core machine run far faster, and steadier, on one thread."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)

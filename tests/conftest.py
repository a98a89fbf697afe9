"""Fixtures shared by several test folders; each folder's ``conftest.py`` opts in to what it needs."""

from __future__ import annotations

import pytest
from hypothesis import settings

# Property tests check values, not speed: a loaded 2-core machine (or CI) can take a first example past
# hypothesis' 200 ms deadline, which it then reports as a flaky failure.
settings.register_profile("gato", deadline=None)
settings.load_profile("gato")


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

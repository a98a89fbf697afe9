import pytest


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread(one_torch_thread):
    """Every test here runs with torch on one thread (``one_torch_thread`` in tests/conftest.py): expert
    inference is batch-1 and PPO updates are tiny, where a second intra-op thread only contends."""

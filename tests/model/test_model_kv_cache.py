import pytest
import torch
from gato_synthetic import SyntheticSampler

from gato.model import GatoModel, get_preset


def _setup(b=3, t=48, seed=0):
    torch.manual_seed(0)
    model = GatoModel(get_preset("debug", stochastic_depth=0.0, n_layer=3)).eval()
    batch = SyntheticSampler(seq_len=t, batch_size=b, seed=seed, train=False).batch_at(0)
    assert batch["is_image"].any()
    return model, batch


def columns(batch: dict, a: int, b: int) -> dict:
    """Token columns [a, b) of a batch, with the patches of those columns in row-major order. ``valid`` is
    left out: a full forward attends to trailing padding too, and the comparison covers those positions."""
    idx = torch.cumsum(batch["is_image"].flatten(), 0).view_as(batch["is_image"]) - 1
    out = {k: v[:, a:b] for k, v in batch.items() if k not in ("patches", "domain", "valid")}
    out["patches"] = batch["patches"][idx[:, a:b][batch["is_image"][:, a:b]]]
    return out


def test_prefill_then_one_token_steps_equal_full_recompute():
    model, batch = _setup()
    t = batch["tokens"].shape[1]
    with torch.no_grad():
        full = model(batch, logits="all").logits  # (B, T, V)
        cache = model.new_cache(batch_size=3, max_len=t)
        pre = model(columns(batch, 0, 20), cache=cache, logits="all").logits
        torch.testing.assert_close(pre, full[:, :20], atol=1e-5, rtol=1e-5)
        for i in range(20, t):
            step = model(columns(batch, i, i + 1), cache=cache, logits="last").logits  # (B, V)
            torch.testing.assert_close(step, full[:, i], atol=1e-5, rtol=1e-5)
    assert cache.length == t and cache.remaining == 0
    with pytest.raises(ValueError, match="overflows"):
        model(columns(batch, 0, 1), cache=cache, logits="last")


def test_multi_token_chunks_after_prefill():
    model, batch = _setup(seed=1)
    with torch.no_grad():
        full = model(batch, logits="all").logits
        cache = model.new_cache(3, 64)
        for a, b in ((0, 10), (10, 17), (17, 18), (18, 48)):
            got = model(columns(batch, a, b), cache=cache, logits="all").logits
            torch.testing.assert_close(got, full[:, a:b], atol=1e-5, rtol=1e-5)


def test_invalid_slots_are_invisible_to_later_tokens():
    model, batch = _setup(seed=2)
    with torch.no_grad():
        ref_cache = model.new_cache(3, 64)
        model(columns(batch, 0, 12), cache=ref_cache, logits="none")
        ref = model(columns(batch, 12, 20), cache=ref_cache, logits="all").logits
        # Same tokens, but 3 junk slots (valid=False) after the prefix
        cache = model.new_cache(3, 64)
        model(columns(batch, 0, 12), cache=cache, logits="none")
        junk = columns(batch, 30, 33)
        junk["valid"] = torch.zeros(3, 3, dtype=torch.bool)
        model(junk, cache=cache, logits="none")
        got = model(columns(batch, 12, 20), cache=cache, logits="all").logits
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)


def test_truncate_rolls_back_and_reset_rows_starts_rows_afresh():
    model, batch = _setup(seed=3)
    with torch.no_grad():
        cache = model.new_cache(3, 64)
        model(columns(batch, 0, 16), cache=cache, logits="none")
        first = model(columns(batch, 16, 24), cache=cache, logits="all").logits
        cache.truncate(16)
        again = model(columns(batch, 16, 24), cache=cache, logits="all").logits
        torch.testing.assert_close(first, again, atol=0, rtol=0)

        cache.reset_rows(torch.tensor([True, False, False]))
        got = model(columns(batch, 24, 30), cache=cache, logits="all").logits
        fresh = model.new_cache(3, 64)
        want0 = model(columns(batch, 24, 30), cache=fresh, logits="all").logits[0]
        cont = model.new_cache(3, 64)
        model(columns(batch, 0, 24), cache=cont, logits="none")
        want1 = model(columns(batch, 24, 30), cache=cont, logits="all").logits[1]
    torch.testing.assert_close(got[0], want0, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(got[1], want1, atol=1e-5, rtol=1e-5)
    cache.reset()
    assert cache.length == 0 and cache.key_valid.all()
    with pytest.raises(ValueError, match="truncate"):
        cache.truncate(5)


def test_cache_batch_size_mismatch_raises():
    model, batch = _setup()
    with pytest.raises(ValueError, match="batch size"):
        model(columns(batch, 0, 4), cache=model.new_cache(2, 16), logits="last")


def test_compact_and_write_row_keep_logits_exact():
    model, batch = _setup(seed=5)
    with torch.no_grad():
        ref_cache = model.new_cache(3, 64)
        model(columns(batch, 0, 12), cache=ref_cache, logits="none")
        row1 = ref_cache.rows_keys(1)
        ref = model(columns(batch, 12, 20), cache=ref_cache, logits="all").logits
        cache = model.new_cache(3, 64)
        model(columns(batch, 0, 12), cache=cache, logits="none")
        junk = columns(batch, 30, 36)  # padding slots between the prefix and the chunk
        junk["valid"] = torch.tensor([[False] * 6, [True] * 6, [False] * 6])
        model(junk, cache=cache, logits="none")
        cache.reset_rows(torch.tensor([False, True, False]))
        cache.write_row(1, *row1)  # row 1: its own 12 tokens again, in other columns
        assert cache.length == 18 and int(cache.key_valid[:, :18].sum()) == 36
        cache.compact()
        assert cache.length == 12 and cache.key_valid[:, :12].all()
        got = model(columns(batch, 12, 20), cache=cache, logits="all").logits
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="max_len"):
        cache.write_row(0, torch.zeros(3, 4, 65, 8), torch.zeros(3, 4, 65, 8))


def test_vocab_range_projects_onto_a_slice_of_the_vocabulary():
    model, batch = _setup(seed=6)
    with torch.no_grad():
        full = model(batch, logits="last").logits
        part = model(batch, logits="last", vocab_range=(100, 164)).logits
        torch.testing.assert_close(part, full[:, 100:164], atol=1e-5, rtol=1e-5)
        with pytest.raises(ValueError, match="vocab_range"):
            model(batch, logits="last", vocab_range=(5, model.config.vocab_size + 1))


def rows_of(batch: dict, rows: list[int]) -> dict:
    """Rows ``rows`` of a batch, with their patches."""
    idx = torch.cumsum(batch["is_image"].flatten(), 0).view_as(batch["is_image"]) - 1
    out = {k: v[rows] for k, v in batch.items() if k != "patches"}
    out["patches"] = batch["patches"][idx[rows][batch["is_image"][rows]]]
    return out


def test_rows_in_use_and_moved_rows_equal_full_recompute():
    """A row moved to another cache row keeps its logits, and forwards with rows [0, n) in use (the others
    idle) give those rows' logits; a batch of another size than the rows in use is refused."""
    model, batch = _setup(seed=3)
    with torch.no_grad():
        full = model(batch, logits="all").logits  # (3, T, V)
        cache = model.new_cache(3, 64)
        model(columns(batch, 0, 16), cache=cache, logits="none")
        cache.move_row(2, 0)  # row 2's window now sits in cache row 0; cache row 2 is empty
        cache.move_row(1, 1)  # a row onto itself: nothing changes
        assert not cache.key_valid[2, : cache.length].any() and cache.key_valid[:2, :16].all()
        cache.use_rows(2)
        two = rows_of(batch, [2, 1])
        for a, b in ((16, 17), (17, 25), (25, 26)):
            got = model(columns(two, a, b), cache=cache, logits="all").logits  # (2, b - a, V)
            torch.testing.assert_close(got, full[[2, 1], a:b], atol=1e-5, rtol=1e-5)
        assert not cache.key_valid[2, : cache.length].any()  # the idle row holds nothing
        with pytest.raises(ValueError, match="rows in use"):
            model(columns(batch, 26, 27), cache=cache, logits="last")
    with pytest.raises(ValueError, match="outside"):
        cache.use_rows(0)

"""Action tokens are drawn inside each dimension's valid id range (§2.4), greedy or at a temperature."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gato.inference.sampling import sample_restricted

finite = st.floats(-1e30, 1e30, allow_nan=False, allow_infinity=False)
special = st.sampled_from([float("nan"), float("inf"), float("-inf"), 0.0, 1e38, -1e38])


@st.composite
def logits_and_ranges(draw):
    b, v = draw(st.integers(1, 4)), draw(st.integers(2, 64))
    vals = draw(st.lists(st.one_of(finite, special), min_size=b * v, max_size=b * v))
    lo = draw(st.lists(st.integers(0, v - 1), min_size=b, max_size=b))
    hi = [draw(st.integers(x + 1, v)) for x in lo]
    return torch.tensor(vals, dtype=torch.float32).reshape(b, v), torch.tensor(lo), torch.tensor(hi)


@settings(max_examples=200, deadline=None)
@given(logits_and_ranges(), st.sampled_from([0.0, 0.5, 1.0, 7.0]))
def test_sampled_ids_always_inside_their_range(data, temperature):
    logits, lo, hi = data
    ids = sample_restricted(logits, lo, hi, temperature=temperature)
    assert ids.shape == lo.shape
    assert bool(((ids >= lo) & (ids < hi)).all()), (ids, lo, hi)


@settings(max_examples=100, deadline=None)
@given(logits_and_ranges())
def test_greedy_is_the_argmax_inside_the_range(data):
    logits, lo, hi = data
    logits = torch.nan_to_num(logits, nan=0.0, posinf=1e30, neginf=-1e30)
    ids = sample_restricted(logits, lo, hi)
    for b in range(len(lo)):
        window = logits[b, lo[b] : hi[b]]
        assert logits[b, ids[b]] == window.max()


def test_out_of_range_logits_never_win():
    logits = torch.full((2, 10), -5.0)
    logits[:, 0] = 1e9  # huge but outside [4, 7)
    logits[0, 5], logits[1, 6] = 1.0, 2.0
    assert sample_restricted(logits, 4, 7).tolist() == [5, 6]
    assert bool(((sample_restricted(logits, 4, 7, temperature=100.0) - 4) < 3).all())


def test_all_minus_inf_still_returns_an_id_in_range():
    logits = torch.full((3, 8), float("-inf"))
    assert sample_restricted(logits, torch.tensor([2, 5, 7]), torch.tensor([4, 6, 8])).tolist() == [2, 5, 7]


def test_temperature_sampling_follows_the_softmax_of_the_range():
    torch.manual_seed(0)
    base = torch.tensor([3.0, 0.0, 1.0, 2.0, 9.0])  # id 4 is outside [0, 4)
    logits = base.expand(40000, 5)
    ids = sample_restricted(logits, 0, 4, temperature=2.0)
    freq = np.bincount(ids.numpy(), minlength=5) / len(ids)
    expected = torch.softmax(base[:4] / 2.0, 0).numpy()
    assert freq[4] == 0
    np.testing.assert_allclose(freq[:4], expected, atol=0.01)


def test_per_row_generators_make_rows_independent_of_each_other():
    logits = torch.zeros(3, 100)
    gens = lambda: [torch.Generator().manual_seed(s) for s in (1, 2, 3)]  # noqa: E731
    a = sample_restricted(logits, 0, 100, temperature=1.0, generators=gens())
    b = sample_restricted(logits[1:], 0, 100, temperature=1.0, generators=gens()[1:])
    assert a[1:].tolist() == b.tolist()


def test_a_rows_draws_do_not_depend_on_how_wide_another_rows_range_is():
    torch.manual_seed(3)
    logits = torch.randn(2, 1200)
    lo, hi = torch.tensor([10, 100]), torch.tensor([17, 1124])  # 7 discrete actions beside 1024 bins
    for parallel in (False, True):
        g_alone, g_batched = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
        for _ in range(20):  # steps: the generator's state after each draw must agree too
            if parallel:  # (B, A, V): row 0 holds two dimensions of its own
                x = logits[:1, None].expand(1, 2, -1)
                alone = sample_restricted(x, lo[0], hi[0], temperature=1.0, generators=[g_alone])
                wide = torch.stack([lo[0].expand(2), lo[1].expand(2)]), torch.stack([hi[0].expand(2), hi[1].expand(2)])
                other = torch.Generator().manual_seed(9)
                both = sample_restricted(torch.cat([x, x]), *wide, temperature=1.0, generators=[g_batched, other])
                assert torch.equal(alone[0], both[0])
            else:
                alone = sample_restricted(logits[:1], lo[:1], hi[:1], temperature=1.0, generators=[g_alone])
                both = sample_restricted(
                    logits, lo, hi, temperature=1.0, generators=[g_batched, torch.Generator().manual_seed(9)]
                )
                assert int(alone[0]) == int(both[0])
        assert torch.equal(g_alone.get_state(), g_batched.get_state())


def test_bad_ranges_and_temperature_are_rejected():
    with pytest.raises(ValueError, match="invalid action token range"):
        sample_restricted(torch.zeros(1, 10), 5, 5)
    with pytest.raises(ValueError, match="invalid action token range"):
        sample_restricted(torch.zeros(1, 10), 0, 11)
    with pytest.raises(ValueError, match="temperature"):
        sample_restricted(torch.zeros(1, 10), 0, 5, temperature=-1.0)


def test_continuous_decodes_pick_median_and_mean_on_marked_rows_only():
    # mass 0.4 on id 0 (a saturated bin), 0.6 spread evenly over ids 5..9: the mode is 0, the median lies in
    # the spread part (cumulative 0.52 at id 5), the mean between the two (4.2)
    p = torch.zeros(2, 12)
    p[:, 0] = 0.4
    p[:, 5:10] = 0.12
    logits = p.clamp_min(1e-12).log()
    cont = torch.tensor([True, False])
    mode = sample_restricted(logits, 0, 12, decode="mode", continuous=cont)
    median = sample_restricted(logits, 0, 12, decode="median", continuous=cont)
    mean = sample_restricted(logits, 0, 12, decode="mean", continuous=cont)
    assert mode.tolist() == [0, 0]
    assert median.tolist() == [5, 0]
    assert mean.tolist() == [4, 0]
    # offsets: the window starts at lo, ids stay inside [lo, hi) even when every logit is -inf
    shifted = torch.cat([torch.full((2, 3), -1e9), logits], 1)
    assert sample_restricted(shifted, 3, 15, decode="median", continuous=cont).tolist() == [8, 3]
    dead = torch.full((1, 8), float("-inf"))
    for decode in ("median", "mean"):
        assert 2 <= int(sample_restricted(dead, 2, 6, decode=decode, continuous=True)) < 6
    # sampling ignores the decode; an unknown decode is refused
    assert sample_restricted(logits, 0, 12, temperature=1.0, decode="median", continuous=cont).shape == (2,)
    with pytest.raises(ValueError, match="decode='middle'"):
        sample_restricted(logits, 0, 12, decode="middle", continuous=cont)

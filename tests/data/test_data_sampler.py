"""MixtureSampler: domain mixing, §2.3 prompts, masks, determinism by (seed, rank, i), formats."""

import json

import gymnasium as gym
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from gato_data_toy_tasks import write_synthetic_task

from gato.data.formats import FORMATS, DataFormat, TaskData, register_format, timestep_boundaries
from gato.data.sampler import MixtureSampler, load_task_sequences
from gato.data.store import Episode, EpisodeWriter, write_card
from gato.tokenizers import constants as C
from gato.tokenizers.sequence import TokenSequence


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("mix")
    write_synthetic_task(root, "a/one", episodes=5, steps=30, seed=1)
    for k in range(3):
        write_synthetic_task(root, f"b/t{k}", episodes=4, steps=60, obs_dim=5, seed=10 + k, discrete=True)
    for k in range(2):
        write_synthetic_task(root, f"c/t{k}", episodes=6, steps=20, obs_dim=2, act_dim=3, seed=20 + k)
    return root


def plans(s, n):
    return [p for i in range(n) for p in s.plan_batch(i)]


def chi2(counts, probs):
    expected = np.asarray(probs) * np.sum(counts)
    return float(np.sum((np.asarray(counts) - expected) ** 2 / expected))


def test_domain_proportions_uniform_and_weighted(data):
    s = MixtureSampler([str(data)], seq_len=128, batch_size=32, seed=0)
    assert s.domains == ["a", "b", "c"]
    ps = plans(s, 100)
    counts = np.bincount([p.domain for p in ps], minlength=3)
    assert chi2(counts, [1 / 3] * 3) < 13.8  # chi-square, 2 dof, p = 0.001
    b_tasks = np.bincount([p.task for p in ps if p.domain == 1])
    assert chi2(b_tasks[b_tasks > 0], [1 / 3] * 3) < 13.8  # tasks uniform within a domain
    w = MixtureSampler([str(data)], seq_len=128, batch_size=32, seed=0, domain_weights={"a": 2, "c": 0})
    counts = np.bincount([p.domain for p in plans(w, 100)], minlength=3)
    assert counts[2] == 0 and chi2(counts[:2], [2 / 3, 1 / 3]) < 10.8
    with pytest.raises(ValueError, match="unknown domain"):
        MixtureSampler([str(data)], batch_size=2, seed=0, domain_weights={"zzz": 1})


def test_prompts_placement_and_windows(data):
    s = MixtureSampler([str(data)], seq_len=256, batch_size=32, seed=3)
    ps = plans(s, 60)
    prompted = [p for p in ps if p.prompt_kind]
    n = len(ps)
    assert abs(len(prompted) / n - 0.25) < 4 * np.sqrt(0.25 * 0.75 / n)
    ends = sum(p.prompt_kind == "end" for p in prompted)
    assert abs(ends / len(prompted) - 0.5) < 4 * np.sqrt(0.25 / len(prompted))
    for p in ps:
        task = s.tasks[p.task]
        seq, bounds = task.sequences[p.episode], task.starts[p.episode]
        assert p.start in bounds and p.length + p.prompt_length <= 256  # windows start at timestep boundaries
        assert p.length == min(256 - p.prompt_length, len(seq) - p.start)
        if p.prompt_kind:
            pseq = task.sequences[p.prompt_episode]
            assert p.prompt_episode != p.episode and 0 < p.prompt_length <= 128
            assert p.prompt_start in task.starts[p.prompt_episode]
            if p.prompt_kind == "end":
                assert p.prompt_start + p.prompt_length == len(pseq)


def test_masks_prompt_tokens_keep_loss(data):
    s = MixtureSampler([str(data)], seq_len=256, batch_size=16, seed=5, prompt_prob=1.0)
    for p in s.plan_batch(0):
        built = s.build(p)
        task = s.tasks[p.task]
        prompt = task.sequences[p.prompt_episode][p.prompt_start : p.prompt_start + p.prompt_length]
        window = task.sequences[p.episode][p.start : p.start + p.length]
        np.testing.assert_array_equal(built.tokens, np.r_[prompt.tokens, window.tokens])
        np.testing.assert_array_equal(built.loss_mask, np.r_[prompt.loss_mask, window.loss_mask])
        assert built.loss_mask[: len(prompt)][prompt.is_action].all()  # prompt actions are still targets
    batch = s.next_batch()
    obs = (batch["kind"] != C.KIND_SEPARATOR) & ~batch["is_action"] & batch["valid"]
    assert not batch["loss_mask"][obs].any()  # observation tokens never have loss
    assert batch["loss_mask"][batch["is_action"]].all()
    assert not batch["loss_mask"][~batch["valid"]].any()
    assert batch["domain"].dtype.is_floating_point is False and batch["domain"].shape == (16,)


def test_batches_are_pure_functions_of_seed_rank_step(data):
    kw = dict(seq_len=128, batch_size=4, seed=7)
    s1, s2 = MixtureSampler([str(data)], **kw), MixtureSampler([str(data)], **kw)
    b = [s1.next_batch() for _ in range(4)]
    state = json.loads(json.dumps(s1.state_dict()))
    assert state["step"] == 4
    s2.load_state_dict(state)
    nxt1, nxt2 = s1.next_batch(), s2.next_batch()
    for k in nxt1:
        assert (nxt1[k] == nxt2[k]).all(), k
    assert (s2.batch(2)["tokens"] == b[2]["tokens"]).all()
    r1 = MixtureSampler([str(data)], rank=1, world_size=2, **kw)
    assert not (r1.batch(0)["tokens"] == b[0]["tokens"]).all()
    with pytest.raises(ValueError, match="seed"):
        MixtureSampler([str(data)], seq_len=128, batch_size=4, seed=8).load_state_dict(state)


def _text_task(root):
    obs = gym.spaces.Dict({"mission": gym.spaces.Text(40), "x": gym.spaces.Box(-1, 1, (2,), np.float32)})
    w = EpisodeWriter(
        root / "g__words", task_id="g/words", domain="g", observation_space=obs, action_space=gym.spaces.Discrete(3)
    )
    rng = np.random.default_rng(0)
    for i in range(4):
        t = 6
        m = [f"pick up the {['red', 'blue'][i % 2]} ball"] * (t + 1)
        w.add(
            Episode(
                {"mission": m, "x": rng.uniform(-1, 1, (t + 1, 2)).astype(np.float32)},
                {"": rng.integers(0, 3, t)},
                np.ones(t),
                True,
                False,
                i,
            )
        )
    w.flush()
    docs = root / "text__docs"
    docs.mkdir()
    pq.write_table(
        pa.table({"doc_id": ["1", "2"], "text": ["to be or not to be", "all the world is a stage"]}),
        docs / "shard-00000.parquet",
    )
    write_card(docs, {"format": "text", "task": "text/docs", "domain": "text"})


def test_text_observations_and_text_format(tmp_path):
    _text_task(tmp_path)
    s = MixtureSampler([str(tmp_path)], seq_len=64, batch_size=8, seed=0, text_vocab_size=4000)
    assert s.domains == ["g", "text"] and s.text_tokenizer is not None and s.text_tokenizer.vocab_size <= 4000
    text = s.tasks[[t.task_id for t in s.tasks].index("text/docs")]
    assert not text.prompts and text.sequences[0].loss_mask.all() and (text.sequences[0].kind == C.KIND_TEXT).all()
    assert s.text_tokenizer.decode(text.sequences[0].tokens).startswith("to be or not to be")
    b = s.next_batch()
    assert b["tokens"].shape == (8, 64)
    spec, seqs = load_task_sequences(tmp_path / "g__words", s.text_tokenizer)
    assert spec.has_text and len(seqs) == 4 and (timestep_boundaries(seqs[0]) >= 0).all()


def test_format_extension_point_and_errors(tmp_path):
    d = tmp_path / "custom__x"
    d.mkdir()
    write_card(d, {"format": "digits", "task": "custom/x", "domain": "custom"})
    with pytest.raises(ValueError, match="format 'digits' has no loader"):
        MixtureSampler([str(tmp_path)], batch_size=2, seed=0)

    def load(task_dir, card, tok):
        seq = TokenSequence.from_tokens(np.arange(50) % 7, kind=C.KIND_DISCRETE, loss=True)
        return TaskData(card["task"], card["domain"], [seq], [None], False)

    register_format("digits", DataFormat(texts=lambda d, c: [], load=load))
    try:
        s = MixtureSampler([str(tmp_path)], seq_len=16, batch_size=2, seed=0)
        assert s.next_batch()["tokens"].shape == (2, 16) and s.domains == ["custom"]
    finally:
        FORMATS.pop("digits")


def test_corrupted_shard_reported_by_sampler(tmp_path):
    d = write_synthetic_task(tmp_path, "a/x", episodes=70, steps=5)
    shard = sorted(p for p in (tmp_path / "a__x").glob("shard-*.parquet"))[0]
    shard.write_bytes(b"PAR1 garbage")
    with pytest.warns(UserWarning, match=shard.name):
        s = MixtureSampler([d], seq_len=32, batch_size=2, seed=0)
    assert [e[1] for e in s.load_errors] == [shard.name] and s.stats()["a/x"]["sequences"] == 6


def test_observation_text_targets_can_be_dropped_keeping_documents_and_actions(tmp_path):
    _text_task(tmp_path)
    on = MixtureSampler([str(tmp_path)], seq_len=64, batch_size=16, seed=0, text_vocab_size=4000)
    off = MixtureSampler(
        [str(tmp_path)], seq_len=64, batch_size=16, seed=0, text_tokenizer=on.text_tokenizer, obs_text_targets=False
    )
    words = [t.task_id for t in on.tasks].index("g/words")
    ep = on.tasks[words].sequences[0]
    obs_text = (ep.kind == C.KIND_TEXT) & (ep.timestep >= 0)
    assert ep.loss_mask[obs_text].all() and obs_text.any()
    for i in range(3):
        a, b = on.batch(i), off.batch(i)
        assert torch_equal(a["tokens"], b["tokens"])
        text = a["kind"] == C.KIND_TEXT
        is_doc = (a["domain"] == on.domains.index("text"))[:, None].expand_as(text)
        assert torch_equal(a["loss_mask"] & ~text, b["loss_mask"] & ~text)  # actions keep their targets
        assert torch_equal(a["loss_mask"] & text & is_doc, b["loss_mask"] & text & is_doc)  # documents too
        assert not (b["loss_mask"] & text & ~is_doc).any() and (a["loss_mask"] & text & ~is_doc).any()
    assert on.tasks[words].sequences[0].loss_mask[obs_text].all()  # the stored episode is untouched


def torch_equal(a, b) -> bool:
    return bool((a == b).all())


def test_packing_fills_short_windows_with_the_following_whole_episodes(data):
    # episodes of domain "c" are 20 steps x (2 + 1 + 3) = 120 tokens, "a" 30 x 6 = 180: a 1024 window holds
    # several; unpacked they are padded, packed the window is full and its tail is the next episodes in order
    kw = dict(seq_len=1024, batch_size=16, seed=7)
    loose = MixtureSampler([str(data)], **kw).next_batch()
    packed_s = MixtureSampler([str(data)], pack=True, **kw)
    assert (~loose["valid"]).float().mean() > 0.5
    for p in packed_s.plan_batch(0):
        task = packed_s.tasks[p.task]
        n_eps = len(task.sequences)
        assert p.prompt_length + p.length + sum(n for _, n in p.packed) == 1024  # no room left
        assert [j for j, _ in p.packed] == [(p.episode + 1 + k) % n_eps for k in range(len(p.packed))]
        assert all(n == len(task.sequences[j]) for j, n in p.packed[:-1])  # whole episodes but the last
        built = packed_s.build(p)
        tail = TokenSequence.concat([task.sequences[j][:n] for j, n in p.packed])
        np.testing.assert_array_equal(built.tokens[-len(tail) :], tail.tokens)
        np.testing.assert_array_equal(built.loss_mask[-len(tail) :], tail.loss_mask)
    batch = packed_s.next_batch()
    assert bool(batch["valid"].all())
    assert batch["loss_mask"][batch["is_action"]].all()  # packed episodes' actions are targets
    # a window that its episode fills alone takes nothing more; windows start at any boundary of their episode
    small = MixtureSampler([str(data)], seq_len=64, batch_size=64, seed=7, pack=True, prompt_prob=0.0)
    starts_near_end = 0
    for p in small.plan_batch(0):
        task = small.tasks[p.task]
        n = len(task.sequences[p.episode])
        assert p.start in set(task.starts[p.episode].tolist())
        assert bool(p.packed) == (n - p.start < 64)
        starts_near_end += n - p.start < 64
    assert starts_near_end > 0


def one_domain(data, domain, **kw):
    """A sampler of 64 unprompted windows a batch from one of the fixture's domains."""
    weights = {d: float(d == domain) for d in ("a", "b", "c")}
    return MixtureSampler([str(data)], batch_size=64, prompt_prob=0.0, domain_weights=weights, **kw)


def test_packing_covers_the_first_timesteps_as_often_as_the_rest(data):
    # how often each timestep of domain "a" (5 episodes x 30 steps of 6 tokens) appears in a 120-token window:
    # unpacked, the first and last steps are rare; packed (a ring of episodes) every step about equally
    def coverage(pack):
        s = one_domain(data, "a", seq_len=120, seed=1, pack=pack)
        hits = np.zeros(30)
        for i in range(40):
            for p in s.plan_batch(i):
                pieces = [(p.start, p.length)] + [(0, n) for _, n in p.packed]
                for start, length in pieces:
                    t0, t1 = start // 6, -(-(start + length) // 6)
                    hits[t0:t1] += 1
        return hits / hits.mean()

    loose, packed = coverage(False), coverage(True)
    assert loose[0] < 0.2 and loose[15] > 1.2
    assert 0.7 < packed.min() and packed.max() < 1.3


def test_early_windows_start_at_the_first_timesteps_with_their_probability(data):
    # domain "b": episodes of 60-90 steps of 7 tokens (5 discrete observations, separator, action)
    def starts(q, steps=8, pack=True):
        s = one_domain(data, "b", seq_len=70, seed=3, pack=pack, early_windows=q, early_steps=steps)
        return np.asarray([p.start // 7 for p in plans(s, 20)])

    uniform, early = starts(0.0), starts(0.5)
    longest = max(len(b) for t in MixtureSampler([str(data)], seq_len=70, batch_size=1, seed=0).tasks for b in t.starts)
    assert np.mean(uniform < 8) < 0.15 and uniform.max() > 50  # uniform over each episode's boundaries
    assert abs(np.mean(early < 8) - (0.5 + 0.5 * np.mean(uniform < 8))) < 0.05
    assert early.max() > 50  # the other half still starts anywhere
    assert np.mean(starts(1.0, pack=False) < 8) == 1.0  # unpacked windows too
    # episodes no longer than early_steps are unaffected
    assert np.all(starts(1.0, steps=longest) == starts(1.0, steps=10 * longest))
    # q = 0 draws nothing extra: the default's windows are the ones drawn before early windows existed (pinned)
    golden = {
        True: [(4, 0, 30), (5, 4, 30), (1, 3, 413), (0, 4, 162), (0, 2, 156), (1, 3, 287), (2, 3, 119), (0, 2, 210)],
        False: [(4, 0, 18), (5, 4, 18), (1, 3, 357), (0, 4, 120), (0, 2, 114), (1, 3, 252), (2, 3, 105), (0, 2, 150)],
    }
    for pack, want in golden.items():
        s = MixtureSampler([str(data)], seq_len=70, batch_size=8, seed=5, pack=pack)
        assert [(p.task, p.episode, p.start) for p in s.plan_batch(0)] == want
    for bad in (dict(early_windows=-0.1), dict(early_windows=1.5), dict(early_steps=0)):
        with pytest.raises(ValueError, match="early_windows"):
            MixtureSampler([str(data)], seq_len=70, batch_size=8, seed=0, **bad)


def test_packing_leaves_text_streams_alone(tmp_path):
    _text_task(tmp_path)
    s = MixtureSampler([str(tmp_path)], seq_len=64, batch_size=8, seed=0, pack=True)
    text = [t.task_id for t in s.tasks].index("text/docs")
    for i in range(5):
        assert all(not p.packed for p in s.plan_batch(i) if p.task == text)


def test_summary_only_windows_hold_seq_len_kept_tokens_and_whole_observations(data):
    # a summary_only model keeps all but discrete and continuous observation tokens: its windows are measured in
    # those, so a window holds seq_len of them plus every observation token of its timesteps
    kw = dict(seq_len=96, batch_size=24, seed=5, pack=True)
    s = MixtureSampler([str(data)], summary_only=True, **kw)
    plain = MixtureSampler([str(data)], **kw).next_batch()
    batch = s.next_batch()
    obs = ((batch["kind"] == C.KIND_DISCRETE) | (batch["kind"] == C.KIND_CONTINUOUS)) & ~batch["is_action"]
    kept = (batch["valid"] & ~obs).sum(1)
    assert bool((kept == 96).all())  # packing fills every window to seq_len kept tokens
    assert batch["tokens"].shape[1] > 96 and plain["tokens"].shape[1] == 96  # observation tokens come on top
    assert int(batch["loss_mask"].sum()) > 1.5 * int(plain["loss_mask"].sum())  # more action targets a window
    unprompted = MixtureSampler([str(data)], summary_only=True, prompt_prob=0.0, **kw)
    for p in unprompted.plan_batch(0):
        built = unprompted.build(p)
        whole = unprompted.tasks[p.task].sequences[p.episode]
        t0 = built.timestep[0]
        assert len(built) > p.length  # its observation tokens come on top of the kept ones
        # it starts at the first token of a timestep and ends on a kept token (an action), not mid-observation
        n0 = int(np.argmax(built.timestep != t0))  # the first timestep's tokens (a packed episode may repeat t0)
        assert np.array_equal(built.tokens[:n0], whole.tokens[whole.timestep == t0])
        assert built.is_action[-1]
    # the plain sampler's batches are unchanged by the option's existence (bit for bit)
    again = MixtureSampler([str(data)], summary_only=False, **kw).next_batch()
    assert all(torch_equal(plain[k], again[k]) for k in ("tokens", "loss_mask", "obs_pos"))

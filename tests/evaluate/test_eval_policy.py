"""GatoPolicy (§2.4, appendix G): KV-cache logits equal full recomputes, across window overflow and resets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gato.evaluate.context import action_sequence
from gato.evaluate.policy import BatchedPolicy, GatoPolicy, TaskContext
from gato.evaluate.reference import RecomputePolicy
from gato.tokenizers.sequence import TokenSequence, collate
from gato.tokenizers.spec import TimestepSpec

OBS = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)


def _demo(spec, steps, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(steps, *OBS.shape)).astype(np.float32)
    return spec.tokenize_episode(obs, rng.uniform(-1, 1, (steps, *ACT.shape)).astype(np.float32))


def traced(cls):
    """``cls`` recording ``(row, window, logits)`` in ``.trace`` for every sampled token, ``window`` being the
    context that predicts it: ``logits`` (V,) are those of its last token, or with parallel sampling (A, V) those
    predicting its last A tokens (the placeholders)."""

    class Traced(cls):
        def __init__(self, *args, **kwargs):
            self.trace = []
            super().__init__(*args, **kwargs)

        def _append_observations(self, rows, obs):
            self._obs, self._acts = obs, {r: [] for r in rows}
            return super()._append_observations(rows, obs)

        def _sample(self, rows, dims, logits):
            ids = super()._sample(rows, dims, logits)
            if self.parallel:  # one call per row, for all of its action tokens
                r = rows[0]
                self.trace.append((r, TokenSequence.concat([self.window(r), self._obs[r]]), logits.clone()))
                return ids
            for i, r in enumerate(rows):
                prefix = action_sequence(self.tasks[self.rows[r].task].spec, self._acts[r])
                self.trace.append((r, TokenSequence.concat([self.window(r), self._obs[r], prefix]), logits[i].clone()))
                self._acts[r].append(int(ids[i]))
            return ids

    return Traced


@torch.no_grad()
def _reference(model, policy, parallel=False):
    """Largest |cached - recomputed| logit over every sampled token of a policy's trace (the policy
    projects onto action ids ``[vocab_lo, vocab_hi)`` only)."""
    worst, a, b = 0.0, policy.vocab_lo, policy.vocab_hi
    for _, window, logits in policy.trace:
        batch = collate([window], len(window), train=False)
        if parallel:
            n_act = logits.shape[0]
            batch["loss_mask"] = torch.zeros_like(batch["valid"])
            batch["loss_mask"][0, -n_act:] = True
            ref = model(batch, logits="targets").logits[:, a:b]
        else:
            ref = model(batch, logits="last").logits[0, a:b]
        worst = max(worst, float((ref - logits).abs().max()))
    return worst


def _run(policy, steps, rng, reset_at=()):
    out = []
    for t in range(steps):
        if t in reset_at:
            policy.reset([1])
        out.append(policy.select_action([rng.normal(size=4).astype(np.float32) for _ in range(policy.batch_size)]))
        for r in range(policy.batch_size):
            w = policy.window(r)
            assert policy._size(w) <= policy.max_context  # the tokens the transformer sees of it
            np.testing.assert_array_equal(
                w.tokens[: len(policy.tasks["task"].prompt)], policy.tasks["task"].prompt.tokens
            )
    return out


def test_cached_logits_equal_full_recompute_across_overflow_and_reset(debug_model):
    spec = TimestepSpec(OBS, ACT)  # 4 obs + '|' + 3 actions = 8 tokens per step
    policy = traced(GatoPolicy)(debug_model, spec, prompt=_demo(spec, 5), batch_size=3, max_context=72)
    _run(policy, 25, np.random.default_rng(0), reset_at=(9, 17))
    assert policy.stats["prefills"] >= 3  # the window overflowed and was re-prefilled several times
    assert policy.stats["prompt_installs"] >= 2  # resets reused the cached prompt
    assert len(policy.trace) == 25 * 3 * 3
    assert _reference(debug_model, policy) < 1e-4


def test_cache_and_no_cache_policies_act_identically(debug_model):
    spec = TimestepSpec(OBS, ACT)
    acts = {}
    for use_cache in (True, False):
        p = traced(GatoPolicy if use_cache else RecomputePolicy)(
            debug_model, spec, prompt=_demo(spec, 3), max_context=64, temperature=1.0, seed=5
        )
        rng = np.random.default_rng(1)
        acts[use_cache] = [p.act(rng.normal(size=4).astype(np.float32)) for _ in range(20)]
        acts[f"trace{use_cache}"] = p.trace
    np.testing.assert_array_equal(np.stack(acts[True]), np.stack(acts[False]))
    diffs = [float((a[2] - b[2]).abs().max()) for a, b in zip(acts["traceTrue"], acts["traceFalse"])]
    assert max(diffs) < 1e-4


def test_parallel_action_sampling_matches_autoregressive_on_a_zero_action_model(zero_action_model):
    spec = TimestepSpec(OBS, ACT)
    runs = {}
    for parallel in (False, True):
        p = traced(GatoPolicy)(
            zero_action_model, spec, prompt=_demo(spec, 4), batch_size=2, max_context=70, parallel_actions=parallel
        )
        runs[parallel] = (_run(p, 15, np.random.default_rng(2)), p)
    np.testing.assert_allclose(
        np.stack([np.stack(a) for a in runs[True][0]]), np.stack([np.stack(a) for a in runs[False][0]])
    )
    par = runs[True][1]
    steps = par.stats["forwards"] - par.stats["prefill_forwards"]
    assert steps == 15  # one forward per step, besides the prompt's and the re-prefills'
    auto = runs[False][1].stats
    assert auto["forwards"] - auto["prefill_forwards"] == 15 * 3  # autoregressive: one per action token
    assert par.stats["prefills"] >= 2
    assert _reference(zero_action_model, par, parallel=True) < 1e-4


def test_parallel_actions_need_a_zero_action_model(debug_model):
    with pytest.raises(ValueError, match="zero_action_inputs"):
        GatoPolicy(debug_model, TimestepSpec(OBS, ACT), parallel_actions=True)


def test_a_model_keeping_continuous_action_inputs(debug_model):
    """config.zero_continuous_actions=False: the cache stays exact, and parallel sampling serves discrete actions."""
    from gato.model import GatoModel, get_preset

    torch.manual_seed(2)
    model = GatoModel(get_preset("debug", zero_action_inputs=True, zero_continuous_actions=False)).eval()
    spec = TimestepSpec(OBS, ACT)
    acts = {}
    for use_cache in (True, False):
        p = (GatoPolicy if use_cache else RecomputePolicy)(
            model, spec, prompt=_demo(spec, 3), max_context=64, temperature=1.0, seed=5
        )
        rng = np.random.default_rng(1)
        acts[use_cache] = [p.act(rng.normal(size=4).astype(np.float32)) for _ in range(12)]
    np.testing.assert_array_equal(np.stack(acts[True]), np.stack(acts[False]))
    with pytest.raises(ValueError, match="their actions are continuous.*autoregressive"):
        GatoPolicy(model, spec, parallel_actions=True)
    GatoPolicy(model, TimestepSpec(OBS, gym.spaces.Discrete(3)), parallel_actions=True)  # discrete: allowed


def test_rows_of_different_tasks_and_text_lengths_share_one_cache(debug_model):
    from gato.tokenizers.text import TextTokenizer

    words = "go to the red ball pick up a blue key open door green box purple grey yellow".split()
    tok = TextTokenizer.train([" ".join(words[i:] + words[:i]) for i in range(len(words))], vocab_size=40)
    text_obs = gym.spaces.Dict({"mission": gym.spaces.Text(64), "image": gym.spaces.Box(0, 10, (3, 3, 3), np.uint8)})
    specs = {"text": TimestepSpec(text_obs, gym.spaces.Discrete(7)), "box": TimestepSpec(OBS, ACT)}
    ctx = {"text": TaskContext(specs["text"], None, tok), "box": TaskContext(specs["box"], _demo(specs["box"], 2))}
    policy = traced(BatchedPolicy)(debug_model, ctx, batch_size=3, max_context=90)
    policy.reset([0, 2], "text")
    policy.reset([1], "box")
    rng = np.random.default_rng(3)
    for t in range(14):
        obs = {}
        for r in range(3):
            if policy.rows[r].task == "text":
                obs[r] = {
                    "mission": " ".join(rng.choice(words, size=rng.integers(1, 6))),
                    "image": text_obs["image"].sample(),
                }
            else:
                obs[r] = rng.normal(size=4).astype(np.float32)
        acts = policy.step(obs)
        assert specs["text"].action_space.contains(acts[0]) and ACT.contains(acts[1])
        if t == 6:
            policy.release([2])  # row 2 goes idle, then starts an episode of the other task
            policy.reset([2], "box")
    assert policy.stats["cuts"] >= 2 and policy.stats["prompt_installs"] >= 1
    assert policy.stats["compactions"] >= 1  # padding slots of the shorter rows were freed
    assert _reference(debug_model, policy) < 1e-4


ranges = st.integers(1, 6)
action_spaces = st.one_of(
    st.builds(lambda n, s: gym.spaces.Discrete(n, start=s), st.integers(1, 9), st.integers(-3, 3)),
    st.builds(lambda v: gym.spaces.MultiDiscrete(v), st.lists(st.integers(1, 12), min_size=1, max_size=3)),
    st.builds(
        lambda lo, w, n: gym.spaces.Box(lo, lo + w, (n,), np.float32), st.floats(-5, 5), st.floats(0.1, 10), ranges
    ),
    st.builds(lambda n: gym.spaces.MultiBinary(n), ranges),
)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(st.sampled_from("abc"), action_spaces, min_size=1, max_size=2), st.booleans())
def test_decoded_actions_lie_in_the_action_space(debug_model, fields, greedy):
    space = gym.spaces.Dict(fields) if len(fields) > 1 else next(iter(fields.values()))
    spec = TimestepSpec(OBS, space)
    policy = GatoPolicy(debug_model, spec, batch_size=2, max_context=64, temperature=0.0 if greedy else 3.0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        for a in policy.select_action([rng.normal(size=4).astype(np.float32) for _ in range(2)]):
            assert space.contains(a), (space, a)


def test_batched_observations_give_batched_actions(debug_model):
    spec = TimestepSpec(OBS, gym.spaces.Dict({"d": gym.spaces.Discrete(3), "c": ACT}))
    policy = GatoPolicy(debug_model, spec, batch_size=4)
    out = policy.select_action(np.zeros((4, 4), np.float32))
    assert out["d"].shape == (4,) and out["c"].shape == (4, 3)
    with pytest.raises(ValueError, match="batch_size=1"):
        policy.act(np.zeros(4, np.float32))


@pytest.mark.parametrize("history", [0, 2])
def test_history_steps_keeps_the_prompt_and_the_last_timesteps_and_stays_exact(debug_model, history):
    spec = TimestepSpec(OBS, ACT)  # 8 tokens per step
    prompt = _demo(spec, 3)
    policy = traced(GatoPolicy)(debug_model, spec, prompt=prompt, batch_size=2, max_context=72, history_steps=history)
    rng = np.random.default_rng(3)
    for t in range(12):
        if t == 6:
            policy.reset([1])
        policy.select_action([rng.normal(size=4).astype(np.float32) for _ in range(2)])
        for r in range(2):
            before = t if r == 0 or t < 6 else t - 6  # the episode's timesteps before this one
            assert len(policy.window(r)) == len(prompt) + 8 * (min(history, before) + 1)  # kept + this one
            np.testing.assert_array_equal(policy.window(r).tokens[: len(prompt)], prompt.tokens)
    assert _reference(debug_model, policy) < 1e-4  # cache = recompute on the shortened windows
    ref = RecomputePolicy(debug_model, spec, prompt=prompt, max_context=72, history_steps=history)
    cached = GatoPolicy(debug_model, spec, prompt=prompt, max_context=72, history_steps=history)
    obs = [np.random.default_rng(9).normal(size=4).astype(np.float32) for _ in range(10)]
    np.testing.assert_array_equal(np.stack([ref.act(o) for o in obs]), np.stack([cached.act(o) for o in obs]))
    with pytest.raises(ValueError, match="history_steps=-1"):
        GatoPolicy(debug_model, spec, prompt=prompt, max_context=72, history_steps=-1)


def test_each_task_keeps_its_own_history(debug_model):
    from gato.evaluate.context import TaskContext
    from gato.evaluate.policy import BatchedPolicy

    spec = TimestepSpec(OBS, ACT)
    tasks = {"short": TaskContext(spec, history_steps=1), "long": TaskContext(spec)}
    policy = BatchedPolicy(debug_model, tasks, batch_size=2, max_context=200)
    policy.reset([0], "short")
    policy.reset([1], "long")
    for _ in range(4):
        policy.step({0: np.zeros(4, np.float32), 1: np.zeros(4, np.float32)})
    assert (len(policy.window(0)), len(policy.window(1))) == (8 * 2, 8 * 4)


def test_without_a_history_limit_the_window_keeps_every_timestep_that_fits(debug_model):
    spec = TimestepSpec(OBS, ACT)
    policy = GatoPolicy(debug_model, spec, prompt=_demo(spec, 3), max_context=200)
    for _ in range(5):
        policy.act(np.zeros(4, np.float32))
    assert len(policy.window(0)) == 24 + 8 * 5 and policy.stats["cuts"] == 0


def test_prompt_plus_one_step_must_fit(debug_model):
    spec = TimestepSpec(OBS, ACT)
    with pytest.raises(ValueError, match="no room"):
        GatoPolicy(debug_model, spec, prompt=_demo(spec, 8), max_context=64)
    policy = GatoPolicy(debug_model, spec, prompt=_demo(spec, 7), max_context=60)
    with pytest.raises(ValueError, match="exceed max_context"):
        policy.act(np.zeros(4, np.float32))


def test_a_rows_window_does_not_depend_on_the_batch(debug_model):
    """A row is cut only by its own sizes: beside rows with longer steps it keeps the same windows (and
    acts the same) as alone, and only the rows that overflow are re-prefilled."""
    long_obs = gym.spaces.Box(-np.inf, np.inf, (20,), np.float32)  # 20 + 1 + 3 = 24 tokens per step
    specs = {"box": TimestepSpec(OBS, ACT), "long": TimestepSpec(long_obs, ACT)}
    ctx = {k: TaskContext(s, None) for k, s in specs.items()}
    alone = BatchedPolicy(debug_model, ctx, batch_size=1, max_context=64)
    mixed = traced(BatchedPolicy)(debug_model, ctx, batch_size=3, max_context=64)
    alone.reset([0], "box")
    mixed.reset([0], "box")
    mixed.reset([1, 2], "long")
    rng = np.random.default_rng(4)
    for _ in range(20):
        box = rng.normal(size=4).astype(np.float32)
        a = alone.step({0: box})[0]
        m = mixed.step({0: box, 1: rng.normal(size=20).astype(np.float32), 2: rng.normal(size=20).astype(np.float32)})
        np.testing.assert_array_equal(a, m[0])
        np.testing.assert_array_equal(alone.window(0).tokens, mixed.window(0).tokens)
    assert alone.stats["cuts"] == 3  # 8-token steps: at step 8 (64 + 7 > 64 tokens), then every 5 steps
    assert mixed.stats["cuts"] > alone.stats["cuts"] and mixed.stats["compactions"] >= 1
    assert _reference(debug_model, mixed) < 1e-4


def test_near_full_steps_beside_long_actions_fit_the_cache(debug_model):
    """A 63-token step (1 action) beside a row with 8 action tokens and a released row that held a full
    window: the cache (2 x max_context + the longest action) never overflows, and released rows hold no keys."""
    box = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
    wide = gym.spaces.Box(-np.inf, np.inf, (62,), np.float32)
    ctx = {
        "A": TaskContext(TimestepSpec(box, gym.spaces.Box(-1, 1, (8,), np.float32))),
        "C": TaskContext(TimestepSpec(wide, gym.spaces.Discrete(3))),
    }
    p = traced(BatchedPolicy)(debug_model, ctx, batch_size=3, max_context=64)
    p.reset([0, 2], "A")
    p.reset([1], "C")
    for _ in range(5):
        p.step({0: np.zeros(4, np.float32), 1: np.zeros(62, np.float32)})
    p.release([0])
    assert len(p.owner) == 2 and not p.cache.key_valid[2:, : p.cache.length].any()  # rows in use first
    for _ in range(3):
        p.step({1: np.zeros(62, np.float32), 2: np.zeros(4, np.float32)})
    assert p.cache.active_rows == 2  # the released row takes no part in the forwards
    assert p.step({}) == {}
    assert _reference(debug_model, p) < 1e-4


def test_every_policy_resets_with_one_signature(debug_model):
    """``reset(rows=None, task=None, seeds=None)``: all rows and the only task by default, named otherwise."""
    spec = TimestepSpec(OBS, ACT)
    one = GatoPolicy(debug_model, spec, batch_size=2, max_context=64, temperature=1.0)
    one.reset([1], GatoPolicy.TASK, seeds=[7])
    two = BatchedPolicy(
        debug_model, {"a": TaskContext(spec), "b": TaskContext(spec)}, batch_size=2, max_context=64, temperature=1.0
    )
    two.reset(None, "b", seeds=[3, 7])
    obs = np.zeros(4, np.float32)
    np.testing.assert_array_equal(one.step({1: obs})[1], two.step({1: obs})[1])  # same seed, same sample
    with pytest.raises(ValueError, match="name the task"):
        two.reset([0])


def test_auto_precision_resolves_on_the_models_device(debug_model, monkeypatch):
    import gato.utils.precision as precision_mod

    spec = TimestepSpec(OBS, ACT)
    for flags, want in ((frozenset({"avx2"}), "fp32"), (frozenset({"avx2", "amx_bf16"}), "bf16")):
        monkeypatch.setattr(precision_mod, "read_cpu_info", lambda flags=flags: ("CPU", flags))
        policy = GatoPolicy(debug_model, spec, max_context=64, precision="auto")
        assert policy.precision == want and (policy._cache_dtype is torch.bfloat16) == (want == "bf16")
    assert GatoPolicy(debug_model, spec, max_context=64).precision == "fp32"  # the library default: exact
    with pytest.raises(ValueError, match="must be 'auto', 'fp32' or 'bf16'"):
        GatoPolicy(debug_model, spec, max_context=64, precision="fp16")


def test_cached_logits_equal_full_recompute_with_the_cpu_presets_embedding():
    # the timestep summary sums a timestep's observation at its separator, so it is exact only because the
    # policy appends a timestep's observation and its '|' in one forward (and prompts hold whole timesteps)
    from gato.model import GatoModel, get_preset

    torch.manual_seed(0)
    model = GatoModel(get_preset("debug", value_embedding=True, observation_lookup=False, timestep_summary=True))
    for table in (model.embed.value_dir, model.embed.step_dir, model.embed.step_grid):
        table.weight.data.normal_()
    model.eval()
    spec = TimestepSpec(OBS, ACT)
    policy = traced(GatoPolicy)(model, spec, prompt=_demo(spec, 5), batch_size=3, max_context=72)
    _run(policy, 25, np.random.default_rng(0), reset_at=(9, 17))
    assert policy.stats["prefills"] >= 3
    assert _reference(model, policy) < 1e-4


@pytest.mark.parametrize("parallel", [False, True])
def test_cached_logits_equal_full_recompute_with_summary_only(parallel):
    # summary_only drops observation tokens before the trunk: the cache then holds fewer tokens than the policy's
    # window counts (a prompt's keys, re-prefills after cuts), and every step's logits must still be a recompute's
    from gato.model import GatoModel, get_preset

    torch.manual_seed(0)
    flags = dict(value_embedding=True, observation_lookup=False, timestep_summary=True, summary_only=True)
    model = GatoModel(get_preset("debug", zero_action_inputs=parallel, **flags))
    for table in (model.embed.value_dir, model.embed.step_dir, model.embed.step_grid):
        table.weight.data.normal_()
    model.eval()
    spec = TimestepSpec(OBS, ACT)
    policy = traced(GatoPolicy)(
        model, spec, prompt=_demo(spec, 5), batch_size=3, max_context=72, parallel_actions=parallel
    )
    _run(policy, 25, np.random.default_rng(0), reset_at=(9, 17))
    assert policy.stats["prefills"] >= 3
    assert _reference(model, policy, parallel=parallel) < 1e-4

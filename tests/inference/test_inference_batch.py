"""Deployment batches (:mod:`gato.inference.batch`) and the direction of imports: ``gato.inference`` sits below
``gato.evaluate`` and ``gato.vl``, which share its helpers instead of importing each other for them."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import torch

from gato.inference.batch import left_padded_batch, token_batch
from gato.tokenizers import constants as C

SRC = Path(__file__).resolve().parents[2] / "src" / "gato"


def test_token_batch_of_actions_and_of_text():
    tokens, valid = torch.tensor([5, 7]), torch.tensor([True, False])
    acts = token_batch(tokens, valid, torch.tensor([C.KIND_DISCRETE, C.KIND_DISCRETE]))
    text = token_batch(tokens, valid, torch.full((2,), C.KIND_TEXT), is_action=False)
    for b in (acts, text):
        assert b["tokens"].tolist() == [[5], [7]] and b["valid"].tolist() == [[True], [False]]
        assert (b["obs_pos"] == C.SHARED_POSITION).all() and not b["is_image"].any() and b["patches"].shape[0] == 0
    assert acts["is_action"].all() and not text["is_action"].any()
    assert (text["kind"] == C.KIND_TEXT).all()


def test_old_names_are_the_shared_helpers():
    import gato.evaluate.context as ctx
    import gato.evaluate.suite as suite
    import gato.inference.checkpoint as ckpt
    import gato.vl.generate as gen

    assert ctx.left_padded_batch is left_padded_batch and ctx.token_batch is token_batch
    assert suite.resolve_checkpoint is ckpt.resolve_checkpoint
    assert suite.default_max_context is ckpt.default_max_context
    assert gen.DEFAULT_MAX_CONTEXT == ckpt.DEFAULT_MAX_CONTEXT


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, at module level or inside functions."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_imports_flow_one_way_evaluate_then_vl_then_inference():
    for f in (SRC / "inference").glob("*.py"):
        up = {m for m in _imports(f) if m.startswith(("gato.evaluate", "gato.vl"))}
        assert not up, f"{f.name} imports {up}"
    for f in (SRC / "vl").glob("*.py"):
        bad = {m for m in _imports(f) if m.startswith("gato.evaluate")}
        assert not bad, f"vl/{f.name} imports {bad}"


def test_vl_evaluation_loads_without_the_evaluate_package():
    code = (
        "import sys, gato.vl.evaluate, gato.vl.generate; "
        "assert not [m for m in sys.modules if m.startswith('gato.evaluate')]"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_left_padded_batch_puts_every_rows_last_token_in_the_last_column():
    from gato.tokenizers.sequence import TokenSequence

    rows = [TokenSequence.from_tokens([1, 2, 3], kind=C.KIND_TEXT), None, TokenSequence.from_tokens([4], kind=0)]
    b = left_padded_batch(rows, targets=[1, 0, 1])
    assert b["tokens"][:, -1].tolist() == [3, 0, 4]
    assert b["valid"].tolist() == [[True] * 3, [False] * 3, [False, False, True]]
    assert b["loss_mask"].tolist() == [[False, False, True], [False] * 3, [False, False, True]]


def test_left_padded_batch_equals_padding_sequences_then_collate():
    """Rows written in place give the batch that concatenating padding sequences and collating gives, images
    (patches re-based across rows) included."""
    import numpy as np

    from gato.inference.batch import padding
    from gato.tokenizers.sequence import TokenSequence, collate
    from gato.tokenizers.spec import TimestepSpec

    rng = np.random.default_rng(0)
    import gymnasium as gym

    spec = TimestepSpec(
        gym.spaces.Dict({"img": gym.spaces.Box(0, 255, (32, 16, 3), np.uint8), "x": gym.spaces.Box(-1, 1, (3,))}),
        gym.spaces.Discrete(3),
    )
    obs = {"img": rng.integers(0, 256, (2, 32, 16, 3)).astype(np.uint8), "x": rng.normal(size=(2, 3))}
    img_seq = spec.tokenize_episode(obs, np.array([1, 2]))
    rows = [img_seq[3:], None, TokenSequence.from_tokens([4, 5], kind=C.KIND_DISCRETE, obs_pos=[0, 1]), img_seq]
    got = left_padded_batch(rows)
    t = max(len(r) for r in rows if r is not None)
    lens = [len(r) if r is not None else 0 for r in rows]
    ref = collate(
        [TokenSequence.concat([padding(t - n), r]) if n else padding(t) for r, n in zip(rows, lens)], t, train=False
    )
    ref["valid"] = torch.arange(t)[None, :] >= torch.tensor([t - n for n in lens])[:, None]
    assert got.keys() == ref.keys() and got["patches"].shape[0] == 6  # 2 + 4 patches
    for k in ref:
        assert torch.equal(got[k], ref[k]), k

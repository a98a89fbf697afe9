"""``bench/attention_backends.py``: the kernels it times compute the same attention, and it reports each."""

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from attention_backends import KERNELS, attention, main  # noqa: E402


def test_every_kernel_computes_the_same_causal_attention_and_gradients():
    torch.manual_seed(0)
    q, k, v = (torch.randn(2, 3, 17, 8, requires_grad=True) for _ in range(3))
    outs, grads = [], []
    for name in KERNELS:
        y = attention(name, q, k, v)
        (gq,) = torch.autograd.grad(y.square().sum(), q)
        outs.append(y.detach())
        grads.append(gq)
    for y, g in zip(outs[1:], grads[1:]):
        torch.testing.assert_close(y, outs[0], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(g, grads[0], atol=1e-4, rtol=1e-4)
    # causal: the first token attends to itself only
    torch.testing.assert_close(outs[0][:, :, 0], v.detach()[:, :, 0], atol=1e-6, rtol=1e-6)


def test_the_report_names_each_kernel_and_the_machine(capsys):
    out = main(["--batch", "1", "--heads", "1", "--seq-len", "16", "--head-dim", "8", "--iters", "1", "--threads", "1"])
    assert set(out["ms_per_fwd_bwd"]) == set(KERNELS) and out["ratio_to_fastest"][out["fastest"]] == 1.0
    assert out["precision"] in ("fp32", "bf16") and "cpu_count" in out["machine"]
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith('{"bench": "attention_backends"')
    with pytest.raises(SystemExit, match="--seq-len 0"):
        main(["--seq-len", "0"])

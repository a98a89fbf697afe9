"""``config.loss_per_sequence``: every sequence weighs one in the objective, whatever its number of targets."""

import pytest
import torch
from gato_synthetic import SyntheticSampler

from gato.model import GatoModel, get_preset


def _pair():
    torch.manual_seed(0)
    literal = GatoModel(get_preset("debug", stochastic_depth=0.0)).eval()
    per_seq = GatoModel(literal.config.replace(loss_per_sequence=True)).eval()
    per_seq.load_state_dict(literal.state_dict())
    return literal, per_seq


def _batch(seed=2):
    batch = SyntheticSampler(seq_len=64, batch_size=4, seed=seed).batch_at(0)
    mask = batch["loss_mask"].clone()
    mask[0, 40:] = False  # sequences with very different numbers of targets
    mask[2] = False  # and one without any
    return {**batch, "loss_mask": mask}


def test_objective_is_the_mean_over_sequences_of_each_ones_mean_target_loss():
    literal, per_seq = _pair()
    batch = _batch()
    a, b = literal(batch), per_seq(batch)
    torch.testing.assert_close(a.token_loss, b.token_loss)  # same logits, same per-target cross-entropy
    rows = b.target_index[:, 0]
    counts = torch.bincount(rows, minlength=4)
    assert counts[2] == 0 and len(set(counts[counts > 0].tolist())) > 1
    means = [b.token_loss[rows == r].mean() for r in range(4) if counts[r]]
    torch.testing.assert_close(b.loss.detach(), torch.stack(means).mean())
    assert b.loss_weight == 3.0 and a.loss_weight == float(a.num_targets)
    torch.testing.assert_close(a.loss.detach(), a.token_loss.mean())
    # the per-target figures (logged losses, evaluation perplexity) do not change
    torch.testing.assert_close(b.loss_sum, a.loss_sum)
    assert b.num_targets == a.num_targets
    assert not torch.allclose(a.loss, b.loss)


def test_gradient_weighs_a_short_sequences_targets_more():
    literal, per_seq = _pair()
    batch = _batch()
    grads = []
    for m in (literal, per_seq):
        m.zero_grad()
        m(batch).loss.backward()
        grads.append(torch.cat([p.grad.flatten() for p in m.parameters() if p.grad is not None]))
    assert not torch.allclose(grads[0], grads[1])
    # one sequence alone: both objectives are its mean target loss
    one = SyntheticSampler(seq_len=64, batch_size=1, seed=5).batch_at(0)
    torch.testing.assert_close(literal(one).loss, per_seq(one).loss)


def test_a_config_without_the_field_reads_as_the_literal_loss(tmp_path):
    import json

    literal, _ = _pair()
    literal.config.save(tmp_path)
    raw = json.loads((tmp_path / "config.json").read_text())
    raw.pop("loss_per_sequence")
    (tmp_path / "config.json").write_text(json.dumps(raw))
    from gato.model import GatoConfig

    assert GatoConfig.load(tmp_path / "config.json").loss_per_sequence is False


@pytest.mark.parametrize("flag, want", [(["--loss-per-sequence"], True), ([], False)])
def test_train_flag_sets_the_field(flag, want):
    import argparse

    from gato.train.config import TrainConfig
    from gato.train.loop import _model_config
    from gato.utils.config_cli import add_config_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_config_arguments(parser, TrainConfig)
    args = parser.parse_args(["--out", "-", "--preset", "debug", "--data", "-", *flag])
    cfg = config_from_args(args, TrainConfig).resolved()
    assert _model_config(get_preset("debug"), cfg).loss_per_sequence is want

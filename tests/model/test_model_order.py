"""The model can read the *current* timestep's observation (the reason for rotary positions, ``config.rope``).

Every timestep's observation tokens share local positions (appendix C.3), so without an order signal in
attention the separator cannot tell the current value at a position from the same position in older
timesteps. The task: i.i.d. observations of 4 discrete values, action = the current observation's second value.
A model that reads the current observation drives the action loss to ~0; one that cannot stays near the
marginal entropy ln 4 = 1.386 (``bench/order_signal.py`` prints both curves).
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from order_signal import copy_task_losses  # noqa: E402  (the bench owns the task)

from gato.model.configuration_gato import get_preset  # noqa: E402


def test_rope_model_learns_to_read_the_current_observation():
    losses = copy_task_losses(rope=True, steps=120)
    assert np.mean(losses[-10:]) < 0.5 * math.log(4)


@pytest.mark.parametrize("rope", [True, False])
def test_rope_flag_round_trips_and_legacy_configs_load_without_it(rope):
    cfg = get_preset("debug", rope=rope)
    assert type(cfg).from_dict(cfg.to_dict()).rope is rope
    legacy = {k: v for k, v in cfg.to_dict().items() if k not in ("rope", "rope_base")}
    assert type(cfg).from_dict(legacy).rope is False  # saved before the field existed: no order signal

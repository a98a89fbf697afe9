"""gato viz training: metrics.jsonl -> per-domain loss curves."""

from __future__ import annotations

import json

import pytest

from gato.cli import main
from gato.viz.training import read_metrics


def test_training_curves_from_metrics(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    recs = [
        {"step": s, "loss": 10.0 / s, "loss/domain/babyai": 5.0 / s, "loss/domain/text": 9.0 / s} for s in (1, 2, 3)
    ]
    recs.append({"step": 2, "loss": 4.0})  # a resumed run re-logs step 2: the later record wins
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    metrics = read_metrics(run)
    assert [m["step"] for m in metrics] == [1, 2, 3] and metrics[1]["loss"] == 4.0
    assert main(["viz", "training", "--run", str(run), "--out", str(tmp_path / "loss.png")]) == 0
    assert (tmp_path / "loss.png").stat().st_size > 0
    assert main(["viz", "training", "--run", str(run), "--out", str(tmp_path / "l2.png"), "--last", "2"]) == 0
    out = capsys.readouterr().out
    assert "step 3: loss 3.333 (babyai 1.67  text 3.00)" in out
    assert "last 2 records (steps 2-3): loss 3.667 (babyai 1.67  text 3.00)" in out  # (4 + 10/3) / 2
    assert main(["viz", "training", "--run", str(run), "--out", str(tmp_path / "l3.png"), "--until", "2"]) == 0
    assert "step 2: loss 4.000" in capsys.readouterr().out
    assert main(["viz", "training", "--run", str(run), "--out", str(tmp_path / "l4.png"), "--until", "0"]) != 0
    assert "--until 0" in capsys.readouterr().err


def test_training_curves_bad_input(tmp_path):
    with pytest.raises(ValueError, match="gato train --out"):
        read_metrics(tmp_path)
    (tmp_path / "metrics.jsonl").write_text('{"step": 1, "loss": 2.0}\nnot json\n')
    with pytest.raises(ValueError, match="metrics.jsonl:2: not JSON"):
        read_metrics(tmp_path)

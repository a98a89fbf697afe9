"""What ``--data`` may name (a dataset root or one task's directory, for every command), and bad data files:
each is one error line naming the file and what is wrong, or, for one bad shard among good ones, a warning."""

from __future__ import annotations

import json
import warnings

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from gato_data_toy_tasks import write_synthetic_task

from gato.cli import main
from gato.data.layout import data_dir_kind, find_task_dirs, task_dir_in
from gato.data.sampler import MixtureSampler
from gato.data.store import load_episodes, read_card, shard_paths


@pytest.fixture
def root(tmp_path):
    for i, tid in enumerate(("a/x", "b/y")):
        write_synthetic_task(tmp_path / "data", tid, episodes=4, steps=5, seed=i, discrete=True)
    return tmp_path / "data"


def _train(tmp_path, data, capsys, *flags) -> tuple[int, str]:
    argv = [
        "train",
        "--preset",
        "debug",
        "--data",
        str(data),
        "--out",
        str(tmp_path / "run"),
        "--steps",
        "1",
        "--batch-size",
        "2",
        "--seq-len",
        "32",
        "--no-progress",
        "--save-every",
        "1",
        *flags,
    ]
    code = main(argv)
    return code, capsys.readouterr().err


def test_a_root_and_a_task_directory_resolve_alike(root, tmp_path):
    one = root / "a__x"
    assert (data_dir_kind(root), data_dir_kind(one)) == ("root", "task")
    assert find_task_dirs([root]) == [one, root / "b__y"] and find_task_dirs([one]) == [one]
    assert task_dir_in(root, "a/x") == task_dir_in(one, "a/x") == one
    assert task_dir_in(one, "b/y") is None and task_dir_in(root, "c/z") is None
    with pytest.raises(FileNotFoundError, match=r"--data .*nope: no such directory"):
        data_dir_kind(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="--data .*empty: neither a task directory"):
        find_task_dirs([tmp_path / "empty"])
    both = MixtureSampler([root], seq_len=16, batch_size=2, seed=0)
    alone = MixtureSampler([one], seq_len=16, batch_size=2, seed=0)
    assert [t.task_id for t in both.tasks] == ["a/x", "b/y"] and [t.task_id for t in alone.tasks] == ["a/x"]


@pytest.mark.parametrize("form", ["root", "task"])
def test_gato_train_takes_either_form(root, tmp_path, capsys, form, one_torch_thread):
    code, err = _train(tmp_path, root if form == "root" else root / "a__x", capsys)
    assert code == 0, err
    state = json.loads(next((tmp_path / "run").glob("checkpoint-*/trainer_state.json")).read_text())
    assert state["train_config"]["data"] == [str(root if form == "root" else root / "a__x")]


def test_a_truncated_only_shard_is_named_in_one_line(root, tmp_path, capsys):
    shard = shard_paths(root / "a__x")[0]
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    code, err = _train(tmp_path, root / "a__x", capsys)
    lines = [line for line in err.splitlines() if "error" in line]
    assert code == 2 and len(lines) == 1
    assert str(shard) in lines[0] and "truncated or not a Parquet file" in lines[0]


def test_one_bad_shard_among_good_ones_is_a_warning_and_the_rest_loads(tmp_path):
    d = write_synthetic_task(tmp_path, "a/x", episodes=70, steps=3)  # shards of 64 episodes: two shards
    bad, good = shard_paths(d)
    bad.write_bytes(b"PAR1 garbage")
    with pytest.warns(UserWarning, match=f"skipping a shard: {bad}: truncated or not a Parquet file"):
        loaded = load_episodes(d, apply_filter=False)
    assert [name for name, _ in loaded.errors] == [bad.name] and loaded.total == 6
    good.write_bytes(b"")
    with pytest.raises(ValueError, match=r"shard-00000.parquet: .* \(and 1 more unreadable shard\(s\)\)"):
        load_episodes(d)


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"task": ,}', r"card.json: not valid JSON \(Expecting value: line 1 column 10"),
        ("[1, 2]", "card.json: holds a JSON list, expected an object"),
        ("", "card.json: not valid JSON"),
    ],
)
def test_a_broken_card_is_named_in_one_line(root, tmp_path, capsys, text, message):
    card = root / "b__y" / "card.json"
    card.write_text(text)
    with pytest.raises(ValueError, match=message) as e:
        read_card(card.parent)
    assert str(card) in str(e.value) and "\n" not in str(e.value)
    code, err = _train(tmp_path, root, capsys)
    assert code == 2 and f"gato train: error: {card}: " in err


def test_a_card_without_its_spaces_names_the_key(root):
    card = root / "a__x" / "card.json"
    data = json.loads(card.read_text())
    del data["action_space"]
    card.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"a__x/card.json: no 'action_space' entry"):
        load_episodes(card.parent)


def test_text_shards_follow_the_same_rules(tmp_path):
    from gato.data.formats import get_format
    from gato.data.store import write_card

    d = tmp_path / "text__t"
    d.mkdir()
    pq.write_table(pa.table({"text": ["one document", "another"]}), d / "shard-00000.parquet")
    (d / "shard-00001.parquet").write_bytes(b"not parquet")
    write_card(d, {"format": "text", "task": "text/t", "domain": "text"})
    fmt = get_format(read_card(d), d)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # collecting the texts is silent; loading reports
        assert fmt.texts(d, read_card(d)) == ["one document", "another"]
    (d / "shard-00000.parquet").write_bytes(b"")
    with pytest.raises(ValueError, match="shard-00000.parquet: truncated or not a Parquet file"):
        fmt.texts(d, read_card(d))

"""Importers: Minari HDF5 layout and JAT Parquet layout, written here and imported."""

import io
import json

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from gato.data.importers import import_jat, import_minari
from gato.data.spaces import space_from_json
from gato.data.store import load_episodes, read_card


def write_minari(root, n=3, tuple_obs=False):
    data = root / "data"
    data.mkdir(parents=True)
    box = {"type": "Box", "dtype": "float32", "shape": [3], "low": [-np.inf] * 3, "high": [np.inf] * 3}
    text = {"type": "Text", "max_length": 30, "min_length": 1, "charset": "abcdefghijklmnopqrstuvwxyz "}
    if tuple_obs:
        obs_space = {"type": "Tuple", "subspaces": [box, {"type": "Discrete", "dtype": "int64", "start": 0, "n": 5}]}
    else:
        obs_space = {"type": "Dict", "subspaces": {"pos": box, "mission": text}}
    meta = {
        "dataset_id": "toy/reach/expert-v0",
        "data_format": "hdf5",
        "total_episodes": n,
        "minari_version": "0.5.4",
        "observation_space": json.dumps(obs_space),
        "action_space": json.dumps({"type": "Discrete", "dtype": "int64", "start": 0, "n": 4}),
    }
    (data / "metadata.json").write_text(json.dumps(meta))
    rng = np.random.default_rng(0)
    eps = []
    with h5py.File(data / "main_data.hdf5", "w") as f:
        for i in range(n):
            t = 4 + i
            g = f.create_group(f"episode_{i}")
            g.attrs["id"], g.attrs["seed"], g.attrs["total_steps"] = i, 100 + i, t
            pos = rng.normal(size=(t + 1, 3)).astype(np.float32)
            o = g.create_group("observations")
            if tuple_obs:
                o.create_dataset("_index_0", data=pos)
                o.create_dataset("_index_1", data=rng.integers(0, 5, t + 1))
            else:
                o.create_dataset("pos", data=pos)
                o.create_dataset("mission", data=["go to goal"] * (t + 1), dtype=h5py.string_dtype("utf-8"))
            acts = rng.integers(0, 4, t)
            g.create_dataset("actions", data=acts)
            g.create_dataset("rewards", data=np.full(t, 0.5))
            g.create_dataset("terminations", data=np.r_[np.zeros(t - 1, bool), True])
            g.create_dataset("truncations", data=np.zeros(t, bool))
            g.create_group("infos").create_dataset("success", data=np.r_[np.zeros(t - 1, bool), i != 1])
            eps.append((pos, acts))
    return eps


def test_import_minari(tmp_path):
    eps = write_minari(tmp_path / "ds")
    card = import_minari(tmp_path / "ds", tmp_path / "out")
    assert card["task"] == "minari/toy-reach-expert-v0" and card["episodes"] == 3 and card["steps"] == 4 + 5 + 6
    assert card["source"]["dataset_id"] == "toy/reach/expert-v0" and card["success_rate"] == pytest.approx(2 / 3)
    loaded = load_episodes(tmp_path / "out" / "minari__toy-reach-expert-v0", apply_filter=False)
    for (pos, acts), e in zip(eps, loaded.episodes):
        np.testing.assert_array_equal(e.observations["pos"], pos)
        np.testing.assert_array_equal(e.actions[""], acts)
        assert e.observations["mission"][0] == "go to goal" and e.terminated and not e.truncated
    assert [e.seed for e in loaded.episodes] == [100, 101, 102]
    with pytest.raises(ValueError, match="already holds shards"):
        import_minari(tmp_path / "ds", tmp_path / "out")


def test_import_minari_tuple_space(tmp_path):
    write_minari(tmp_path / "ds", tuple_obs=True)
    card = import_minari(tmp_path / "ds", tmp_path / "out", task_id="minari/tuple")
    assert set(space_from_json(card["observation_space"]).spaces) == {"00", "01"}
    assert [f["key"] for f in card["timestep_spec"]["observation"]] == ["00", "01"]


def png(arr):
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return {"bytes": buf.getvalue(), "path": None}


def test_import_jat_babyai_like(tmp_path):
    rng = np.random.default_rng(0)
    rows, raw = [], []
    for i in range(4):
        t = 3 + i
        disc = rng.integers(0, 11, (t, 148))
        imgs = rng.integers(0, 256, (t, 20, 24, 3), dtype=np.uint8)
        rows.append(
            {
                "text_observations": ["go to the red ball"] * t,
                "discrete_observations": disc.tolist(),
                "image_observations": [png(x) for x in imgs],
                "discrete_actions": rng.integers(0, 7, t).tolist(),
                "rewards": [0.0] * (t - 1) + [0.9],
            }
        )
        raw.append((disc, imgs, rows[-1]["discrete_actions"]))
    d = tmp_path / "babyai-go-to"
    d.mkdir()
    pq.write_table(pa.Table.from_pylist(rows[:2]), d / "train-00000-of-00002.parquet")
    pq.write_table(pa.Table.from_pylist(rows[2:]), d / "train-00001-of-00002.parquet")
    pq.write_table(pa.Table.from_pylist(rows[:1]), d / "test-00000-of-00001.parquet")
    card = import_jat(d, tmp_path / "out", num_actions=7)
    assert card["task"] == "babyai/jat-go-to" and card["domain"] == "babyai" and card["episodes"] == 4
    space = space_from_json(card["observation_space"])
    assert set(space.spaces) == {"discrete", "image", "text"} and space["image"].shape == (20, 24, 3)
    assert space_from_json(card["action_space"]).n == 7
    loaded = load_episodes(tmp_path / "out" / "babyai__jat-go-to", apply_filter=False)
    for (disc, imgs, acts), e in zip(raw, loaded.episodes):
        np.testing.assert_array_equal(e.observations["discrete"], disc)
        np.testing.assert_array_equal(e.observations["image"], imgs)
        np.testing.assert_array_equal(e.actions[""], acts)
        assert e.observations["text"][0] == "go to the red ball"


def test_import_jat_continuous(tmp_path):
    rng = np.random.default_rng(1)
    rows = [
        {
            "continuous_observations": rng.normal(size=(5, 39)).astype(np.float32).tolist(),
            "continuous_actions": rng.uniform(-1, 1, (5, 4)).tolist(),
            "rewards": rng.normal(size=5).tolist(),
        }
        for _ in range(3)
    ]
    path = tmp_path / "metaworld-assembly" / "train-00000-of-00001.parquet"
    path.parent.mkdir()
    pq.write_table(pa.Table.from_pylist(rows), path)
    card = import_jat(path, tmp_path / "out", task_id="metaworld/jat-assembly")
    act = space_from_json(card["action_space"])
    assert act.shape == (4,) and act.low.min() == -1 and act.high.max() == 1
    e = load_episodes(tmp_path / "out" / "metaworld__jat-assembly", apply_filter=False).episodes[0]
    np.testing.assert_allclose(e.observations["continuous"], np.asarray(rows[0]["continuous_observations"], np.float32))
    with pytest.raises(ValueError, match="rewards"):
        pq.write_table(pa.table({"text": ["hello"]}), tmp_path / "t.parquet")
        import_jat(tmp_path / "t.parquet", tmp_path / "out2")
    # bounds that do not contain the data would clip it when tokenized: refused
    with pytest.raises(ValueError, match=r"outside the bounds set by --action-low 0.9 --action-high 1"):
        import_jat(path, tmp_path / "out3", task_id="metaworld/jat-a", action_low=0.9, action_high=1.0)
    with pytest.raises(ValueError, match="--action-low 1.0 --action-high -1.0: the low bound must be below"):
        import_jat(path, tmp_path / "out4", task_id="metaworld/jat-b", action_low=1.0, action_high=-1.0)
    # one side given: the other is [-1, 1]'s, since the data fits in it
    act = space_from_json(
        import_jat(path, tmp_path / "out5", task_id="metaworld/jat-c", action_high=1.0)["action_space"]
    )
    assert act.low.min() == -1 and act.high.max() == 1


def test_import_jat_refuses_a_discrete_space_smaller_than_its_actions(tmp_path):
    rows = [{"discrete_observations": [[0, 1]] * 3, "discrete_actions": [0, 3, 1], "rewards": [0.0, 0.0, 1.0]}]
    path = tmp_path / "babyai-x" / "train-00000-of-00001.parquet"
    path.parent.mkdir()
    pq.write_table(pa.Table.from_pylist(rows), path)
    with pytest.raises(ValueError, match="--num-actions 2: the data holds action 3, so it must be >= 4"):
        import_jat(path, tmp_path / "out", num_actions=2)
    assert space_from_json(import_jat(path, tmp_path / "ok")["action_space"]).n == 4


def test_import_cli(tmp_path, capsys):
    import argparse

    from gato.commands import import_data as cmd

    write_minari(tmp_path / "ds")
    p = argparse.ArgumentParser()
    cmd.add_arguments(p)
    assert cmd.NAME == "import"
    assert (
        cmd.run(p.parse_args(["minari", str(tmp_path / "ds"), "--out", str(tmp_path / "o"), "--task-id", "m/x"])) == 0
    )
    assert json.loads(capsys.readouterr().out)["episodes"] == 3
    assert read_card(tmp_path / "o" / "m__x")["collector"]["name"] == "gato.data.importers.minari"

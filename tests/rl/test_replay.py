from pathlib import Path

import numpy as np
import pytest

from lerobot_torl.rl.refiner.replay import ChunkRecord, ChunkReplay

from .conftest import SMALL_DIMS, random_query


def record(rng, episode, human_steps=0, last=False, n=10, reward_at=None):
    flags = np.zeros(n)
    if human_steps:
        flags[n - human_steps :] = 1.0
    reward = np.zeros(n)
    if reward_at is not None:
        reward[reward_at] = 1.0
    return ChunkRecord(
        context=random_query(rng),
        a_data=rng.normal(size=(n, 7)),
        a_policy=rng.normal(size=(n, 7)),
        step_is_human=flags,
        step_reward=reward,
        step_terminated=reward > 0,
        next_context=None if last else random_query(rng),
        episode=episode,
        episode_end=last,
    )


def test_entries_hold_every_field_and_labels_follow_next_chunk(rng):
    replay = ChunkReplay(SMALL_DIMS, gamma=0.99, rho_int=0.5)
    rec0 = record(rng, 0)
    replay.add(rec0)
    assert replay.num_sampleable == 0  # boundary of the newest chunk is not known yet
    replay.add(record(rng, 0, human_steps=6))
    assert replay.labels().boundary.tolist() == [True, False]
    replay.add(record(rng, 0, last=True, reward_at=3, n=4))
    assert replay.num_sampleable == 3
    rows = replay.rows(np.array([0]))
    for name in (
        "z_vla",
        "proprio",
        "wrench",
        "wrench_history",
        "a_ref",
        "w_ref",
        "a_data",
        "a_policy",
        "step_is_human",
        "step_reward",
        "step_terminated",
        "next_z_vla",
        "next_a_ref",
        "next_wrench_history",
    ):
        assert name in rows
    np.testing.assert_allclose(rows["a_ref"][0], rec0.context.a_ref, rtol=1e-6)
    np.testing.assert_allclose(rows["next_proprio"][0], rec0.next_context.proprio, rtol=1e-6)
    labels = replay.labels()
    np.testing.assert_allclose(labels.reward, [0.0, 0.0, 0.99**3], rtol=1e-6)
    np.testing.assert_allclose(labels.discount[2], 0.99**4, rtol=1e-6)
    assert replay.column("step_valid")[2].tolist() == [1] * 4 + [0] * 6


def test_bad_records_are_rejected_with_the_field_name(rng):
    replay = ChunkReplay(SMALL_DIMS, gamma=0.99, rho_int=0.5)
    bad = record(rng, 0)
    bad.context.a_ref = np.zeros((9, 7))
    with pytest.raises(ValueError, match="a_ref"):
        replay.add(bad)
    with pytest.raises(ValueError, match="next_context"):
        replay.add(ChunkRecord(**{**record(rng, 0).__dict__, "next_context": None}))
    replay.add(record(rng, 1, last=True))
    with pytest.raises(ValueError, match="episode 1 already ended"):
        replay.add(record(rng, 1))


def test_save_load_roundtrip_incremental_shards(tmp_path, rng):
    replay = ChunkReplay(SMALL_DIMS, gamma=0.99, rho_int=0.5, directory=tmp_path / "replay")
    for i in range(3):
        replay.add(record(rng, 0, human_steps=8 * (i == 1), last=i == 2))
    replay.flush()
    replay.add(record(rng, 1))
    replay.add(record(rng, 1, last=True))
    replay.flush()
    shards = sorted(p.name for p in (tmp_path / "replay").glob("shard-*.safetensors"))
    assert shards == ["shard-000000000-000000003.safetensors", "shard-000000003-000000005.safetensors"]
    loaded = ChunkReplay.load(tmp_path / "replay")
    assert len(loaded) == 5
    for name in ("z_vla", "a_data", "step_is_human", "next_w_ref", "episode"):
        np.testing.assert_array_equal(loaded.column(name), replay.column(name))
    for a, b in zip(loaded.labels().__dict__.values(), replay.labels().__dict__.values()):
        np.testing.assert_array_equal(a, b)
    # appending after a load continues the shard sequence
    loaded.add(record(rng, loaded.next_episode_index, last=True))
    loaded.flush()
    assert len(ChunkReplay.load(tmp_path / "replay")) == 6


def test_crash_during_flush_keeps_the_previous_replay(tmp_path, rng, monkeypatch):
    replay = ChunkReplay(SMALL_DIMS, gamma=0.99, rho_int=0.5, directory=tmp_path / "replay")
    replay.add(record(rng, 0, last=True))
    replay.flush()
    replay.add(record(rng, 1, last=True))
    import lerobot_torl.rl.refiner.replay as module

    def crash(tensors, path):
        Path(path).write_bytes(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(module, "save_file", crash)
    with pytest.raises(KeyboardInterrupt):
        replay.flush()
    loaded = ChunkReplay.load(tmp_path / "replay")
    assert len(loaded) == 1
    assert not list((tmp_path / "replay").glob("*.tmp"))


def test_open_episode_is_closed_on_load(tmp_path, rng):
    replay = ChunkReplay(SMALL_DIMS, gamma=0.99, rho_int=0.5, directory=tmp_path / "r")
    replay.add(record(rng, 0))
    replay.add(record(rng, 0))
    replay.flush()
    assert replay.num_sampleable == 1
    assert ChunkReplay.load(tmp_path / "r").num_sampleable == 2


def test_load_names_missing_manifest(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        ChunkReplay.load(tmp_path)


def test_a_shard_without_a_column_is_an_error_naming_the_file_and_column(rng, tmp_path):
    from safetensors.numpy import load_file, save_file

    replay = ChunkReplay(SMALL_DIMS, gamma=0.99, rho_int=0.5, directory=tmp_path)
    replay.add(record(rng, 0))
    replay.add(record(rng, 0, human_steps=6, last=True))
    replay.flush()
    shards = sorted(tmp_path.glob("shard-*.safetensors"))
    for shard in shards:
        tensors = load_file(str(shard))
        del tensors["segment_end"]
        save_file(tensors, str(shard))
    with pytest.raises(ValueError, match=rf"{shards[0].name}: missing columns \['segment_end'\]"):
        ChunkReplay.load(tmp_path)

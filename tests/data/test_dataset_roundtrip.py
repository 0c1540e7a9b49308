"""Datasets written in the schema read back through the real LeRobotDataset with every value intact."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetWriter
from tests.helpers.torl_testing import (
    expected_action,
    expected_human,
    expected_image,
    expected_stage,
    expected_state,
    expected_wrench,
    tree_digest,
    write_synthetic_dataset,
)


def test_every_column_round_trips_through_lerobot_dataset_with_delta_timestamps(synthetic_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    fps = schema.FPS
    ds = LeRobotDataset(
        "local/synthetic",
        root=synthetic_dataset,
        delta_timestamps={schema.WRENCH: [-2 / fps, -1 / fps, 0.0], schema.ACTION: [0.0, 1 / fps, 2 / fps]},
    )
    assert ds.num_episodes == 2 and ds.num_frames == 60
    length = 30
    for idx in (0, 1, 17, 29, 30, 31, 59):
        item = ds[idx]
        ep, f = int(item["episode_index"]), int(item["frame_index"])
        assert (ep, f) == divmod(idx, length)
        np.testing.assert_allclose(item[schema.STATE].numpy(), expected_state(ep, f), rtol=0, atol=1e-6)
        # wrench window: frames f-2, f-1, f clamped at the episode start, pad flags where clamped
        for j, offset in enumerate((-2, -1, 0)):
            src = max(f + offset, 0)
            np.testing.assert_allclose(item[schema.WRENCH][j].numpy(), expected_wrench(ep, src), atol=1e-6)
            assert bool(item[f"{schema.WRENCH}_is_pad"][j]) == (f + offset < 0)
        for j in range(3):
            src = min(f + j, length - 1)
            np.testing.assert_allclose(item[schema.ACTION][j].numpy(), expected_action(ep, src), atol=1e-6)
        assert float(item[schema.IS_INTERVENTION]) == float(expected_human(f, length))
        assert int(item[schema.STAGE]) == expected_stage(f, length)
        assert float(item[schema.REWARD]) == (1.0 if f == length - 1 else 0.0)
        assert bool(item[schema.DONE]) == (f == length - 1)
        for i, camera in enumerate(schema.CAMERAS):
            image = item[schema.image_key(camera)]
            assert image.shape == (3, 16, 20) and image.dtype == torch.float32
            want = expected_image(i, ep, f, (16, 20, 3)).transpose(2, 0, 1) / 255.0
            np.testing.assert_allclose(image.numpy(), want, atol=1e-6)  # PNG in parquet: lossless


def test_metadata_carries_names_units_stage_labels_and_control_sources(synthetic_dataset):
    info = json.loads((synthetic_dataset / "meta" / "info.json").read_text())
    features = info["features"]
    assert features[schema.STATE]["names"] == list(schema.STATE_NAMES)
    assert features[schema.WRENCH]["names"][:3] == ["left.fx", "left.fy", "left.fz"]
    assert features[schema.WRENCH]["names"][-1] == "right.tz"
    assert schema.stage_labels_of(features) == schema.DEFAULT_STAGE_LABELS
    assert features[schema.IS_INTERVENTION][schema.LABELS_KEY] == ["policy", "human"]
    assert info["fps"] == 20 and info["robot_type"] == "piper_pika"
    stats = json.loads((synthetic_dataset / "meta" / "stats.json").read_text())
    wrench = np.stack([expected_wrench(e, f) for e in range(2) for f in range(30)])
    np.testing.assert_allclose(stats[schema.WRENCH]["mean"], wrench.mean(0), rtol=1e-5)


def test_taxels_and_video_cameras_round_trip(tmp_path, capfd, monkeypatch):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    monkeypatch.delenv("SVT_LOG", raising=False)
    root = write_synthetic_dataset(
        tmp_path / "video",
        episodes=1,
        length=12,
        cameras=("wrist",),
        image_shape=(32, 32, 3),
        use_videos=True,
        include_taxels=True,
    )
    written = capfd.readouterr()
    # SVT-AV1 prints ~70 lines per video and libav its muxer passes unless the writer quiets them (errors stay).
    chatter = [
        line for line in (written.out + written.err).splitlines() if line.startswith(("Svt[", "[mp4 @"))
    ]
    assert chatter == [] and "Traceback" not in written.err
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.wrist"]["dtype"] == "video"
    assert list((root / "videos").rglob("*.mp4")), "camera frames must be encoded as video"
    ds = LeRobotDataset("local/synthetic", root=root)
    item = ds[5]
    assert item[schema.tactile_key("left")].shape == schema.TAXEL_SHAPE
    np.testing.assert_allclose(
        item[schema.tactile_key("right")].numpy(),
        np.full(schema.TAXEL_SHAPE, 0.05 + 1, np.float32),
        atol=1e-6,
    )
    image = item["observation.images.wrist"].numpy()
    want = expected_image(0, 0, 5, (32, 32, 3)).transpose(2, 0, 1) / 255.0
    assert np.abs(image - want).mean() < 0.05  # video is lossy, but it is the same picture


def test_writer_error_leaves_the_existing_dataset_untouched_and_no_temp_dirs(synthetic_dataset, tmp_path):
    import shutil

    target = tmp_path / "good"
    shutil.copytree(synthetic_dataset, target)
    before = tree_digest(target)
    options = schema.SchemaOptions(cameras=(), use_videos=False)
    with (
        pytest.raises(RuntimeError, match="simulated crash"),
        DatasetWriter(target, "local/good", options, overwrite=True) as writer,
    ):
        writer.add_frame(schema.Frame(np.zeros(7), np.zeros(12), np.zeros(7)), task="t")
        writer.save_episode()
        raise RuntimeError("simulated crash")
    assert tree_digest(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good"]


def test_writer_refuses_to_replace_without_overwrite_and_rejects_empty_datasets(tmp_path, synthetic_dataset):
    with pytest.raises(FileExistsError, match="already exists"):
        DatasetWriter(synthetic_dataset, "local/x").__enter__()
    from lerobot_torl.data.io import DatasetError

    with (
        pytest.raises(DatasetError, match="no episode was saved"),
        DatasetWriter(tmp_path / "empty", "local/empty", schema.SchemaOptions(cameras=(), use_videos=False)),
    ):
        pass
    assert not (tmp_path / "empty").exists()


def test_schema_options_reject_unknown_cameras_and_bad_labels():
    with pytest.raises(ValueError, match="cameras"):
        schema.SchemaOptions(cameras=("front",))
    with pytest.raises(ValueError, match="stage_labels"):
        schema.SchemaOptions(stage_labels=("base", "base"))


def test_a_killed_writer_leaves_staging_that_the_next_write_removes_and_reports(tmp_path, caplog):
    import logging
    import os
    import signal
    import subprocess
    import sys
    import time

    from lerobot_torl.data.io import _lock
    from tests.helpers.torl_testing import write_synthetic_dataset

    out = tmp_path / "ds"
    code = (
        "import sys, time\nfrom lerobot_torl.data.io import staged_output\n"
        f"with staged_output({str(out)!r}) as stage:\n"
        "    stage.mkdir(); (stage / 'frames.bin').write_bytes(b'x' * 100000); print('ready', flush=True); time.sleep(60)\n"
    )
    writer = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert writer.stdout.readline().strip() == "ready"
    os.kill(writer.pid, signal.SIGKILL)  # no cleanup runs, as when a recording is killed
    writer.wait()
    killed = list(tmp_path.glob(".ds.tmp-*"))
    assert len(killed) == 1 and (killed[0] / "dataset" / "frames.bin").is_file()
    live = tmp_path / ".ds.tmp-live"  # another writer of the same output, still running: must survive
    live.mkdir()
    held = _lock(live)
    unlocked_old = tmp_path / ".ds.old-legacy"  # from a version without lock files, minutes old
    unlocked_old.mkdir()
    os.utime(unlocked_old, (time.time() - 600, time.time() - 600))
    try:
        with caplog.at_level(logging.WARNING, logger="lerobot_torl.data.io"):
            write_synthetic_dataset(out, episodes=1, length=3, cameras=())
    finally:
        held.close()
    assert not killed[0].exists() and not unlocked_old.exists() and live.is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".ds.tmp-live", "ds"]
    said = " ".join(r.getMessage() for r in caplog.records)
    assert str(killed[0]) in said and "interrupted earlier write" in said and "0.1 MB" in said


def test_atomic_path_replaces_a_file_in_one_step_and_leaves_it_untouched_on_error(tmp_path):
    from lerobot_torl.data.io import atomic_path, atomic_write_text

    target = tmp_path / "sub" / "report.json"
    atomic_write_text(target, "first")
    assert target.read_text() == "first"
    with pytest.raises(RuntimeError, match="writer died"), atomic_path(target) as tmp:
        # beside the target, and never named like one: a leftover must not match a reader's *.json glob
        assert tmp.parent == target.parent and tmp.suffix == ".tmp"
        tmp.write_text("half")
        raise RuntimeError("writer died")
    assert target.read_text() == "first"
    assert sorted(p.name for p in target.parent.iterdir()) == ["report.json"]
    with atomic_path(target) as tmp:
        tmp.write_text("second")
        assert target.read_text() == "first"  # readers see the old file until the rename
    assert target.read_text() == "second"

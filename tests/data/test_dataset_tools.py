"""from-state, label-stages, stats, info, plot and push (dry run) on real datasets on disk."""

from __future__ import annotations

import json

import numpy as np
import pytest
from torl_testing import expected_stage, expected_wrench, tree_digest

from dataset_tools.cli import main
from lerobot_torl.data import schema
from lerobot_torl.data.io import load_columns

STOCK_STATE_NAMES = [*schema.STATE_NAMES[:3], *schema.WRENCH_NAMES[:6], *schema.STATE_NAMES[3:], *schema.WRENCH_NAMES[6:]]


def write_stock_recording(root, episodes=2, length=12):
    """What stock `lerobot-record --robot.type=piper_pika` writes: every float in observation.state."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.images.wrist": {"dtype": "image", "shape": (8, 10, 3), "names": ["height", "width", "channels"]},
        schema.STATE: {"dtype": "float32", "shape": (len(STOCK_STATE_NAMES),), "names": STOCK_STATE_NAMES},
        schema.ACTION: {"dtype": "float32", "shape": (7,), "names": list(schema.ACTION_NAMES)},
        "intervention": {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("local/stock", fps=20, features=features, root=root, use_videos=False)
    for ep in range(episodes):
        for f in range(length):
            values = {n: 0.0 for n in STOCK_STATE_NAMES}
            values.update(dict(zip(schema.WRENCH_NAMES, expected_wrench(ep, f), strict=True)))
            values.update({n: 0.1 * i + 0.01 * f for i, n in enumerate(schema.STATE_NAMES)})
            ds.add_frame({
                "observation.images.wrist": np.full((8, 10, 3), f, np.uint8),
                schema.STATE: np.array([values[n] for n in STOCK_STATE_NAMES], np.float32),
                schema.ACTION: np.full(7, f, np.float32),
                "intervention": np.array([f >= 8], bool),
                "task": "cup",
            })
        ds.save_episode()
    ds.finalize()
    return root


def test_from_state_splits_wrench_out_of_state_and_validates(tmp_path, capsys):
    src = write_stock_recording(tmp_path / "stock")
    before = tree_digest(src)
    out = tmp_path / "converted"
    assert main(["from-state", str(src), "--out", str(out)]) == 0
    assert tree_digest(src) == before, "from-state must never modify its input"
    capsys.readouterr()
    assert main(["validate", str(out)]) == 0, capsys.readouterr().out
    cols = load_columns(out, ["episode_index", "frame_index", schema.STATE, schema.WRENCH, schema.IS_INTERVENTION, schema.STAGE, schema.DONE])
    ep, f = cols["episode_index"], cols["frame_index"]
    np.testing.assert_allclose(cols[schema.WRENCH], np.stack([expected_wrench(e, i) for e, i in zip(ep, f, strict=True)]), atol=1e-6)
    np.testing.assert_allclose(cols[schema.STATE], np.stack([0.1 * np.arange(7) + 0.01 * i for i in f]), atol=1e-6)
    np.testing.assert_array_equal(cols[schema.IS_INTERVENTION], (f >= 8).astype(np.float32))
    np.testing.assert_array_equal(cols[schema.STAGE], 0)
    np.testing.assert_array_equal(cols[schema.DONE], f == 11)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    item = LeRobotDataset("local/converted", root=out)[5]  # images, video-free, still readable by LeRobot
    assert item["observation.images.wrist"].shape == (3, 8, 10)
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert len(stats[schema.WRENCH]["mean"]) == 12 and len(stats[schema.STATE]["mean"]) == 7


def test_from_state_rejects_missing_wrench_names_and_same_output(tmp_path, synthetic_dataset, capsys):
    assert main(["from-state", str(synthetic_dataset), "--out", str(synthetic_dataset)]) == 1
    assert "never modifies its input" in capsys.readouterr().err
    assert main(["from-state", str(synthetic_dataset), "--out", str(tmp_path / "o")]) == 1
    assert "expected the joint/gripper names" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_label_stages_writes_ranges_and_rejects_bad_ranges(dataset_copy, tmp_path, capsys):
    good = tmp_path / "ranges.csv"
    good.write_text("episode,start,end,stage\n0,2,6,cup_insert\n1,10,30,egg_place\n")
    assert main(["label-stages", str(dataset_copy), "--ranges", str(good)]) == 0
    cols = load_columns(dataset_copy, ["episode_index", "frame_index", schema.STAGE])
    want = np.zeros(60, np.int64)
    want[2:6] = 1
    want[30 + 10 : 60] = 4
    np.testing.assert_array_equal(cols[schema.STAGE], want)
    capsys.readouterr()
    assert main(["validate", str(dataset_copy)]) == 0

    before = tree_digest(dataset_copy)
    cases = {
        "0,2,10,base\n0,8,12,latch_lock\n": "overlaps",
        "0,25,31,base\n": "exceeds episode 0's 30 frames",
        "7,0,3,base\n": "episode 7 is not in the dataset",
        "0,0,3,squeeze\n": "stage 'squeeze' is not one of",
        "0,5,5,base\n": "is empty",
    }
    for body, message in cases.items():
        bad = tmp_path / "bad.csv"
        bad.write_text("episode,start,end,stage\n" + body)
        assert main(["label-stages", str(dataset_copy), "--ranges", str(bad)]) == 1
        assert message in capsys.readouterr().err
    assert tree_digest(dataset_copy) == before


def test_label_stages_accepts_json_and_writes_to_a_new_dataset(synthetic_dataset, tmp_path):
    ranges = tmp_path / "r.json"
    ranges.write_text(json.dumps([{"episode": 1, "start": 0, "end": 3, "stage": 3}]))
    out = tmp_path / "labelled"
    before = tree_digest(synthetic_dataset)
    assert main(["label-stages", str(synthetic_dataset), "--ranges", str(ranges), "--out", str(out)]) == 0
    assert tree_digest(synthetic_dataset) == before
    stage = load_columns(out, [schema.STAGE])[schema.STAGE]
    assert list(stage[30:34]) == [3, 3, 3, 0] and stage[:30].sum() == 0


def test_stats_recomputes_numeric_columns_like_numpy(dataset_copy):
    (dataset_copy / "meta" / "stats.json").write_text(json.dumps({}))
    assert main(["stats", str(dataset_copy)]) == 0
    stats = json.loads((dataset_copy / "meta" / "stats.json").read_text())
    wrench = np.stack([expected_wrench(e, f) for e in range(2) for f in range(30)])
    np.testing.assert_allclose(stats[schema.WRENCH]["mean"], wrench.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats[schema.WRENCH]["std"], wrench.std(0), rtol=1e-4)
    np.testing.assert_allclose(stats[schema.WRENCH]["max"], wrench.max(0))
    stage = np.array([expected_stage(f, 30) for _ in range(2) for f in range(30)])
    np.testing.assert_allclose(stats[schema.STAGE]["mean"], [stage.mean()])


def test_info_reports_counts_ratio_and_stage_histogram(synthetic_dataset, capsys):
    assert main(["info", str(synthetic_dataset), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 2 and summary["frames"] == 60
    assert summary["intervention_ratio"] == pytest.approx(10 / 60)
    assert summary["stage_histogram"] == {"base": 30, "latch_lock": 30}
    assert summary["wrench_range"]["left.fx"] == pytest.approx([0.0, float(expected_wrench(1, 29)[0])], abs=1e-5)
    assert set(summary["cameras"]) == set(schema.CAMERAS)


def test_plot_writes_a_png_figure(synthetic_dataset, tmp_path):
    from PIL import Image

    out = tmp_path / "ep1.png"
    assert main(["plot", str(synthetic_dataset), "--episode", "1", "--out", str(out)]) == 0
    image = Image.open(out)
    assert image.format == "PNG" and image.size[0] > 800 and image.size[1] > 800
    pixels = np.asarray(image.convert("RGB"))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50, "figure should contain traces, bands and text"
    assert main(["plot", str(synthetic_dataset), "--episode", "9", "--out", str(tmp_path / "x.png")]) == 1


def test_push_dry_run_lists_files_and_prints_the_tactile_card(synthetic_dataset, capsys):
    assert main(["push", str(synthetic_dataset), "--repo-id", "someone/latchbox", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "meta/info.json" in out and "data/chunk-000/file-000.parquet" in out
    assert "observation.wrench" in out and "left.fx" in out and "force applied by the object on the pad" in out
    assert "- tactile" in out

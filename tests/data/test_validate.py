"""``torl-dataset validate``: a clean dataset passes; each malformed input gets a clear, located error and
is left exactly as it was."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from dataset_tools.cli import main
from lerobot_torl.data import schema
from tests.helpers.torl_testing import data_file, edit_column, tree_digest


def run_validate(capsys, path: Path, *extra: str) -> tuple[int, dict]:
    rc = main(["validate", f"--dataset.root={path}", "--json=true", *extra])
    return rc, json.loads(capsys.readouterr().out)


def edit_info(root: Path, edit) -> None:
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    edit(info)
    path.write_text(json.dumps(info, indent=4))


def write_with_features(root: Path, change) -> None:
    """A real dataset written by LeRobot whose features deviate from the schema by ``change(features)``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = schema.make_features(schema.SchemaOptions(cameras=(), use_videos=False))
    change(features)
    ds = LeRobotDataset.create("local/bad", fps=20, features=features, root=root, use_videos=False)
    for f in range(8):
        frame = {}
        for key, ft in features.items():
            dtype = np.dtype(ft["dtype"]) if ft["dtype"] != "bool" else np.dtype(bool)
            frame[key] = np.full(ft["shape"], 0.1 * f, dtype=dtype)
        ds.add_frame({**frame, "task": "t"})
    ds.save_episode()
    ds.finalize()


def _drop_wrench(f):
    del f[schema.WRENCH]


def _extra_column(f):
    f["observation.temperature"] = {"dtype": "float32", "shape": (1,), "names": ["celsius"]}


def _wrench_float64(f):
    f[schema.WRENCH]["dtype"] = "float64"


def _wrench_six(f):
    f[schema.WRENCH] = {**f[schema.WRENCH], "shape": (6,), "names": list(schema.WRENCH_NAMES[:6])}


def _state_names_swapped(f):
    f[schema.STATE]["names"] = list(reversed(schema.STATE_NAMES))


def _nan(values):
    values[3, 2] = np.nan
    return values


def _inf(values):
    values[4, 0] = np.inf
    return values


def _outlier(values):
    values[5, 2] = 500.0
    return values


def _source_two(values):
    values[6] = 2.0
    return values


def _stage_nine(values):
    values[7] = 9
    return values


def _timestamps_backwards(values):
    values[10] = values[9]
    return values


def _truncate(root: Path) -> None:
    path = data_file(root)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _episode_length(root: Path) -> None:
    path = sorted((root / "meta" / "episodes").rglob("*.parquet"))[0]
    table = pq.read_table(path)
    lengths = table.column("length").to_numpy().copy()
    lengths[0] += 5
    table = table.set_column(table.schema.get_field_index("length"), "length", pa.array(lengths))
    pq.write_table(table, path)


# (case id, how to make it from a copy of the clean dataset, expected check, expected column or None)
MUTATIONS = [
    ("nan_wrench", lambda r: edit_column(r, schema.WRENCH, _nan), "non_finite", schema.WRENCH),
    ("inf_state", lambda r: edit_column(r, schema.STATE, _inf), "non_finite", schema.STATE),
    ("wrench_outlier", lambda r: edit_column(r, schema.WRENCH, _outlier), "wrench_outlier", schema.WRENCH),
    (
        "control_source_value",
        lambda r: edit_column(r, schema.IS_INTERVENTION, _source_two),
        "control_source",
        schema.IS_INTERVENTION,
    ),
    ("stage_out_of_range", lambda r: edit_column(r, schema.STAGE, _stage_nine), "stage_labels", schema.STAGE),
    (
        "stage_label_names_missing",
        lambda r: edit_info(r, lambda i: i["features"][schema.STAGE].pop("labels")),
        "stage_labels",
        schema.STAGE,
    ),
    (
        "timestamps_not_monotonic",
        lambda r: edit_column(r, "timestamp", _timestamps_backwards),
        "timestamps",
        "timestamp",
    ),
    ("truncated_parquet", _truncate, "unreadable_file", None),
    ("episode_length_mismatch", _episode_length, "episode_length", None),
    ("stats_missing", lambda r: (r / "meta" / "stats.json").unlink(), "stats", None),
    ("stats_wrong_size", lambda r: edit_stats(r), "stats", schema.WRENCH),
    (
        "unknown_camera",
        lambda r: edit_info(
            r,
            lambda i: i["features"].update(
                {"observation.images.front": dict(i["features"]["observation.images.wrist"])}
            ),
        ),
        "extra_column",
        "observation.images.front",
    ),
]

# Built from scratch with a deviating feature list (what a wrong recorder would write).
FEATURE_MUTATIONS = [
    ("missing_wrench", _drop_wrench, "missing_column", schema.WRENCH),
    ("extra_column", _extra_column, "extra_column", "observation.temperature"),
    ("wrench_dtype", _wrench_float64, "dtype", schema.WRENCH),
    ("wrench_shape", _wrench_six, "shape", schema.WRENCH),
    ("state_names", _state_names_swapped, "names", schema.STATE),
]


def edit_stats(root: Path) -> None:
    path = root / "meta" / "stats.json"
    stats = json.loads(path.read_text())
    stats[schema.WRENCH]["std"] = stats[schema.WRENCH]["std"][:6]
    path.write_text(json.dumps(stats))


def test_clean_dataset_validates_with_exit_0(capsys, synthetic_dataset):
    rc, report = run_validate(capsys, synthetic_dataset)
    assert rc == 0, report["problems"]
    assert report["ok"] and report["episodes"] == 2 and report["frames"] == 60 and report["fps"] == 20


def test_human_readable_output_names_episode_frame_and_column(capsys, dataset_copy):
    edit_column(dataset_copy, schema.WRENCH, _nan)
    assert main(["validate", f"--dataset.root={dataset_copy}"]) == 1
    out = capsys.readouterr().out
    assert "[non_finite] episode 0 frame 3 column observation.wrench: NaN or Inf value" in out


@pytest.mark.parametrize("case, mutate, check, column", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_malformed_dataset_is_reported_and_left_untouched(capsys, dataset_copy, case, mutate, check, column):
    mutate(dataset_copy)
    before = tree_digest(dataset_copy)
    rc, report = run_validate(capsys, dataset_copy)
    assert rc == 1
    hits = [
        p for p in report["problems"] if p["check"] == check and (column is None or p["column"] == column)
    ]
    assert hits, f"expected a '{check}' problem on {column}, got {[p['line'] for p in report['problems']]}"
    assert tree_digest(dataset_copy) == before


@pytest.mark.parametrize(
    "case, change, check, column", FEATURE_MUTATIONS, ids=[m[0] for m in FEATURE_MUTATIONS]
)
def test_dataset_written_with_wrong_features_is_reported(capsys, tmp_path, case, change, check, column):
    root = tmp_path / case
    write_with_features(root, change)
    before = tree_digest(root)
    rc, report = run_validate(capsys, root)
    assert rc == 1
    assert any(p["check"] == check and p["column"] == column for p in report["problems"]), report["problems"]
    assert tree_digest(root) == before


def test_fps_expectation_is_checked(capsys, synthetic_dataset):
    rc, report = run_validate(capsys, synthetic_dataset, "--fps=30")
    assert rc == 1 and [p["check"] for p in report["problems"]] == ["fps"]


@pytest.mark.parametrize("make", ["missing_dir", "plain_dir", "bad_json", "v2_dataset"])
def test_not_a_dataset_exits_2_with_the_reason(capsys, tmp_path, synthetic_dataset, make):
    path = tmp_path / "x"
    if make == "plain_dir":
        path.mkdir()
    elif make in ("bad_json", "v2_dataset"):
        shutil.copytree(synthetic_dataset, path)
        info = path / "meta" / "info.json"
        if make == "bad_json":
            info.write_text("{not json")
        else:
            info.write_text(info.read_text().replace('"v3.0"', '"v2.1"'))
    rc = main(["validate", f"--dataset.root={path}"])
    err = capsys.readouterr().err
    assert rc == 2
    assert {
        "missing_dir": "no such directory",
        "plain_dir": "missing meta/info.json",
        "bad_json": "not valid JSON",
        "v2_dataset": "is not v3.x",
    }[make] in err

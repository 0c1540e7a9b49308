"""Shapes are compared, not element counts: ragged rows and transposed grids are errors everywhere a dataset is
read or written (validate, load_columns, from-state, the writer, the replay pad), each naming file, column, and
what was expected."""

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
from lerobot_torl.data.io import ColumnShapeError, load_columns
from tests.helpers.torl_testing import data_file, tree_digest, write_synthetic_dataset


@pytest.fixture(scope="module")
def taxel_dataset(tmp_path_factory) -> Path:
    """1 episode x 6 frames with taxels and one PNG camera (read-only; copy before editing)."""
    return write_synthetic_dataset(
        tmp_path_factory.mktemp("taxels") / "ds",
        episodes=1,
        length=6,
        cameras=("wrist",),
        include_taxels=True,
    )


@pytest.fixture
def taxel_copy(taxel_dataset, tmp_path) -> Path:
    shutil.copytree(taxel_dataset, tmp_path / "copy")
    return tmp_path / "copy"


def replace_column(root: Path, column: str, array: pa.Array) -> None:
    path = data_file(root)
    table = pq.read_table(path)
    table = table.set_column(table.schema.get_field_index(column), pa.field(column, array.type), array)
    pq.write_table(table, path)


def ragged_wrench(n: int) -> pa.Array:
    """Rows of 11 and 13 values: 12 per row on average, so a flattened total cannot tell."""
    rows = [np.arange(11 if i % 2 == 0 else 13, dtype=np.float32).tolist() for i in range(n)]
    return pa.array(rows, type=pa.list_(pa.float32()))


def transposed_taxels(n: int) -> pa.Array:
    """(6, 8, 3) grids (rows and columns swapped) under the declared (8, 6, 3): same element count."""
    rows = [np.zeros((6, 8, 3), np.float32).tolist() for _ in range(n)]
    return pa.array(rows, type=pa.list_(pa.list_(pa.list_(pa.float32()))))


def problems(capsys, root: Path) -> list[dict]:
    rc = main(["validate", f"--dataset.root={root}", "--json=true"])
    report = json.loads(capsys.readouterr().out)
    assert rc == 1, "a malformed dataset must not validate"
    return report["problems"]


def test_ragged_wrench_rows_are_reported_with_file_column_frame_and_expected_shape(capsys, taxel_copy):
    replace_column(taxel_copy, schema.WRENCH, ragged_wrench(6))
    before = tree_digest(taxel_copy)
    hits = [p for p in problems(capsys, taxel_copy) if p["check"] == "shape" and p["column"] == schema.WRENCH]
    assert hits, "ragged wrench rows passed validation"
    line = hits[0]["line"]
    assert hits[0]["file"] == str(data_file(taxel_copy)) and hits[0]["frame"] == 0
    assert "found lengths [11, 13]; row 0 has 11" in line and "expected shape (12,)" in line
    assert tree_digest(taxel_copy) == before


def test_transposed_taxels_are_reported_as_a_shape_not_passed_on_their_element_count(capsys, taxel_copy):
    key = schema.tactile_key("left")
    replace_column(taxel_copy, key, transposed_taxels(6))
    hits = [p for p in problems(capsys, taxel_copy) if p["check"] == "shape" and p["column"] == key]
    assert hits and "rows have shape (6, 8, 3), meta/info.json declares (8, 6, 3)" in hits[0]["line"]
    assert hits[0]["file"] == str(data_file(taxel_copy))


def test_load_columns_refuses_to_reshape_a_bad_column(taxel_copy):
    replace_column(taxel_copy, schema.tactile_key("right"), transposed_taxels(6))
    with pytest.raises(
        ColumnShapeError, match=r"column observation.tactile.right: rows have shape \(6, 8, 3\)"
    ):
        load_columns(taxel_copy, [schema.tactile_key("right")])
    good = load_columns(taxel_copy, [schema.tactile_key("left"), schema.WRENCH])  # other columns still load
    assert good[schema.tactile_key("left")].shape == (6, *schema.TAXEL_SHAPE) and good[
        schema.WRENCH
    ].shape == (6, 12)


def test_image_stored_at_another_size_than_declared_is_reported(capsys, taxel_copy):
    import io

    from PIL import Image

    path = data_file(taxel_copy)
    table = pq.read_table(path)
    column = "observation.images.wrist"
    cells = table.column(column).to_pylist()
    buffer = io.BytesIO()
    Image.fromarray(np.zeros((20, 16, 3), np.uint8)).save(
        buffer, format="PNG"
    )  # declared (16, 20, 3): transposed
    cells[2] = {"bytes": buffer.getvalue(), "path": None}
    index = table.schema.get_field_index(column)
    table = table.set_column(
        index, table.schema.field(index), pa.array(cells, type=table.schema.field(index).type)
    )
    pq.write_table(table, path)
    hits = [p for p in problems(capsys, taxel_copy) if p["check"] == "shape" and p["column"] == column]
    assert (
        hits
        and hits[0]["frame"] == 2
        and "(20, 16, 3), meta/info.json declares (16, 20, 3)" in hits[0]["line"]
    )


def test_video_encoded_at_another_size_and_stats_of_another_shape_are_reported(capsys, taxel_copy):
    info_path = taxel_copy / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    key = "observation.images.wrist"
    info["features"][key]["dtype"] = "video"
    info["features"][key]["info"] = {"video.height": 20, "video.width": 16, "video.channels": 3}
    info_path.write_text(json.dumps(info))
    stats_path = taxel_copy / "meta" / "stats.json"
    stats = json.loads(stats_path.read_text())
    stats[schema.WRENCH]["mean"] = np.reshape(
        stats[schema.WRENCH]["mean"], (2, 6)
    ).tolist()  # 12 values, wrong shape
    stats_path.write_text(json.dumps(stats))
    found = problems(capsys, taxel_copy)
    assert any(p["check"] == "shape" and p["column"] == key and "(20, 16, 3)" in p["line"] for p in found), (
        found
    )
    assert any(
        p["check"] == "stats" and p["column"] == schema.WRENCH and "shape (2, 6), expected (12,)" in p["line"]
        for p in found
    ), found


def test_from_state_rejects_ragged_state_rows_naming_the_file(tmp_path, capsys):
    from test_dataset_tools import write_stock_recording

    src = write_stock_recording(tmp_path / "stock", episodes=1, length=6)
    rows = [np.zeros(18 if i % 2 == 0 else 20, np.float32).tolist() for i in range(6)]  # 19 on average
    replace_column(src, schema.STATE, pa.array(rows, type=pa.list_(pa.float32())))
    assert main(["from-state", f"--dataset.root={src}", f"--output_dir={tmp_path / 'out'}"]) == 1
    err = capsys.readouterr().err
    assert str(data_file(src)) in err and "column observation.state" in err and "expected shape (19,)" in err
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out.*"))


def test_writer_refuses_a_transposed_taxel_grid_instead_of_reshaping_it(tmp_path):
    frame = schema.Frame(
        state=np.zeros(7),
        wrench=np.zeros(12),
        action=np.zeros(7),
        taxels={"left": np.zeros((6, 8, 3)), "right": np.zeros((8, 6, 3))},
    )
    with pytest.raises(
        ValueError,
        match=r"observation.tactile.left: got an array of shape \(6, 8, 3\), the schema expects \(8, 6, 3\)",
    ):
        frame.to_lerobot("t")
    with pytest.raises(ValueError, match=r"observation.wrench: got an array of shape \(2, 6\)"):
        schema.Frame(state=np.zeros(7), wrench=np.zeros((2, 6)), action=np.zeros(7)).to_lerobot("t")


def test_replay_pad_rejects_a_dataset_whose_taxel_grid_is_transposed(taxel_dataset):
    from lerobot_torl.robots.tactile import make_tactile_sensor
    from lerobot_torl.robots.tactile.base import TactileError
    from lerobot_torl.robots.tactile.configs import ReplayTactileConfig

    sensor = make_tactile_sensor(ReplayTactileConfig(root=taxel_dataset, rows=6, cols=8), "left")
    with pytest.raises(TactileError, match=r"has shape \(8, 6, 3\), expected \(6, 8, 3\)"):
        sensor.connect()

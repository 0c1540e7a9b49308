"""Copy-on-write editing of a dataset's frame table, shared by ``from-state`` and ``label-stages``.

The edited dataset is built in a temporary sibling of the output and renamed into place only when
every file, the feature list and the statistics are written: an error or Ctrl-C leaves the output
(and always the input) as it was. Videos and other files are copied unchanged; frame tables are
rewritten with LeRobot's Hugging Face feature schema, so ``LeRobotDataset`` reads them as its own.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from lerobot_torl.data.io import check_table_shapes, column_to_numpy, data_files, read_info, staged_output

TableTransform = Callable[["pa.Table", Path], "pa.Table"]  # noqa: F821 - pyarrow imported lazily


def rewrite_dataset(
    src: Path, out: Path, new_features: dict, transform: TableTransform, overwrite: bool = False
) -> None:
    """Write ``src`` with every data file passed through ``transform(table, path)`` to ``out``.

    ``out == src`` edits in place (still via a staged copy and an atomic swap).
    """
    import pyarrow.parquet as pq
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    from dataset_tools.stats import recompute_stats

    src, out = Path(src).resolve(), Path(out).resolve()
    info = read_info(src)
    in_place = src == out
    with staged_output(out, overwrite=overwrite or in_place) as stage:
        shutil.copytree(src, stage, copy_function=shutil.copy2)
        # JSON gives shapes as lists; LeRobot's feature mapping needs tuples ((1,) = scalar column).
        new_features = {k: {**v, "shape": tuple(v["shape"])} for k, v in new_features.items()}
        arrow_schema = get_hf_features_from_features(new_features).arrow_schema
        for path in data_files(src):
            table = transform(pq.read_table(path), path)
            missing = [n for n in arrow_schema.names if n not in table.column_names]
            if missing:
                raise ValueError(f"{path}: edit produced no column(s) {missing}")
            # arrow casts a (6, 8, 3) grid into an (8, 6, 3) Array3D without complaint; LeRobot would then
            # read it reshaped, so every column must already have its declared shape.
            check_table_shapes(table, new_features, path)
            table = table.select(arrow_schema.names).cast(arrow_schema)
            pq.write_table(table, stage / path.relative_to(src), compression="snappy")
        info["features"] = new_features
        (stage / "meta" / "info.json").write_text(json.dumps(_jsonable_features(info), indent=4))
        recompute_stats(stage)


def _jsonable_features(info: dict) -> dict:
    info = dict(info)
    info["features"] = {k: {**v, "shape": list(v["shape"])} for k, v in info["features"].items()}
    return info


def column_numpy(
    table, name: str, path: Path | None = None, expected: tuple[int, ...] | None = None
) -> np.ndarray:
    """A numeric column of an arrow table as (N,) or (N, *shape); every row checked (``expected``: its shape)."""
    return column_to_numpy(table.column(name), name=name, path=path, expected=expected)


def vector_array(values: np.ndarray, dtype=np.float32):
    """(N, D) numpy -> arrow fixed_size_list<D> column (what LeRobot writes for 1-D features)."""
    import pyarrow as pa

    values = np.ascontiguousarray(values, dtype=dtype)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def set_column(table, name: str, array):
    import pyarrow as pa

    array = array if isinstance(array, (pa.Array, pa.ChunkedArray)) else pa.array(array)
    if name in table.column_names:
        return table.set_column(table.column_names.index(name), name, array)
    return table.append_column(name, array)

"""Writing and reading datasets in the project schema, safely.

``DatasetWriter`` builds a LeRobot v3 dataset in a temporary sibling directory and renames it into place
only when everything was written, so an exception or Ctrl-C never leaves a half-written dataset where a
good one was. ``load_columns`` reads numeric columns straight from the parquet files (no video decode),
which is what validation, stats, plots and the wrench-window lookup need.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from lerobot_torl.data import schema


class DatasetError(ValueError):
    """A path or dataset that is not what the schema expects; the message names the file/column."""


def _temp_sibling(out_dir: Path, tag: str) -> Path:
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.{tag}-", dir=out_dir.parent))


def replace_dir_atomically(built: Path, out_dir: Path) -> None:
    """Move a fully built directory onto ``out_dir``; an existing ``out_dir`` is swapped out, then removed."""
    if out_dir.exists():
        trash = _temp_sibling(out_dir, "old")
        os.replace(out_dir, trash / "old")
        os.replace(built, out_dir)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(built, out_dir)


@contextmanager
def staged_output(out_dir: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh directory path to build into; on clean exit it becomes ``out_dir``.

    The yielded path does not exist yet (LeRobot's ``create`` insists on that). On error the staging
    area is removed and ``out_dir`` is untouched.
    """
    out_dir = Path(out_dir).expanduser().resolve()
    if out_dir.exists() and not overwrite:
        raise FileExistsError(f"{out_dir} already exists; pass overwrite=True (--overwrite) to replace it")
    staging_parent = _temp_sibling(out_dir, "tmp")
    staging = staging_parent / "dataset"
    try:
        yield staging
        if not staging.exists():
            raise DatasetError(f"nothing was written for {out_dir}")
        replace_dir_atomically(staging, out_dir)
    finally:
        shutil.rmtree(staging_parent, ignore_errors=True)


class DatasetWriter:
    """Context manager writing a dataset in the project schema.

    >>> with DatasetWriter("out/ds", "local/ds", schema.SchemaOptions(use_videos=False)) as writer:
    ...     writer.add_frame(frame, task="insert the cup")
    ...     writer.save_episode()
    """

    def __init__(
        self,
        out_dir: str | Path,
        repo_id: str,
        options: schema.SchemaOptions = schema.SchemaOptions(),
        robot_type: str | None = "piper_pika",
        overwrite: bool = False,
        image_writer_threads: int = 0,
    ):
        self.out_dir = Path(out_dir)
        self.repo_id = repo_id
        self.options = options
        self.robot_type = robot_type
        self.overwrite = overwrite
        self.image_writer_threads = image_writer_threads
        self.dataset = None
        self._stage = None
        self.episodes_saved = 0

    def __enter__(self) -> "DatasetWriter":
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self._stage = staged_output(self.out_dir, overwrite=self.overwrite)
        root = self._stage.__enter__()
        try:
            self.dataset = LeRobotDataset.create(
                repo_id=self.repo_id,
                fps=self.options.fps,
                features=schema.make_features(self.options),
                root=root,
                robot_type=self.robot_type,
                use_videos=self.options.use_videos,
                image_writer_threads=self.image_writer_threads,
            )
        except BaseException:
            self._stage.__exit__(*sys.exc_info())
            raise
        return self

    def add_frame(self, frame: schema.Frame | dict, task: str) -> None:
        self.dataset.add_frame(frame.to_lerobot(task) if isinstance(frame, schema.Frame) else {**frame, "task": task})

    def save_episode(self) -> None:
        self.dataset.save_episode()
        self.episodes_saved += 1

    def discard_episode(self) -> None:
        self.dataset.clear_episode_buffer()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            try:
                self.dataset.finalize()  # stops LeRobot's writer threads; the staged files are discarded
            except Exception:  # noqa: BLE001 - already failing with the caller's exception
                pass
            return bool(self._stage.__exit__(exc_type, exc, tb))
        try:
            if self.episodes_saved == 0:
                raise DatasetError(f"no episode was saved for {self.out_dir}")
            self.dataset.finalize()
        except BaseException:
            self._stage.__exit__(*sys.exc_info())
            raise
        return bool(self._stage.__exit__(None, None, None))


def read_info(root: str | Path) -> dict:
    """``meta/info.json`` as a dict, or a DatasetError that says why ``root`` is not a LeRobot v3 dataset."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a directory")
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetError(f"{root}: not a LeRobot dataset (missing {info_path.relative_to(root)})")
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{info_path}: not valid JSON ({exc})") from exc
    for key in ("codebase_version", "fps", "features"):
        if key not in info:
            raise DatasetError(f"{info_path}: missing key '{key}'")
    if not str(info["codebase_version"]).startswith("v3"):
        raise DatasetError(f"{info_path}: codebase_version {info['codebase_version']} is not v3.x")
    return info


def data_files(root: str | Path) -> list[Path]:
    files = sorted((Path(root) / "data").glob("**/*.parquet"))
    if not files:
        raise DatasetError(f"{root}: no parquet files under data/")
    return files


def load_columns(
    root: str | Path, columns: list[str], on_unreadable: "Callable[[Path, str], None] | None" = None
) -> dict[str, np.ndarray]:
    """Read the named columns of every data file into numpy arrays, sorted by global ``index``.

    Vector columns come back as (N, D) arrays, multi-dimensional ones as (N, *shape). A parquet file that
    cannot be read, or lacks a column, raises a DatasetError naming the file — or, with ``on_unreadable``,
    is reported through it (``(path, reason)``) and skipped.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    wanted = list(dict.fromkeys(["index", *columns]))
    tables = []
    for path in data_files(root):
        try:
            pf = pq.ParquetFile(path)
            missing = [c for c in wanted if c not in pf.schema_arrow.names]
            if missing:
                raise DatasetError(f"{path}: missing column(s) {missing}")
            tables.append(pf.read(columns=wanted))
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for corrupt files
            reason = str(exc) if isinstance(exc, DatasetError) else f"{path}: unreadable parquet file ({exc})"
            if on_unreadable is None:
                raise DatasetError(reason) from exc
            on_unreadable(path, reason)
    if not tables:
        return {name: np.empty((0,)) for name in wanted}
    table = pa.concat_tables(tables)
    order = np.argsort(table.column("index").to_numpy(), kind="stable")
    return {name: column_to_numpy(table.column(name))[order] for name in wanted}


def column_to_numpy(column) -> np.ndarray:
    import pyarrow as pa

    column = column.combine_chunks()
    depth = 0
    values = column
    while pa.types.is_list(values.type) or pa.types.is_fixed_size_list(values.type) or pa.types.is_large_list(values.type):
        values = values.flatten()
        depth += 1
    flat = values.to_numpy(zero_copy_only=False)
    if depth == 0:
        return flat
    n = len(column)
    return flat.reshape(n, -1) if depth == 1 else flat.reshape(n, *_inner_shape(column, depth, len(flat) // max(n, 1)))


def _inner_shape(column, depth: int, per_row: int) -> tuple[int, ...]:
    shape = []
    sample = column[0].as_py() if len(column) else []
    for _ in range(depth):
        shape.append(len(sample))
        sample = sample[0] if sample else []
    if int(np.prod(shape)) != per_row:
        raise DatasetError(f"ragged nested column: rows do not share shape {shape}")
    return tuple(shape)


def load_wrench_table(root: str | Path) -> dict[str, np.ndarray]:
    """index, episode_index, timestamp and observation.wrench of every frame, sorted by index."""
    cols = load_columns(root, ["episode_index", "timestamp", schema.WRENCH])
    cols[schema.WRENCH] = cols[schema.WRENCH].astype(np.float32)
    return cols

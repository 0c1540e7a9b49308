"""Writing and reading datasets in the project schema, safely.

``DatasetWriter`` builds a LeRobot v3 dataset in a temporary sibling directory and renames it into place
only when everything was written, so an exception or Ctrl-C never leaves a half-written dataset where a
good one was. ``load_columns`` reads numeric columns straight from the parquet files (no video decode),
which is what validation, stats, plots and the wrench-window lookup need.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from lerobot_torl.data import schema

logger = logging.getLogger(__name__)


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


_LOCK_NAME = ".lock"
# A staging directory without a lock file is only taken for stale once it is this old: a live writer creates its
# lock right after the directory, and the brief ".old" swap directories of replace_dir_atomically have none.
STALE_UNLOCKED_AGE_S = 60.0


def _lock(directory: Path):
    """An exclusive flock on ``directory/.lock`` held for as long as the returned file stays open."""
    import fcntl

    handle = open(directory / _LOCK_NAME, "a+b")  # noqa: SIM115 - closed by the caller
    fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
    return handle


def _is_stale(staging: Path) -> bool:
    import fcntl

    lock = staging / _LOCK_NAME
    if not lock.exists():
        return time.time() - staging.stat().st_mtime > STALE_UNLOCKED_AGE_S
    with open(lock, "a+b") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False  # its writer is alive
        return True


def remove_stale_staging(out_dir: str | Path) -> list[Path]:
    """Remove the ``.NAME.tmp-*`` / ``.NAME.old-*`` siblings of ``out_dir`` that a killed writer left behind.

    A writer killed with SIGKILL (or a machine that lost power) never runs its cleanup; each such run used to leave
    a hidden staging directory (MBs of frames and videos) beside the dataset. Directories a live writer holds (its
    flock) are left alone. Says what it removed on the ``lerobot_torl.data.io`` logger (WARNING).
    """
    out_dir = Path(out_dir).expanduser().resolve()
    removed = []
    if not out_dir.parent.is_dir():
        return removed
    for tag in ("tmp", "old"):
        for candidate in sorted(out_dir.parent.glob(f".{out_dir.name}.{tag}-*")):
            try:
                if not candidate.is_dir() or not _is_stale(candidate):
                    continue
                size = sum(f.stat().st_size for f in candidate.rglob("*") if f.is_file())
            except OSError:  # removed meanwhile by another writer's cleanup
                continue
            shutil.rmtree(candidate, ignore_errors=True)
            removed.append(candidate)
            logger.warning(
                "removed %s (%.1f MB), the staging directory of an interrupted earlier write of %s",
                candidate,
                size / 1e6,
                out_dir,
            )
    return removed


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling of the file ``path`` to write; on clean exit it is synced and renamed onto
    ``path`` in one step, on error removed, so a reader never sees a half-written file. The temporary name ends
    in ``.tmp``, never in ``path``'s suffix: one a SIGKILL leaves behind must not match a reader's
    ``*.parquet``/``*.json`` glob (a writer that picks its format by suffix is told the format instead).
    Directories: ``staged_output``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with tmp.open("rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> Path:
    """``path.write_text(text)`` through ``atomic_path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


@contextmanager
def staged_output(out_dir: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a fresh directory path to build into; on clean exit it becomes ``out_dir``.

    The yielded path does not exist yet (LeRobot's ``create`` insists on that). On error the staging
    area is removed and ``out_dir`` is untouched. Stale staging directories of earlier, killed writes of
    ``out_dir`` are removed first (``remove_stale_staging``).
    """
    out_dir = Path(out_dir).expanduser().resolve()
    if out_dir.exists() and not overwrite:
        raise FileExistsError(f"{out_dir} already exists; pass overwrite=True (--overwrite) to replace it")
    remove_stale_staging(out_dir)
    staging_parent = _temp_sibling(out_dir, "tmp")
    lock = _lock(staging_parent)
    staging = staging_parent / "dataset"
    try:
        yield staging
        if not staging.exists():
            raise DatasetError(f"nothing was written for {out_dir}")
        replace_dir_atomically(staging, out_dir)
    finally:
        shutil.rmtree(staging_parent, ignore_errors=True)
        lock.close()


def quiet_video_encoding() -> None:
    """Keep video encoding to warnings and errors.

    SVT-AV1 (LeRobot's default AV1 encoder) prints its banner and settings, ~70 lines per video file, unless
    ``SVT_LOG`` says otherwise (1 = errors only; read when an encoder starts, an explicit value wins); libav's
    muxer adds "Starting second pass" info lines once LeRobot restores its default log callback.
    """
    os.environ.setdefault("SVT_LOG", "1")
    try:
        import av
    except ImportError:
        return
    av.logging.set_libav_level(av.logging.WARNING)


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

        if self.options.use_videos:
            quiet_video_encoding()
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
                # The writer never decodes video. Naming the decoder skips LeRobot's torchcodec probe, which
                # prints a ~100-line traceback when FFmpeg's libraries are missing (scripts/bootstrap.sh).
                video_backend="pyav",
            )
        except BaseException:
            self._stage.__exit__(*sys.exc_info())
            raise
        return self

    def add_frame(self, frame: schema.Frame | dict, task: str) -> None:
        self.dataset.add_frame(
            frame.to_lerobot(task) if isinstance(frame, schema.Frame) else {**frame, "task": task}
        )

    def save_episode(self) -> None:
        self.dataset.save_episode()
        self.episodes_saved += 1

    def discard_episode(self) -> None:
        self.dataset.clear_episode_buffer()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            with contextlib.suppress(Exception):  # already failing with the caller's exception
                self.dataset.finalize()  # stops LeRobot's writer threads; the staged files are discarded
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


class ColumnShapeError(DatasetError):
    """A list column whose rows do not all have the declared shape; ``row`` is the first bad row of the file."""

    def __init__(self, message: str, row: int | None = None):
        super().__init__(message)
        self.row = row


def declared_shapes(root: str | Path) -> dict[str, tuple[int, ...]]:
    """Shape of every non-video feature that ``meta/info.json`` declares (empty when it cannot be read)."""
    try:
        features = read_info(root)["features"]
    except DatasetError:
        return {}
    return {
        k: tuple(v.get("shape", ()))
        for k, v in features.items()
        if v.get("dtype") not in schema.NON_NUMERIC_DTYPES
    }


def load_columns(
    root: str | Path,
    columns: list[str],
    on_unreadable: "Callable[[Path, str], None] | None" = None,
    on_bad_column: "Callable[[Path, str, ColumnShapeError], None] | None" = None,
) -> dict[str, np.ndarray]:
    """Read the named columns of every data file into numpy arrays, sorted by global ``index``.

    Vector columns come back as (N, D) arrays, multi-dimensional ones as (N, *shape), with the shape checked
    row by row against the one ``meta/info.json`` declares: a ragged row or a transposed grid is an error, not
    a silent reshape. A parquet file that cannot be read, or lacks a column, raises a DatasetError naming the
    file — or, with ``on_unreadable``, is reported through it (``(path, reason)``) and skipped. A column with
    the wrong shape raises a ColumnShapeError naming the file and column — or, with ``on_bad_column``, is
    reported through it and left out of the result.
    """
    import pyarrow.parquet as pq

    wanted = list(dict.fromkeys(["index", *columns]))
    declared = declared_shapes(root)
    per_file: list[tuple[Path, dict[str, np.ndarray]]] = []
    bad: set[str] = set()
    for path in data_files(root):
        try:
            pf = pq.ParquetFile(path)
            missing = [c for c in wanted if c not in pf.schema_arrow.names]
            if missing:
                raise DatasetError(f"{path}: missing column(s) {missing}")
            table = pf.read(columns=wanted)
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for corrupt files
            reason = str(exc) if isinstance(exc, DatasetError) else f"{path}: unreadable parquet file ({exc})"
            if on_unreadable is None:
                raise DatasetError(reason) from exc
            on_unreadable(path, reason)
            continue
        arrays = {}
        for name in wanted:
            try:
                arrays[name] = column_to_numpy(
                    table.column(name), name=name, path=path, expected=declared.get(name)
                )
            except ColumnShapeError as exc:
                if on_bad_column is None:
                    raise
                on_bad_column(path, name, exc)
                bad.add(name)
        per_file.append((path, arrays))
    if not per_file:
        return {name: np.empty((0,)) for name in wanted if name not in bad}
    out = {}
    for name in wanted:
        if name in bad:
            continue
        shapes = {arrays[name].shape[1:] for _, arrays in per_file}
        if len(shapes) > 1:  # only possible for a column meta/info.json does not declare
            first = per_file[0]
            other = next((p, a) for p, a in per_file if a[name].shape[1:] != first[1][name].shape[1:])
            error = ColumnShapeError(
                f"{other[0]}: column {name}: rows have shape {other[1][name].shape[1:]}, "
                f"but {first[0]} has {first[1][name].shape[1:]}"
            )
            if on_bad_column is None:
                raise error
            on_bad_column(other[0], name, error)
            continue
        out[name] = np.concatenate([arrays[name] for _, arrays in per_file])
    if "index" not in out:
        return out
    order = np.argsort(out["index"], kind="stable")
    return {name: values[order] for name, values in out.items()}


def _is_list(type_) -> bool:
    import pyarrow as pa

    return pa.types.is_list(type_) or pa.types.is_fixed_size_list(type_) or pa.types.is_large_list(type_)


def column_to_numpy(
    column, name: str = "column", path: str | Path | None = None, expected: tuple[int, ...] | None = None
) -> np.ndarray:
    """A parquet column as numpy: (N,) for scalars, (N, *shape) for (nested) lists.

    Every row must have the same length at every nesting level (LeRobot's fixed-shape features) and, when
    ``expected`` is given, that shape; flattening and reshaping by the total would let a row of 11 values and
    one of 13 pass as two rows of 12, or a (6, 8, 3) grid pass as (8, 6, 3). Raises ColumnShapeError naming
    ``path``, ``name`` and the first bad row. A declared (1,) matches a plain scalar column.
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    where = f"{path}: column {name}" if path is not None else f"column {name}"
    values = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    if isinstance(values, pa.ExtensionArray):  # datasets' Array2D/3D: nested lists underneath
        values = values.storage
    n = len(values)
    shape: list[int] = []
    while _is_list(values.type):
        per_row = int(np.prod(shape)) if shape else 1
        if values.null_count:
            first = int(np.flatnonzero(values.is_null().to_numpy(zero_copy_only=False))[0])
            raise ColumnShapeError(
                f"{where}: row {first // per_row} is null at nesting level {len(shape) + 1} "
                f"(expected {_fmt_expected(expected)} per row)",
                row=first // per_row,
            )
        lengths = pc.list_value_length(values).to_numpy(zero_copy_only=False)
        if len(lengths) and (lengths != lengths[0]).any():
            # With a declared shape the first row that misses it is the bad one; without, the first that differs.
            want = expected[len(shape)] if expected is not None and len(expected) > len(shape) else None
            first = int(
                np.flatnonzero(
                    lengths != (want if want is not None and (lengths != want).any() else lengths[0])
                )[0]
            )
            found = sorted({int(v) for v in np.unique(lengths)})
            level = f" at nesting level {len(shape) + 1}" if shape else ""
            raise ColumnShapeError(
                f"{where}: rows do not all have the same length{level} (found lengths {found}; row {first // per_row} "
                f"has {int(lengths[first])}); expected {_fmt_expected(expected)} per row",
                row=first // per_row,
            )
        shape.append(
            int(lengths[0])
            if len(lengths)
            else (expected[len(shape)] if expected and len(expected) > len(shape) else 0)
        )
        values = values.flatten()
    found = tuple(shape)
    if expected is not None and found != tuple(expected) and not (found == () and tuple(expected) == (1,)):
        raise ColumnShapeError(
            f"{where}: rows have shape {found or '(scalar)'}, meta/info.json declares {tuple(expected)}",
            row=0,
        )
    flat = values.to_numpy(zero_copy_only=False)
    return flat if not shape else flat.reshape(n, *shape)


def _fmt_expected(expected) -> str:
    return f"shape {tuple(expected)}" if expected is not None else "one shape"


def check_table_shapes(table, features: dict, path: str | Path) -> None:
    """Every numeric column of ``table`` that ``features`` declares has exactly the declared shape (ColumnShapeError)."""
    for name, ft in features.items():
        if name in table.column_names and ft.get("dtype") not in schema.NON_NUMERIC_DTYPES:
            column_to_numpy(table.column(name), name=name, path=path, expected=tuple(ft["shape"]))


def load_wrench_table(root: str | Path) -> dict[str, np.ndarray]:
    """index, episode_index, timestamp and observation.wrench of every frame, sorted by index."""
    cols = load_columns(root, ["episode_index", "timestamp", schema.WRENCH])
    cols[schema.WRENCH] = cols[schema.WRENCH].astype(np.float32)
    return cols

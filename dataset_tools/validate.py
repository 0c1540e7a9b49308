"""``torl-dataset validate``: check a dataset against the project schema without decoding any video.

Every problem is one ``Problem`` naming the check, and where it applies the episode, frame and column,
with what was expected. Reads ``meta/`` and the numeric parquet columns only.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.data.io import ColumnShapeError, DatasetError, data_files, load_columns, read_info

LEROBOT_INDEX_COLUMNS = {
    "timestamp": ("float32", (1,)),
    "frame_index": ("int64", (1,)),
    "episode_index": ("int64", (1,)),
    "index": ("int64", (1,)),
    "task_index": ("int64", (1,)),
}
STATS_REQUIRED = ("mean", "std", "min", "max", "q01", "q99")
STATS_COLUMNS = (schema.STATE, schema.WRENCH, schema.ACTION)


@dataclass
class Problem:
    check: str
    message: str
    column: str | None = None
    episode: int | None = None
    frame: int | None = None
    file: str | None = None

    def line(self) -> str:
        where = []
        if self.file is not None:
            where.append(f"file {self.file}")
        if self.episode is not None:
            where.append(f"episode {self.episode}")
        if self.frame is not None:
            where.append(f"frame {self.frame}")
        if self.column is not None:
            where.append(f"column {self.column}")
        return f"[{self.check}] {' '.join(where) + ': ' if where else ''}{self.message}"


@dataclass
class ValidationReport:
    root: str
    problems: list[Problem]
    episodes: int = 0
    frames: int = 0
    fps: float | None = None

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_json(self) -> str:
        return json.dumps(
            {
                "root": self.root,
                "ok": self.ok,
                "episodes": self.episodes,
                "frames": self.frames,
                "fps": self.fps,
                "problems": [asdict(p) | {"line": p.line()} for p in self.problems],
            },
            indent=2,
        )


def expected_features(features: dict) -> dict[str, dict]:
    """The schema entries a dataset must have, given the optional parts (cameras, taxels) it declares."""
    cameras = tuple(c for c in schema.CAMERAS if schema.image_key(c) in features)
    image_shape = next((tuple(features[schema.image_key(c)]["shape"]) for c in cameras), (96, 128, 3))
    has_taxels = any(schema.tactile_key(p) in features for p in schema.PADS)
    options = schema.SchemaOptions(cameras=cameras, image_shape=image_shape, include_taxels=has_taxels)
    return schema.make_features(options)


class _Checker:
    def __init__(self, root: Path, expect_fps: float | None, max_per_check: int):
        self.root = root
        self.expect_fps = expect_fps
        self.max_per_check = max_per_check
        self.problems: list[Problem] = []
        self._counts: dict[tuple[str, str | None], int] = {}

    def add(self, check: str, message: str, **where) -> None:
        key = (check, where.get("column"))
        self._counts[key] = self._counts.get(key, 0) + 1
        if self._counts[key] <= self.max_per_check:
            self.problems.append(Problem(check, message, **where))

    def add_rows(
        self, check: str, column: str, bad: np.ndarray, episode: np.ndarray, frame: np.ndarray, what: str
    ) -> None:
        rows = np.flatnonzero(bad)
        for r in rows[: self.max_per_check]:
            self.add(check, what, column=column, episode=int(episode[r]), frame=int(frame[r]))
        if len(rows) > self.max_per_check:
            self.problems.append(
                Problem(
                    check, f"{len(rows) - self.max_per_check} more frame(s) with this problem", column=column
                )
            )

    @staticmethod
    def _locate(path: Path, row: int | None) -> dict:
        """episode and frame of row ``row`` of one data file (empty when they cannot be read)."""
        import pyarrow.parquet as pq

        if row is None:
            return {}
        try:
            table = pq.read_table(path, columns=["episode_index", "frame_index"])
            return {
                "episode": int(table.column("episode_index")[row].as_py()),
                "frame": int(table.column("frame_index")[row].as_py()),
            }
        except Exception:  # noqa: BLE001 - the location is a courtesy; the problem is reported either way
            return {}

    # -- metadata ---------------------------------------------------------------------------------------
    def check_features(self, features: dict) -> None:
        expected = expected_features(features)
        for key, want in expected.items():
            got = features.get(key)
            if got is None:
                self.add(
                    "missing_column",
                    f"required by the schema ({want['dtype']} {tuple(want['shape'])})",
                    column=key,
                )
                continue
            if got.get("dtype") != want["dtype"] and not (
                key.startswith(schema.IMAGE_PREFIX) and got.get("dtype") in ("image", "video")
            ):
                self.add("dtype", f"dtype {got.get('dtype')}, expected {want['dtype']}", column=key)
            if tuple(got.get("shape", ())) != tuple(want["shape"]) and not key.startswith(
                schema.IMAGE_PREFIX
            ):
                self.add(
                    "shape",
                    f"shape {tuple(got.get('shape', ()))}, expected {tuple(want['shape'])}",
                    column=key,
                )
            if key in (schema.STATE, schema.WRENCH, schema.ACTION) and list(got.get("names") or []) != list(
                want["names"]
            ):
                self.add("names", f"names {got.get('names')}, expected {want['names']}", column=key)
        first_camera = None
        for key in features:
            if key.startswith(schema.IMAGE_PREFIX):
                shape = tuple(features[key].get("shape", ()))
                video = features[key].get("info") or {}
                stored = tuple(video.get(k) for k in ("video.height", "video.width", "video.channels"))
                if len(shape) != 3 or shape[2] != 3:
                    self.add("shape", f"image shape {shape}, expected (H, W, 3)", column=key)
                elif first_camera is not None and shape != first_camera[1]:
                    self.add(
                        "shape",
                        f"image shape {shape}, but {first_camera[0]} has {first_camera[1]}; the schema "
                        "expects one image shape for every camera",
                        column=key,
                    )
                elif features[key].get("dtype") == "video" and None not in stored and stored != shape:
                    self.add(
                        "shape",
                        f"videos are encoded as (H, W, C) = {stored} (features['{key}']['info']), "
                        f"meta/info.json declares {shape}",
                        column=key,
                    )
                if first_camera is None and len(shape) == 3:
                    first_camera = (key, shape)
            if key not in expected and key not in LEROBOT_INDEX_COLUMNS:
                hint = (
                    f"; known cameras are {list(schema.CAMERAS)}"
                    if key.startswith(schema.IMAGE_PREFIX)
                    else ""
                )
                self.add("extra_column", f"not part of the schema{hint}", column=key)
        tactile = [schema.tactile_key(p) for p in schema.PADS]
        if any(k in features for k in tactile) and not all(k in features for k in tactile):
            self.add(
                "missing_column",
                "raw taxels must be given for both pads or neither",
                column=next(k for k in tactile if k not in features),
            )
        stage = features.get(schema.STAGE)
        if stage is not None:
            labels = stage.get(schema.LABELS_KEY)
            if not labels or not isinstance(labels, list):
                self.add(
                    "stage_labels",
                    f"no stage label names in meta/info.json features['{schema.STAGE}']['{schema.LABELS_KEY}']",
                    column=schema.STAGE,
                )
            elif len(set(labels)) != len(labels):
                self.add("stage_labels", f"stage label names are not unique: {labels}", column=schema.STAGE)

    def check_stats(self, features: dict) -> None:
        path = self.root / "meta" / "stats.json"
        if not path.is_file():
            self.add("stats", "meta/stats.json is missing; run `torl-dataset stats`", file=str(path))
            return
        try:
            stats = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            self.add("stats", f"not valid JSON ({exc})", file=str(path))
            return
        for key in STATS_COLUMNS:
            if key not in features:
                continue
            entry = stats.get(key)
            if entry is None:
                self.add("stats", "no statistics for this column; run `torl-dataset stats`", column=key)
                continue
            want = tuple(features[key]["shape"])
            for stat in STATS_REQUIRED:
                if stat not in entry:
                    self.add("stats", f"statistic '{stat}' missing", column=key)
                    continue
                value = np.asarray(entry[stat], dtype=np.float64)
                if value.shape != want:
                    self.add(
                        "stats",
                        f"'{stat}' has shape {value.shape}, expected {want} (the column's shape)",
                        column=key,
                    )
                elif not np.all(np.isfinite(value)):
                    self.add("stats", f"'{stat}' is not finite", column=key)

    # -- data -------------------------------------------------------------------------------------------
    def check_data(self, info: dict) -> tuple[int, int]:
        features = info["features"]
        numeric = [k for k, v in features.items() if v.get("dtype") not in schema.NON_NUMERIC_DTYPES]
        numeric = [k for k in numeric if k != "index"]

        def unreadable(path: Path, reason: str) -> None:
            self.add("unreadable_file", reason.removeprefix(f"{path}: "), file=str(path))

        def bad_shape(path: Path, column: str, error: ColumnShapeError) -> None:
            self.add(
                "shape",
                str(error).removeprefix(f"{path}: column {column}: "),
                column=column,
                file=str(path),
                **self._locate(path, error.row),
            )

        try:
            cols = load_columns(self.root, numeric, on_unreadable=unreadable, on_bad_column=bad_shape)
        except DatasetError as exc:
            self.add("unreadable_file", str(exc))
            return 0, 0
        if "index" not in cols:
            return 0, 0
        n = len(cols["index"])
        if n == 0:
            return 0, 0
        episode = cols.get("episode_index", np.zeros(n, dtype=np.int64)).reshape(n)
        frame = cols.get("frame_index", np.arange(n)).reshape(n)

        for key in numeric:
            if key not in cols:  # its shape was already reported; its values cannot be trusted
                continue
            values = cols[key]
            want_dtype = features[key]["dtype"]
            if want_dtype != "bool" and np.dtype(values.dtype) != np.dtype(want_dtype):
                self.add("dtype", f"stored as {values.dtype}, meta/info.json says {want_dtype}", column=key)
            if np.issubdtype(values.dtype, np.floating):
                flat = values.reshape(n, -1)
                bad = ~np.isfinite(flat).all(axis=1)
                if bad.any():
                    self.add_rows(
                        "non_finite", key, bad, episode, frame, "NaN or Inf value (expected finite numbers)"
                    )

        if schema.WRENCH in cols and cols[schema.WRENCH].shape[1:] == (schema.WRENCH_DIM,):
            w = cols[schema.WRENCH].reshape(n, 2, 6)
            force_bad = (
                np.nan_to_num(np.abs(w[:, :, :3]), nan=0.0).max(axis=(1, 2)) > schema.WRENCH_OUTLIER_FORCE_N
            )
            torque_bad = (
                np.nan_to_num(np.abs(w[:, :, 3:]), nan=0.0).max(axis=(1, 2)) > schema.WRENCH_OUTLIER_TORQUE_NM
            )
            self.add_rows(
                "wrench_outlier",
                schema.WRENCH,
                force_bad | torque_bad,
                episode,
                frame,
                f"|force| > {schema.WRENCH_OUTLIER_FORCE_N} N or |torque| > {schema.WRENCH_OUTLIER_TORQUE_NM} N*m "
                "(check units: N and N*m expected)",
            )
        if schema.IS_INTERVENTION in cols:
            src = cols[schema.IS_INTERVENTION].reshape(n)
            bad = ~np.isin(src, (0.0, 1.0))
            self.add_rows(
                "control_source",
                schema.IS_INTERVENTION,
                bad,
                episode,
                frame,
                "value not in {0.0 (policy), 1.0 (human)}",
            )
        labels = (features.get(schema.STAGE) or {}).get(schema.LABELS_KEY)
        if schema.STAGE in cols and labels:
            stage = cols[schema.STAGE].reshape(n)
            bad = (stage < 0) | (stage >= len(labels))
            self.add_rows(
                "stage_labels",
                schema.STAGE,
                bad,
                episode,
                frame,
                f"stage value outside 0..{len(labels) - 1} ({', '.join(labels)})",
            )

        self.check_time(cols, n, episode, frame, float(info["fps"]))
        self.check_stored_images(features)
        return len(np.unique(episode)), n

    def check_stored_images(self, features: dict) -> None:
        """Images stored in the parquet files (dtype image) have the declared (H, W, 3), read from each file's header."""
        import io

        import pyarrow.parquet as pq
        from PIL import Image

        keys = [
            k for k, v in features.items() if k.startswith(schema.IMAGE_PREFIX) and v.get("dtype") == "image"
        ]
        if not keys:
            return
        for path in data_files(self.root):  # check_data read them already, so there is at least one
            try:
                table = pq.read_table(path, columns=[*keys, "episode_index", "frame_index"])
            except Exception:  # noqa: BLE001 - an unreadable file is already reported by check_data
                continue
            episode = table.column("episode_index").to_pylist()
            frame = table.column("frame_index").to_pylist()
            for key in keys:
                want = tuple(features[key]["shape"])
                for row, cell in enumerate(table.column(key).to_pylist()):
                    data = cell.get("bytes") if isinstance(cell, dict) else None
                    if not data:
                        continue
                    try:
                        with Image.open(io.BytesIO(data)) as image:  # reads the header only, no decode
                            found = (image.height, image.width, len(image.getbands()))
                    except Exception as exc:  # noqa: BLE001 - PIL raises several types for broken images
                        self.add(
                            "image",
                            f"unreadable image ({exc})",
                            column=key,
                            file=str(path),
                            episode=episode[row],
                            frame=frame[row],
                        )
                        continue
                    if found != want:
                        self.add(
                            "shape",
                            f"image has (H, W, C) = {found}, meta/info.json declares {want}",
                            column=key,
                            file=str(path),
                            episode=episode[row],
                            frame=frame[row],
                        )

    def check_time(self, cols: dict, n: int, episode: np.ndarray, frame: np.ndarray, fps: float) -> None:
        if "timestamp" not in cols:
            return
        ts = cols["timestamp"].reshape(n).astype(np.float64)
        same = episode[1:] == episode[:-1]
        dt = np.diff(ts)
        backwards = np.r_[False, same & (dt <= 0)]
        self.add_rows(
            "timestamps",
            "timestamp",
            backwards,
            episode,
            frame,
            "timestamp does not increase within the episode (expected strictly increasing)",
        )
        spacing_bad = np.r_[False, same & (dt > 0) & (np.abs(dt - 1.0 / fps) > 0.25 / fps)]
        self.add_rows(
            "timestamps",
            "timestamp",
            spacing_bad,
            episode,
            frame,
            f"timestamp step differs from 1/fps = {1.0 / fps:.4f} s by more than 25%",
        )
        gap = np.r_[frame[0] != 0, np.where(same, frame[1:] != frame[:-1] + 1, frame[1:] != 0)]
        self.add_rows(
            "frame_index",
            "frame_index",
            gap,
            episode,
            frame,
            "frame_index is not contiguous from 0 within the episode",
        )

    def check_episodes(self, info: dict, counted_frames: int, counted_episodes: int) -> None:
        import pyarrow.parquet as pq

        files = sorted((self.root / "meta" / "episodes").glob("**/*.parquet"))
        if not files:
            self.add("episodes", "meta/episodes/ has no parquet files")
            return
        lengths = {}
        for path in files:
            try:
                table = pq.read_table(path, columns=["episode_index", "length"])
            except Exception as exc:  # noqa: BLE001
                self.add("unreadable_file", f"unreadable episode metadata ({exc})", file=str(path))
                continue
            for ep, length in zip(
                table.column("episode_index").to_pylist(), table.column("length").to_pylist(), strict=True
            ):
                lengths[int(ep)] = int(length)
        try:
            cols = load_columns(self.root, ["episode_index"], on_unreadable=lambda *_: None)
        except DatasetError:
            return
        eps, counts = np.unique(cols["episode_index"], return_counts=True) if len(cols["index"]) else ([], [])
        counted = {int(e): int(c) for e, c in zip(eps, counts, strict=True)}
        for ep, length in sorted(lengths.items()):
            got = counted.get(ep, 0)
            if got != length:
                self.add("episode_length", f"meta/episodes says {length} frames, data has {got}", episode=ep)
            if length < 1:
                self.add("episode_length", "empty episode", episode=ep)
        for ep in sorted(set(counted) - set(lengths)):
            self.add("episode_length", "frames in data/ but no entry in meta/episodes", episode=ep)
        if info.get("total_frames") is not None and int(info["total_frames"]) != counted_frames:
            self.add(
                "episode_length",
                f"meta/info.json total_frames={info['total_frames']}, data has {counted_frames}",
            )
        if info.get("total_episodes") is not None and int(info["total_episodes"]) != counted_episodes:
            self.add(
                "episode_length",
                f"meta/info.json total_episodes={info['total_episodes']}, data has {counted_episodes}",
            )


def validate(root: str | Path, expect_fps: float | None = None, max_per_check: int = 10) -> ValidationReport:
    """Validate ``root``. Raises DatasetError when ``root`` is not a LeRobot v3 dataset at all."""
    root = Path(root)
    info = read_info(root)
    checker = _Checker(root, expect_fps, max_per_check)
    fps = info["fps"]
    if not isinstance(fps, (int, float)) or fps <= 0:
        checker.add("fps", f"fps {fps!r} in meta/info.json, expected a positive number")
        fps = None
    elif expect_fps is not None and abs(float(fps) - expect_fps) > 1e-9:
        checker.add("fps", f"fps {fps}, expected {expect_fps}")
    checker.check_features(info["features"])
    episodes, frames = checker.check_data(info) if fps else (0, 0)
    checker.check_episodes(info, frames, episodes)
    checker.check_stats(info["features"])
    return ValidationReport(str(root), checker.problems, episodes, frames, fps)

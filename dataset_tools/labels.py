"""``torl-dataset label-stages``: write per-frame stage labels from frame ranges per episode.

Ranges file (CSV with a header, or JSON):
    episode,start,end,stage          # end exclusive; stage = label name or integer
    0,40,95,cup_insert
or  [{"episode": 0, "start": 40, "end": 95, "stage": "cup_insert"}, ...]
Frames not covered by a range get ``--default`` (``base``). Overlapping or out-of-range ranges and
unknown stage names are rejected before anything is written.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dataset_tools.rewrite import column_numpy, rewrite_dataset, set_column
from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetError, read_info


@dataclass(frozen=True)
class StageRange:
    episode: int
    start: int
    end: int  # exclusive
    stage: int
    source: str  # "file:line" for error messages


def read_ranges(path: str | Path, labels: tuple[str, ...]) -> list[StageRange]:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: ranges file not found")
    if path.suffix.lower() == ".json":
        try:
            rows = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{path}: not valid JSON ({exc})") from exc
        if not isinstance(rows, list):
            raise DatasetError(f"{path}: expected a JSON list of {{episode, start, end, stage}} objects")
        entries = [(f"{path}[{i}]", r) for i, r in enumerate(rows)]
    else:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            entries = [(f"{path}:{i + 2}", r) for i, r in enumerate(reader)]
    ranges = []
    for where, row in entries:
        try:
            episode, start, end = int(row["episode"]), int(row["start"]), int(row["end"])
            stage_value = str(row["stage"]).strip()
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{where}: expected integer episode,start,end and a stage ({exc!r})") from exc
        if stage_value in labels:
            stage = labels.index(stage_value)
        elif stage_value.lstrip("-").isdigit() and 0 <= int(stage_value) < len(labels):
            stage = int(stage_value)
        else:
            raise DatasetError(f"{where}: stage '{stage_value}' is not one of {list(labels)}")
        if start >= end or start < 0:
            raise DatasetError(f"{where}: range [{start}, {end}) is empty or negative")
        ranges.append(StageRange(episode, start, end, stage, where))
    return ranges


def check_ranges(ranges: list[StageRange], lengths: dict[int, int]) -> None:
    by_episode: dict[int, list[StageRange]] = {}
    for r in ranges:
        if r.episode not in lengths:
            raise DatasetError(
                f"{r.source}: episode {r.episode} is not in the dataset (episodes {min(lengths)}..{max(lengths)})"
            )
        if r.end > lengths[r.episode]:
            raise DatasetError(
                f"{r.source}: range [{r.start}, {r.end}) exceeds episode {r.episode}'s {lengths[r.episode]} frames"
            )
        by_episode.setdefault(r.episode, []).append(r)
    for episode, rs in by_episode.items():
        rs.sort(key=lambda r: r.start)
        for a, b in zip(rs, rs[1:]):
            if b.start < a.end:
                raise DatasetError(
                    f"{b.source}: range [{b.start}, {b.end}) overlaps {a.source} [{a.start}, {a.end}) in episode {episode}"
                )


def label_stages(
    root: str | Path,
    ranges_path: str | Path,
    out: str | Path | None = None,
    labels: tuple[str, ...] | None = None,
    default: str = "base",
    overwrite: bool = False,
) -> Path:
    from dataset_tools.convert import _episode_lengths

    root = Path(root).resolve()
    out = Path(out).resolve() if out is not None else root
    info = read_info(root)
    features = {k: dict(v) for k, v in info["features"].items()}
    if schema.STAGE not in features:
        raise DatasetError(
            f"{root}: no '{schema.STAGE}' column; convert it first (`torl-dataset from-state`)"
        )
    labels = (
        tuple(labels)
        if labels
        else tuple(features[schema.STAGE].get(schema.LABELS_KEY) or schema.DEFAULT_STAGE_LABELS)
    )
    if default not in labels:
        raise DatasetError(f"--default '{default}' is not one of the stage labels {list(labels)}")
    features[schema.STAGE][schema.LABELS_KEY] = list(labels)
    ranges = read_ranges(ranges_path, labels)
    check_ranges(ranges, _episode_lengths(root))

    def transform(table, path):
        n = table.num_rows
        episode = column_numpy(table, "episode_index").reshape(n)
        frame = column_numpy(table, "frame_index").reshape(n)
        stage = np.full(n, labels.index(default), np.int64)
        for r in ranges:
            stage[(episode == r.episode) & (frame >= r.start) & (frame < r.end)] = r.stage
        return set_column(table, schema.STAGE, stage)

    rewrite_dataset(root, out, features, transform, overwrite=overwrite)
    return out

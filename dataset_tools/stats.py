"""``torl-dataset stats``: recompute per-episode and dataset statistics of the numeric columns.

Uses LeRobot's own ``compute_episode_stats``/``aggregate_stats`` (so the numbers match what LeRobot
would write), reads numeric parquet columns only, keeps the existing image/video statistics, and writes
``meta/stats.json`` and the per-episode ``stats/*`` columns of ``meta/episodes`` atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.data.io import atomic_path, atomic_write_text, load_columns, read_info

INDEX_COLUMNS = ("index", "episode_index", "frame_index", "timestamp", "task_index")


def numeric_features(features: dict) -> dict[str, dict]:
    return {
        k: v
        for k, v in features.items()
        if v.get("dtype") not in schema.NON_NUMERIC_DTYPES and k not in INDEX_COLUMNS
    }


def compute_stats(root: str | Path) -> tuple[dict[int, dict], dict]:
    """(per-episode stats, aggregated stats) for every numeric column of the dataset at ``root``."""
    from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats

    info = read_info(root)
    features = numeric_features(info["features"])
    cols = load_columns(root, ["episode_index", *features])
    episode = cols["episode_index"].reshape(-1)
    per_episode: dict[int, dict] = {}
    for ep in np.unique(episode):
        rows = episode == ep
        data = {}
        for key, ft in features.items():
            values = cols[key][rows]
            data[key] = (
                values.reshape(len(values), *ft["shape"]) if values.ndim > 1 else values.reshape(-1, 1)
            )
        per_episode[int(ep)] = compute_episode_stats(data, features)
    return per_episode, aggregate_stats(list(per_episode.values()))


def _jsonable(stats: dict) -> dict:
    return {k: {s: np.asarray(v).tolist() for s, v in d.items()} for k, d in stats.items()}


def write_stats(root: str | Path, per_episode: dict[int, dict], aggregated: dict) -> None:
    """Merge ``aggregated`` into meta/stats.json (other keys kept) and rewrite per-episode stats columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    stats_path = root / "meta" / "stats.json"
    existing = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
    existing.update(_jsonable(aggregated))
    for files in sorted((root / "meta" / "episodes").glob("**/*.parquet")):
        table = pq.read_table(files)
        recomputed_keys = set(aggregated)
        keep = [
            c
            for c in table.column_names
            if not (c.startswith("stats/") and c.split("/")[1] in recomputed_keys)
        ]
        table = table.select(keep)
        eps = table.column("episode_index").to_pylist()
        for key in sorted(recomputed_keys):
            for stat in sorted(next(iter(per_episode.values()))[key]):
                values = [np.asarray(per_episode[int(e)][key][stat]).reshape(-1).tolist() for e in eps]
                table = table.append_column(f"stats/{key}/{stat}", pa.array(values))
        with atomic_path(files) as tmp:
            pq.write_table(table, tmp)
    atomic_write_text(stats_path, json.dumps(existing, indent=4))


def recompute_stats(root: str | Path) -> dict:
    per_episode, aggregated = compute_stats(root)
    write_stats(root, per_episode, aggregated)
    return aggregated

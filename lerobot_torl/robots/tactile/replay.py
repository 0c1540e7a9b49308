"""Plays a recorded dataset's fingertip data back as a live pad, in real time.

Reads parquet directly (no torch, no video decode): ``observation.wrench`` when the dataset is in the
project schema, else the ``<pad>.fx .. <pad>.tz`` entries of ``observation.state`` (stock
``lerobot-record`` layout); taxels from ``observation.tactile.<pad>`` when recorded, zeros otherwise.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.robots.tactile.base import TactileError, TactileFrame, TactileSensor
from lerobot_torl.robots.tactile.configs import ReplayTactileConfig


def _wrench_source(info: dict, pad: str, root: Path) -> tuple[str, list[int]]:
    """(column, indices of fx..tz for ``pad``) from the feature names in meta/info.json."""
    wanted = [f"{pad}.{axis}" for axis in schema.WRENCH_AXES]
    for column in (schema.WRENCH, schema.STATE):
        names = info["features"].get(column, {}).get("names")
        if isinstance(names, dict):  # LeRobot sometimes nests names as {"motors": [...]}
            names = next(iter(names.values()), [])
        if names and all(n in names for n in wanted):
            return column, [names.index(n) for n in wanted]
    raise TactileError(
        f"{root / 'meta' / 'info.json'}: no column carries {wanted}; expected '{schema.WRENCH}' with names "
        f"{list(schema.WRENCH_NAMES)} or those names inside '{schema.STATE}'"
    )


class ReplayTactileSensor(TactileSensor):
    def __init__(self, config: ReplayTactileConfig, pad: str):
        super().__init__(config, pad)
        self._wrench: np.ndarray | None = None
        self._taxels: np.ndarray | None = None
        self._dataset_fps = 0
        self._t0 = 0.0

    def _open(self) -> None:
        from lerobot_torl.data.io import DatasetError, load_columns, read_info

        if self.config.root is None:
            raise TactileError(
                "replay tactile backend needs a dataset: set --...tactile.<pad>.root=<dataset dir>"
            )
        root = Path(self.config.root).expanduser()
        try:
            info = read_info(root)
            column, indices = _wrench_source(info, self.pad, root)
            taxel_column = schema.tactile_key(self.pad)
            has_taxels = taxel_column in info["features"]
            columns = [column, "episode_index"] + ([taxel_column] if has_taxels else [])
            data = load_columns(root, columns)
        except DatasetError as exc:
            raise TactileError(f"replay tactile pad '{self.pad}': {exc}") from exc
        keep = np.ones(len(data["index"]), dtype=bool)
        if self.config.episode is not None:
            keep = data["episode_index"] == self.config.episode
            if not keep.any():
                episodes = sorted(set(data["episode_index"].tolist()))
                raise TactileError(
                    f"{root}: episode {self.config.episode} not found; episodes are {episodes}"
                )
        self._wrench = np.asarray(data[column][keep][:, indices], dtype=np.float32)
        n = len(self._wrench)
        shape = (n, self.config.rows, self.config.cols, 3)
        if has_taxels:
            taxels = np.asarray(data[taxel_column][keep], dtype=np.float32)
            if taxels.shape != shape:  # same element count with rows and columns swapped is still wrong
                raise TactileError(
                    f"{root}: column '{taxel_column}' has shape {taxels.shape[1:]}, expected "
                    f"({self.config.rows}, {self.config.cols}, 3)"
                )
            self._taxels = taxels
        else:
            self._taxels = np.zeros(shape, dtype=np.float32)
        self._dataset_fps = int(info["fps"])
        self._t0 = time.monotonic()

    @property
    def num_samples(self) -> int:
        return 0 if self._wrench is None else len(self._wrench)

    def _read_sample(self) -> TactileFrame | None:
        now = time.monotonic()
        i = int((now - self._t0) * self._dataset_fps)
        n = len(self._wrench)
        if i >= n:
            if not self.config.loop:
                return None  # the recording ended: the pad goes silent and turns stale
            i %= n
        return TactileFrame(
            t=now, taxels=self._taxels[i], wrench=self._wrench[i], device_t=i / self._dataset_fps
        )

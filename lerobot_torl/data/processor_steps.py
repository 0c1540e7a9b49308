"""LeRobot processor steps for the wrench windows (registered; saved and loaded with a policy's processors).

``torl_wrench_windows`` runs in a policy's preprocessor during ``lerobot-train``. LeRobot applies one set
of ``observation_delta_indices`` to every ``observation.*`` key, so windowing the wrench through
``delta_timestamps`` would decode every camera J+H times per sample. Instead the step looks up each
sample's ``index`` in the dataset's wrench table (parquet columns, read once) and adds:

- ``observation.wrench_history`` (B, J, 12): current-centred history scaled by the dataset wrench std,
- ``observation.wrench_history_is_pad`` (B, J): samples before the episode start,
- ``wrench_future_residual`` (B, H, 12): (w_{t+k} - w_t) / std, k < H, the future-wrench targets,
- ``wrench_future_residual_is_pad`` (B, H): steps past the episode end.

Batches without ``index`` (evaluation, deployment) pass through unchanged: the policy then builds the
history from its own ``WrenchHistoryBuffer`` of normalised ``observation.wrench`` — identical values,
since (w_i - w_t)/std equals the difference of the MEAN_STD-normalised samples.

Which dataset the table comes from is never saved with a checkpoint (no machine-specific path in
``policy_preprocessor.json``): it is the dataset LeRobot's ``make_policy`` hands to the policy
(``register_training_dataset``), so training, resuming and fine-tuning a checkpoint on another dataset all
read the dataset being trained on. A step built with an explicit ``dataset_root`` (direct use) reads that one.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import TransitionKey
from lerobot.processor.pipeline import ProcessorStep, ProcessorStepRegistry

from lerobot_torl.data import schema
from lerobot_torl.data.wrench import (
    FUTURE_HORIZON,
    HISTORY_LEN,
    HISTORY_WINDOW_S,
    WrenchWindowTable,
    centred_history,
    future_residuals,
)

logger = logging.getLogger(__name__)

WRENCH_HISTORY = "observation.wrench_history"
WRENCH_HISTORY_IS_PAD = "observation.wrench_history_is_pad"
WRENCH_FUTURE_RESIDUAL = "wrench_future_residual"
WRENCH_FUTURE_RESIDUAL_IS_PAD = "wrench_future_residual_is_pad"


# LeRobot's NormalizerProcessorStep divides MEAN_STD features by (std + 1e-8); using the same denominator
# keeps the centred history bit-for-bit equal to differences of normalised observation.wrench samples.
NORMALIZER_EPS = 1e-8

# The dataset the current process trains on, registered from the ``dataset_meta`` LeRobot's make_policy passes
# (the only channel lerobot-train offers to a preprocessor loaded from a checkpoint's JSON).
_training_dataset: dict[str, object] = {}


def register_training_dataset(root: str | os.PathLike, fps: float) -> None:
    _training_dataset.update(root=str(root), fps=float(fps))


def wrench_std_from_stats(dataset_stats: dict | None, eps: float = NORMALIZER_EPS) -> list[float]:
    """The per-channel wrench denominator every method uses: the dataset std plus LeRobot's eps."""
    if not dataset_stats or schema.WRENCH not in dataset_stats or "std" not in dataset_stats[schema.WRENCH]:
        raise KeyError(
            f"dataset stats have no '{schema.WRENCH}' std; run `torl-dataset stats` on the dataset"
        )
    std = np.asarray(dataset_stats[schema.WRENCH]["std"], dtype=np.float64).reshape(-1)
    if std.shape != (schema.WRENCH_DIM,):
        raise ValueError(f"'{schema.WRENCH}' std must have {schema.WRENCH_DIM} entries, got {std.shape}")
    return (std + eps).tolist()


@ProcessorStepRegistry.register("torl_wrench_windows")
@dataclass
class WrenchWindowsProcessorStep(ProcessorStep):
    """Adds the centred wrench history and future residual targets to a training batch (see module doc)."""

    wrench_std: list[float] = field(default_factory=lambda: [1.0] * schema.WRENCH_DIM)
    # Where the wrench table is read from; None = the registered training dataset. Runtime only, never saved.
    dataset_root: str | None = None
    fps: float = schema.FPS
    history_len: int = HISTORY_LEN
    history_window_s: float = HISTORY_WINDOW_S
    future_horizon: int = FUTURE_HORIZON

    def __post_init__(self) -> None:
        if len(self.wrench_std) != schema.WRENCH_DIM:
            raise ValueError(f"wrench_std must have {schema.WRENCH_DIM} entries, got {len(self.wrench_std)}")
        self._table: WrenchWindowTable | None = None
        self._table_source: tuple[str, float] | None = None

    def _resolve_source(self) -> tuple[str, float]:
        if self.dataset_root is not None:
            return self.dataset_root, self.fps
        if not _training_dataset:
            raise RuntimeError(
                "torl_wrench_windows got a batch with 'index' but knows no dataset to read wrench "
                "from (lerobot-train registers it through make_policy's dataset metadata)"
            )
        return str(_training_dataset["root"]), float(_training_dataset["fps"])

    @property
    def table(self) -> WrenchWindowTable:
        """The wrench table of the source dataset, resolved and read once (on the first training batch)."""
        if self._table is None:
            from lerobot_torl.data.io import load_wrench_table

            root, fps = self._table_source = self._resolve_source()
            logger.info("torl_wrench_windows: wrench windows from %s", root)
            self._table = WrenchWindowTable(
                load_wrench_table(root), fps, self.history_len, self.history_window_s, self.future_horizon
            )
        return self._table

    def _check_same_dataset(self, rows: np.ndarray, complementary: dict) -> None:
        """The batch's episode_index must match the table's: a mismatch means another dataset's table."""
        episode = complementary.get("episode_index")
        if episode is None:
            return
        episode = episode.detach().cpu().numpy() if isinstance(episode, torch.Tensor) else np.asarray(episode)
        if not np.array_equal(np.ravel(episode), self.table.episode_index[rows]):
            raise RuntimeError(
                f"torl_wrench_windows: batch frames do not belong to the dataset at {self._table_source[0]} "
                "(episode_index differs); the wrench table must come from the dataset being trained on"
            )

    def __call__(self, transition):
        complementary = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        if "index" not in complementary:
            return transition
        index = complementary["index"]
        index = np.atleast_1d(
            index.detach().cpu().numpy() if isinstance(index, torch.Tensor) else np.asarray(index)
        )
        windows = self.table.windows(index)
        self._check_same_dataset(self.table.rows(index), complementary)
        std = np.asarray(self.wrench_std, dtype=np.float32)
        history = centred_history(windows.history, windows.current) / std
        residual = future_residuals(windows.future, windows.current) / std

        transition = dict(transition)
        observation = dict(transition.get(TransitionKey.OBSERVATION) or {})
        observation[WRENCH_HISTORY] = torch.from_numpy(np.ascontiguousarray(history, dtype=np.float32))
        observation[WRENCH_HISTORY_IS_PAD] = torch.from_numpy(windows.history_is_pad.copy())
        complementary = dict(complementary)
        complementary[WRENCH_FUTURE_RESIDUAL] = torch.from_numpy(
            np.ascontiguousarray(residual, dtype=np.float32)
        )
        complementary[WRENCH_FUTURE_RESIDUAL_IS_PAD] = torch.from_numpy(windows.future_is_pad.copy())
        transition[TransitionKey.OBSERVATION] = observation
        transition[TransitionKey.COMPLEMENTARY_DATA] = complementary
        return transition

    def get_config(self) -> dict[str, Any]:
        return {
            "wrench_std": list(self.wrench_std),
            "fps": self.fps,
            "history_len": self.history_len,
            "history_window_s": self.history_window_s,
            "future_horizon": self.future_horizon,
        }

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        # Training-only derived keys: they are not dataset or robot features, so the feature map is unchanged.
        return features

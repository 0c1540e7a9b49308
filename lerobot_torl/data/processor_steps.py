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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor.pipeline import ProcessorStep, ProcessorStepRegistry
from lerobot.processor import TransitionKey

from lerobot_torl.data import schema
from lerobot_torl.data.wrench import (
    FUTURE_HORIZON,
    HISTORY_LEN,
    HISTORY_WINDOW_S,
    WrenchWindowTable,
    centred_history,
    future_residuals,
)

WRENCH_HISTORY = "observation.wrench_history"
WRENCH_HISTORY_IS_PAD = "observation.wrench_history_is_pad"
WRENCH_FUTURE_RESIDUAL = "wrench_future_residual"
WRENCH_FUTURE_RESIDUAL_IS_PAD = "wrench_future_residual_is_pad"


def wrench_std_from_stats(dataset_stats: dict | None, eps: float = 1e-6) -> list[float]:
    """The per-channel wrench std every method uses (floored so a silent channel does not blow up)."""
    if not dataset_stats or schema.WRENCH not in dataset_stats or "std" not in dataset_stats[schema.WRENCH]:
        raise KeyError(f"dataset stats have no '{schema.WRENCH}' std; run `torl-dataset stats` on the dataset")
    std = np.asarray(dataset_stats[schema.WRENCH]["std"], dtype=np.float64).reshape(-1)
    if std.shape != (schema.WRENCH_DIM,):
        raise ValueError(f"'{schema.WRENCH}' std must have {schema.WRENCH_DIM} entries, got {std.shape}")
    return np.maximum(std, eps).tolist()


@ProcessorStepRegistry.register("torl_wrench_windows")
@dataclass
class WrenchWindowsProcessorStep(ProcessorStep):
    """Adds the centred wrench history and future residual targets to a training batch (see module doc)."""

    wrench_std: list[float] = field(default_factory=lambda: [1.0] * schema.WRENCH_DIM)
    dataset_root: str | None = None  # where the wrench table is read from; None = pass-through only
    fps: float = schema.FPS
    history_len: int = HISTORY_LEN
    history_window_s: float = HISTORY_WINDOW_S
    future_horizon: int = FUTURE_HORIZON

    def __post_init__(self) -> None:
        if len(self.wrench_std) != schema.WRENCH_DIM:
            raise ValueError(f"wrench_std must have {schema.WRENCH_DIM} entries, got {len(self.wrench_std)}")
        self._table: WrenchWindowTable | None = None

    @property
    def table(self) -> WrenchWindowTable:
        if self._table is None:
            from lerobot_torl.data.io import load_wrench_table

            if self.dataset_root is None:
                raise RuntimeError("torl_wrench_windows got a batch with 'index' but has no dataset_root")
            self._table = WrenchWindowTable(
                load_wrench_table(self.dataset_root), self.fps, self.history_len, self.history_window_s, self.future_horizon
            )
        return self._table

    def __call__(self, transition):
        complementary = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        if "index" not in complementary or self.dataset_root is None:
            return transition
        index = complementary["index"]
        index = index.detach().cpu().numpy() if isinstance(index, torch.Tensor) else np.asarray(index)
        windows = self.table.windows(np.atleast_1d(index))
        std = np.asarray(self.wrench_std, dtype=np.float32)
        history = centred_history(windows.history, windows.current) / std
        residual = future_residuals(windows.future, windows.current) / std

        transition = dict(transition)
        observation = dict(transition.get(TransitionKey.OBSERVATION) or {})
        observation[WRENCH_HISTORY] = torch.from_numpy(np.ascontiguousarray(history, dtype=np.float32))
        observation[WRENCH_HISTORY_IS_PAD] = torch.from_numpy(windows.history_is_pad.copy())
        complementary = dict(complementary)
        complementary[WRENCH_FUTURE_RESIDUAL] = torch.from_numpy(np.ascontiguousarray(residual, dtype=np.float32))
        complementary[WRENCH_FUTURE_RESIDUAL_IS_PAD] = torch.from_numpy(windows.future_is_pad.copy())
        transition[TransitionKey.OBSERVATION] = observation
        transition[TransitionKey.COMPLEMENTARY_DATA] = complementary
        return transition

    def get_config(self) -> dict[str, Any]:
        return {
            "wrench_std": list(self.wrench_std),
            "dataset_root": self.dataset_root,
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

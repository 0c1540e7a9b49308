"""Wrench windows (paper App. A.2; docs/dataset.md): the current-centred history and the future residual targets.

One implementation serves training and deployment. ``sample_series`` reads a (fractional) position of
one episode's wrench series, clamping at the episode's edges and flagging those samples as padding;
the dataset lookup (``WrenchWindowTable``, training) and the rolling buffer (``WrenchHistoryBuffer``,
inference) both call it, so a history seen at deployment is built exactly as the one seen in training.

Works on numpy arrays; the centring helpers also accept torch tensors (plain broadcasting).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_torl.data import schema

HISTORY_LEN = 10  # J [paper]
HISTORY_WINDOW_S = 2.0  # seconds covered by the J samples [paper]
HISTORY_SPACING_S = HISTORY_WINDOW_S / HISTORY_LEN  # 0.2 s between two history samples
FUTURE_HORIZON = 50  # H [paper]


def history_offsets_s(history_len: int = HISTORY_LEN, window_s: float = HISTORY_WINDOW_S) -> np.ndarray:
    """Time offsets of the J history samples relative to now, oldest first, ending at 0.

    [decision] J samples spread evenly over the window: spacing window_s / J (0.2 s), i.e.
    t-1.8 s ... t for the paper's J=10 over 2.0 s. At a dataset fps where the spacing is not a whole
    number of frames the samples are linearly interpolated (resampling).
    """
    spacing = window_s / history_len
    return -spacing * np.arange(history_len - 1, -1, -1, dtype=np.float64)


def sample_series(
    series: np.ndarray, first: int, last: int, positions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linearly interpolate ``series`` (N, D) at fractional row ``positions`` inside rows [first, last].

    Positions outside the episode are clamped to its first/last row and flagged ``True`` in the
    returned pad mask (shape of ``positions``). Values come back with shape positions.shape + (D,).
    """
    positions = np.asarray(positions, dtype=np.float64)
    first_arr = np.broadcast_to(np.asarray(first, dtype=np.float64), positions.shape)
    last_arr = np.broadcast_to(np.asarray(last, dtype=np.float64), positions.shape)
    eps = 1e-6
    pad = (positions < first_arr - eps) | (positions > last_arr + eps)
    clamped = np.clip(positions, first_arr, last_arr)
    lo = np.floor(clamped + eps).astype(np.int64)
    lo = np.minimum(lo, last_arr.astype(np.int64))
    hi = np.minimum(lo + 1, last_arr.astype(np.int64))
    frac = np.clip(clamped - lo, 0.0, 1.0)[..., None]
    values = series[lo] * (1.0 - frac) + series[hi] * frac
    return values.astype(series.dtype, copy=False), pad


# How far (m) the demonstrated gripper command must close over a chunk's executed steps for a touching frame to
# count as a squeeze frame: just below one step of the scripted expert's slowest closing (0.5 mm).
SQUEEZE_CLOSING_M = 4e-4


def squeeze_frames(gripper_now, gripper_ahead, pad_normal_force, contact_force_threshold: float):
    """True where a fingertip touches (normal force above the threshold, N) while the demonstrated gripper
    command still closes, from ``gripper_now`` to ``gripper_ahead`` (m, the command n_action_steps later):
    the frames whose action the wrench decides (docs/reference.md, ``--policy.squeeze_loss_weight``).
    numpy arrays or torch tensors of one shape."""
    return (gripper_now - gripper_ahead > SQUEEZE_CLOSING_M) & (pad_normal_force > contact_force_threshold)


def squeeze_frames_of_table(
    episode: np.ndarray,
    gripper_command: np.ndarray,
    pad_normal_force: np.ndarray,
    n_action_steps: int,
    contact_force_threshold: float,
) -> np.ndarray:
    """``squeeze_frames`` for every row of a dataset's columns (rows in episode and frame order), the command
    ``n_action_steps`` ahead clamped at each episode's last frame, as a training chunk's padding repeats it."""
    rows = np.arange(len(episode))
    ends = np.r_[np.flatnonzero(episode[1:] != episode[:-1]), len(episode) - 1]  # each episode's last row
    ahead = np.minimum(rows + n_action_steps, ends[np.searchsorted(ends, rows)])
    return squeeze_frames(gripper_command, gripper_command[ahead], pad_normal_force, contact_force_threshold)


def centred_history(history, current):
    """{w_{t-J+1} - w_t, ..., w_{t-1} - w_t, 0}: history (..., J, D) minus current (..., D)."""
    return history - current[..., None, :]


def future_residuals(future, current):
    """Targets w_{t+k} - w_t for k < H: future (..., H, D) minus current (..., D)."""
    return future - current[..., None, :]


@dataclass
class WrenchWindows:
    current: np.ndarray  # (B, 12) w_t
    history: np.ndarray  # (B, J, 12) absolute samples, oldest first
    history_is_pad: np.ndarray  # (B, J) bool, True where the sample precedes the episode start
    future: np.ndarray  # (B, H, 12) absolute samples w_{t+k}, k = 0..H-1
    future_is_pad: np.ndarray  # (B, H) bool, True past the episode end


class WrenchWindowTable:
    """Wrench windows for any frame of a dataset, looked up by the frame's global ``index``.

    Built from ``lerobot_torl.data.io.load_wrench_table`` (parquet columns only, no video decoding).
    """

    def __init__(
        self,
        table: dict[str, np.ndarray],
        fps: float,
        history_len: int = HISTORY_LEN,
        history_window_s: float = HISTORY_WINDOW_S,
        future_horizon: int = FUTURE_HORIZON,
    ):
        index = np.asarray(table["index"], dtype=np.int64)
        episode = np.asarray(table["episode_index"], dtype=np.int64)
        self.wrench = np.asarray(table[schema.WRENCH], dtype=np.float32)
        if self.wrench.ndim != 2 or self.wrench.shape[1] != schema.WRENCH_DIM:
            raise ValueError(f"{schema.WRENCH} must be (N, {schema.WRENCH_DIM}), got {self.wrench.shape}")
        if np.any(np.diff(index) <= 0):
            raise ValueError("wrench table must be sorted by a strictly increasing 'index'")
        self.index = index
        self.episode_index = episode
        starts = np.r_[True, episode[1:] != episode[:-1]]
        start_rows = np.flatnonzero(starts)
        end_rows = np.r_[start_rows[1:] - 1, len(index) - 1]
        seg = np.cumsum(starts) - 1
        self.first_row = start_rows[seg]
        self.last_row = end_rows[seg]
        self.history_steps = history_offsets_s(history_len, history_window_s) * fps
        self.future_steps = np.arange(future_horizon, dtype=np.float64)

    def rows(self, indices) -> np.ndarray:
        """Table rows of global frame ``indices`` (one vectorised search: ``index`` is sorted)."""
        wanted = np.ravel(np.asarray(indices, dtype=np.int64))
        rows = np.minimum(np.searchsorted(self.index, wanted), len(self.index) - 1)
        missing = wanted[self.index[rows] != wanted]
        if missing.size:
            raise KeyError(f"frame index {int(missing[0])} is not in the dataset's wrench table")
        return rows

    def windows(self, indices) -> WrenchWindows:
        rows = self.rows(indices)
        first = self.first_row[rows][:, None]
        last = self.last_row[rows][:, None]
        history, history_is_pad = sample_series(
            self.wrench, first, last, rows[:, None] + self.history_steps[None]
        )
        future, future_is_pad = sample_series(
            self.wrench, first, last, rows[:, None] + self.future_steps[None]
        )
        return WrenchWindows(self.wrench[rows], history, history_is_pad, future, future_is_pad)


class WrenchHistoryBuffer:
    """Rolling wrench history for deployment: ``push`` one sample per control step, ``history()`` reads
    the J samples exactly as ``WrenchWindowTable`` would for the same episode. ``reset`` at episode start."""

    def __init__(
        self, fps: float, history_len: int = HISTORY_LEN, history_window_s: float = HISTORY_WINDOW_S
    ):
        self.history_steps = history_offsets_s(history_len, history_window_s) * fps
        self.capacity = int(np.ceil(-self.history_steps[0])) + 2
        self._samples: list[np.ndarray] = []

    def reset(self) -> None:
        self._samples.clear()

    def push(self, wrench: np.ndarray) -> None:
        self._samples.append(np.asarray(wrench, dtype=np.float32))
        if len(self._samples) > self.capacity:
            del self._samples[0]

    def __len__(self) -> int:
        return len(self._samples)

    def history(self) -> tuple[np.ndarray, np.ndarray]:
        """(..., J, D) absolute samples and (..., J) pad mask; the newest push is the current wrench."""
        if not self._samples:
            raise RuntimeError("WrenchHistoryBuffer.history() before any push()")
        series = np.stack(self._samples)  # (T, ..., D)
        t = len(series) - 1
        # Rows older than the buffer's first sample are episode-start padding only while the buffer has
        # not yet been filled; once full, the dropped rows lie beyond the window anyway.
        flat = series.reshape(len(series), -1)
        values, pad = sample_series(flat, 0, t, t + self.history_steps)
        values = values.reshape(len(self.history_steps), *series.shape[1:])
        values = np.moveaxis(values, 0, -2)
        pad = np.broadcast_to(pad, values.shape[:-1])
        return values, pad

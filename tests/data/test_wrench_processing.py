"""Wrench windows (paper App. A.2, docs/dataset.md) computed by the registered processor step, checked against hand computation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lerobot_torl.data import schema
from lerobot_torl.data.wrench import WrenchHistoryBuffer, WrenchWindowTable, history_offsets_s, sample_series
from tests.helpers.torl_testing import expected_wrench, write_synthetic_dataset


def hand_history(ep: int, f: int, step_frames: float, length: int) -> tuple[np.ndarray, np.ndarray]:
    rows, pads = [], []
    for j in range(10):
        pos = f - (9 - j) * step_frames
        pads.append(pos < 0)
        pos = max(pos, 0.0)
        lo, frac = int(np.floor(pos)), pos - np.floor(pos)
        hi = min(lo + 1, length - 1)
        rows.append((1 - frac) * expected_wrench(ep, lo) + frac * expected_wrench(ep, hi))
    return np.stack(rows), np.array(pads)


def test_history_offsets_are_ten_samples_over_two_seconds():
    np.testing.assert_allclose(history_offsets_s(), -0.2 * np.arange(9, -1, -1))


def test_sample_series_interpolates_and_flags_edges():
    series = np.arange(10, dtype=np.float32)[:, None] * np.ones((1, 2), np.float32)
    values, pad = sample_series(series, 2, 7, np.array([0.0, 2.0, 3.5, 7.0, 9.0]))
    np.testing.assert_allclose(values[:, 0], [2.0, 2.0, 3.5, 7.0, 7.0])
    assert pad.tolist() == [True, False, False, False, True]


def test_processor_step_adds_centred_scaled_history_and_future_residuals(synthetic_dataset):
    from lerobot.processor import TransitionKey

    from lerobot_torl.data.processor_steps import (
        WRENCH_FUTURE_RESIDUAL,
        WRENCH_FUTURE_RESIDUAL_IS_PAD,
        WRENCH_HISTORY,
        WRENCH_HISTORY_IS_PAD,
        WrenchWindowsProcessorStep,
        wrench_std_from_stats,
    )

    stats = json.loads((synthetic_dataset / "meta" / "stats.json").read_text())
    std = np.asarray(wrench_std_from_stats(stats), np.float32)
    step = WrenchWindowsProcessorStep(wrench_std=std.tolist(), dataset_root=str(synthetic_dataset), fps=20)
    indices = torch.tensor([0, 5, 29, 30, 47, 59])
    out = step({TransitionKey.OBSERVATION: {}, TransitionKey.COMPLEMENTARY_DATA: {"index": indices}})
    history = out[TransitionKey.OBSERVATION][WRENCH_HISTORY].numpy()
    history_pad = out[TransitionKey.OBSERVATION][WRENCH_HISTORY_IS_PAD].numpy()
    residual = out[TransitionKey.COMPLEMENTARY_DATA][WRENCH_FUTURE_RESIDUAL].numpy()
    residual_pad = out[TransitionKey.COMPLEMENTARY_DATA][WRENCH_FUTURE_RESIDUAL_IS_PAD].numpy()
    assert history.shape == (6, 10, 12) and residual.shape == (6, 50, 12)
    for b, idx in enumerate(indices.tolist()):
        ep, f = divmod(idx, 30)
        current = expected_wrench(ep, f)
        raw, pad = hand_history(ep, f, step_frames=4.0, length=30)
        np.testing.assert_allclose(history[b], (raw - current) / std, atol=1e-5)
        np.testing.assert_array_equal(history_pad[b], pad)
        np.testing.assert_allclose(history[b, -1], 0.0, atol=1e-7)  # {..., w_{t-1} - w_t, 0}
        for k in range(50):
            src = min(f + k, 29)
            np.testing.assert_allclose(residual[b, k], (expected_wrench(ep, src) - current) / std, atol=1e-5)
            assert residual_pad[b, k] == (f + k > 29)


def test_history_is_resampled_when_the_dataset_fps_differs(tmp_path):
    root = write_synthetic_dataset(
        tmp_path / "fps30", episodes=1, length=70, fps=30, cameras=(), image_shape=(8, 8, 3)
    )
    from lerobot_torl.data.io import load_wrench_table

    table = WrenchWindowTable(load_wrench_table(root), fps=30)
    windows = table.windows([65])
    raw, pad = hand_history(0, 65, step_frames=6.0, length=70)  # 0.2 s = 6 frames at 30 fps
    np.testing.assert_allclose(windows.history[0], raw, atol=1e-5)
    assert not pad.any()
    # 27.5 fps: 0.2 s = 5.5 frames, so every other sample is interpolated between two frames
    table_27 = WrenchWindowTable(load_wrench_table(root), fps=27.5)
    raw_27, _ = hand_history(0, 65, step_frames=5.5, length=70)
    np.testing.assert_allclose(table_27.windows([65]).history[0], raw_27, atol=1e-5)
    assert not np.allclose(raw_27, raw)


def test_streaming_buffer_reproduces_the_dataset_history(synthetic_dataset):
    from lerobot_torl.data.io import load_wrench_table

    table = WrenchWindowTable(load_wrench_table(synthetic_dataset), fps=20)
    buffer = WrenchHistoryBuffer(fps=20)
    for ep in range(2):
        buffer.reset()
        for f in range(30):
            buffer.push(expected_wrench(ep, f))
            history, pad = buffer.history()
            windows = table.windows([ep * 30 + f])
            np.testing.assert_allclose(history, windows.history[0], atol=1e-6)
            np.testing.assert_array_equal(pad, windows.history_is_pad[0])


def test_batched_streaming_buffer_keeps_the_batch_axis():
    buffer = WrenchHistoryBuffer(fps=20)
    for f in range(40):
        buffer.push(np.stack([expected_wrench(0, f), expected_wrench(1, f)]))
    history, pad = buffer.history()
    assert history.shape == (2, 10, 12) and pad.shape == (2, 10) and not pad.any()
    np.testing.assert_allclose(history[1, 0], expected_wrench(1, 39 - 36), atol=1e-6)


def test_step_is_a_pass_through_without_index_and_round_trips_its_config(tmp_path, synthetic_dataset):
    from lerobot.processor import PolicyProcessorPipeline, TransitionKey

    from lerobot_torl.data.processor_steps import WRENCH_HISTORY, WrenchWindowsProcessorStep

    step = WrenchWindowsProcessorStep(wrench_std=[2.0] * 12, dataset_root=str(synthetic_dataset), fps=20)
    transition = {
        TransitionKey.OBSERVATION: {schema.WRENCH: torch.zeros(1, 12)},
        TransitionKey.COMPLEMENTARY_DATA: {},
    }
    assert WRENCH_HISTORY not in step(transition)[TransitionKey.OBSERVATION]
    pipeline = PolicyProcessorPipeline(steps=[step], name="policy_preprocessor")
    pipeline.save_pretrained(tmp_path / "proc")
    loaded = PolicyProcessorPipeline.from_pretrained(
        tmp_path / "proc", config_filename="policy_preprocessor.json"
    )
    assert loaded.steps[0].get_config() == step.get_config()


def test_missing_wrench_stats_is_a_clear_error():
    from lerobot_torl.data.processor_steps import wrench_std_from_stats

    with pytest.raises(KeyError, match="observation.wrench"):
        wrench_std_from_stats({"observation.state": {"std": [1.0] * 7}})


def test_saved_step_holds_no_dataset_path_and_reads_the_registered_training_dataset(
    synthetic_dataset, tmp_path
):
    """A checkpoint's preprocessor names no machine path; loaded for fine-tuning it reads the dataset trained on."""
    from lerobot.processor import PolicyProcessorPipeline, TransitionKey

    from lerobot_torl.data import processor_steps
    from lerobot_torl.data.processor_steps import (
        WRENCH_HISTORY,
        WrenchWindowsProcessorStep,
        register_training_dataset,
    )

    other = write_synthetic_dataset(
        tmp_path / "other", episodes=3, length=10, cameras=(), image_shape=(8, 8, 3)
    )
    trained = WrenchWindowsProcessorStep(wrench_std=[1.0] * 12, dataset_root=str(other), fps=20)
    PolicyProcessorPipeline(steps=[trained], name="policy_preprocessor").save_pretrained(tmp_path / "proc")
    saved = (tmp_path / "proc" / "policy_preprocessor.json").read_text()
    assert str(other) not in saved and "dataset_root" not in saved
    step = PolicyProcessorPipeline.from_pretrained(
        tmp_path / "proc", config_filename="policy_preprocessor.json"
    ).steps[0]
    batch = {
        TransitionKey.OBSERVATION: {},
        TransitionKey.COMPLEMENTARY_DATA: {"index": torch.tensor([45]), "episode_index": torch.tensor([1])},
    }
    processor_steps._training_dataset.clear()  # (the suite's autouse fixture clears it again afterwards)
    with pytest.raises(RuntimeError, match="knows no dataset"):
        step(batch)
    register_training_dataset(synthetic_dataset, 20)
    history = step(batch)[TransitionKey.OBSERVATION][WRENCH_HISTORY][0].numpy()
    raw, _ = hand_history(1, 15, step_frames=4.0, length=30)
    np.testing.assert_allclose(history, raw - expected_wrench(1, 15), atol=1e-5)


def test_frame_missing_from_the_table_is_named(synthetic_dataset):
    from lerobot_torl.data.io import load_wrench_table
    from lerobot_torl.data.wrench import WrenchWindowTable

    table = WrenchWindowTable(load_wrench_table(synthetic_dataset), 20)
    np.testing.assert_array_equal(table.rows([0, 31, 5]), [0, 31, 5])
    with pytest.raises(KeyError, match="frame index 100000"):
        table.rows([3, 100000])


def test_batch_from_another_dataset_is_detected(synthetic_dataset, tmp_path):
    from lerobot.processor import TransitionKey

    from lerobot_torl.data.processor_steps import WrenchWindowsProcessorStep

    step = WrenchWindowsProcessorStep(wrench_std=[1.0] * 12, dataset_root=str(synthetic_dataset), fps=20)
    batch = {
        TransitionKey.OBSERVATION: {},
        TransitionKey.COMPLEMENTARY_DATA: {"index": torch.tensor([5]), "episode_index": torch.tensor([1])},
    }
    with pytest.raises(RuntimeError, match="episode_index differs"):
        step(batch)

"""``torl-eval open-loop``: a checkpoint's action error on its training frames vs the demonstrator's gap."""

from __future__ import annotations

import numpy as np
import torch

from tests.helpers.policy_helpers import build_small


def test_open_loop_report_measures_the_policy_against_the_demonstrations(synthetic_dataset, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_torl.eval.open_loop import open_loop_report

    torch.manual_seed(0)
    policy, pre, post, _ = build_small(synthetic_dataset)
    for part in (policy, pre, post):
        part.save_pretrained(tmp_path / "policy")
    report = open_loop_report(tmp_path / "policy", synthetic_dataset, frames=6, draws=2, seed=3)
    assert report.frames == 6 and report.draws == 2
    for row in (report.first_error, report.chunk_error, report.spread, report.expert_gap):
        assert row.shape == (7,) and np.all(np.isfinite(row)) and np.all(row >= 0)
    # The expert's gap is read off the very frames the report picked: |demonstrated a_0 - state|.
    dataset = LeRobotDataset("local/synthetic", root=synthetic_dataset)
    picks = np.random.default_rng(3).choice(len(dataset), size=6, replace=False)
    gaps = [
        np.abs(dataset[int(i)]["action"].numpy() - dataset[int(i)]["observation.state"].numpy())
        for i in picks
    ]
    np.testing.assert_allclose(report.expert_gap, np.median(gaps, axis=0), rtol=1e-6)
    # An untrained policy samples different chunks for different noise draws.
    assert report.spread.max() > 0
    assert "expert command - state" in report.table()


def test_wrench_effect_is_zero_for_a_fresh_wrench_path_and_not_once_it_is_trained(
    synthetic_dataset, tmp_path
):
    """The freshly built wrench path is exactly the backbone, so the frame's wrench cannot move the chunk; once
    the bypass is open it does, by an amount measured on frames in contact."""
    from lerobot_torl.eval.open_loop import wrench_effect_report

    torch.manual_seed(0)
    policy, pre, post, _ = build_small(synthetic_dataset, wrench_injection="expert_input")
    for part in (policy, pre, post):
        part.save_pretrained(tmp_path / "fresh")
    fresh = wrench_effect_report(tmp_path / "fresh", synthetic_dataset, frames=4, seed=1)
    assert fresh.frames == 4
    np.testing.assert_array_equal(fresh.wrench_effect, np.zeros(7))
    assert fresh.noise_effect.max() > 0 and fresh.demo_motion.max() > 0

    # Open the bypass P^H_tac(z_tac), the direct path of the wrench token.
    with torch.no_grad():
        policy.guidance.alpha.fill_(1.0)
    for part in (policy, pre, post):
        part.save_pretrained(tmp_path / "wired")
    wired = wrench_effect_report(tmp_path / "wired", synthetic_dataset, frames=4, seed=1)
    assert wired.wrench_effect.max() > 1e-4
    assert "frame's wrench vs free-air wrench" in wired.table()


def test_squeeze_frame_set_picks_only_touching_frames_whose_gripper_still_closes(
    synthetic_dataset, dataset_copy, tmp_path
):
    """Every synthetic frame touches (pad normal force >= 1 N) and the gripper command always opens, so there is
    no squeeze frame; with episode 0's command closing 1 mm per frame over frames 10-20, the frames whose command
    closes over the next n_action_steps = 5 are exactly frames 6-19 of episode 0."""
    import pytest

    from lerobot_torl.data import schema
    from lerobot_torl.eval.open_loop import open_loop_report, wrench_effect_report
    from tests.helpers.torl_testing import edit_column

    torch.manual_seed(0)
    policy, pre, post, _ = build_small(synthetic_dataset)
    assert policy.config.n_action_steps == 5
    for part in (policy, pre, post):
        part.save_pretrained(tmp_path / "policy")
    with pytest.raises(ValueError, match="--frame_set=squeeze"):
        wrench_effect_report(tmp_path / "policy", synthetic_dataset, frame_set="squeeze")

    def close_in_episode_0(actions):
        frame = np.arange(len(actions)) % 30
        closing = 0.1 - 1e-3 * (np.clip(frame, 10, 20) - 10)
        actions[:, schema.GRIPPER_INDEX] = np.where(np.arange(len(actions)) < 30, closing, 0.1)
        return actions

    edit_column(dataset_copy, schema.ACTION, close_in_episode_0)
    squeeze = wrench_effect_report(tmp_path / "policy", dataset_copy, frames=64, seed=1, frame_set="squeeze")
    assert squeeze.frames == 14
    assert "14 training frames at a squeeze" in squeeze.table()
    contact = wrench_effect_report(tmp_path / "policy", dataset_copy, frames=64, seed=1)
    assert contact.frames == 60 and "60 training frames in contact" in contact.table()
    errors = open_loop_report(tmp_path / "policy", dataset_copy, frames=64, draws=1, frame_set="squeeze")
    assert errors.frames == 14 and errors.table().startswith(
        "open-loop error on 14 training frames at a squeeze ("
    )

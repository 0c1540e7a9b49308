"""The shipped no-hardware rig: ``torl-record --robot.type=piper_pika_fake_rig --teleop.type=piper_pika_teleop_fake_rig``
as a user runs it (the installed console script in its own process, nothing from tests/ on its path)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_torl.data import schema


def dry_run_flags(root: Path) -> list[str]:
    return [
        "--robot.type=piper_pika_fake_rig",
        "--teleop.type=piper_pika_teleop_fake_rig",
        "--teleop.takeover_input=none",
        "--teleop.start_intervening=true",
        "--dataset.repo_id=local/dry_run",
        f"--dataset.root={root}",
        "--dataset.single_task=lock the latch",
        "--dataset.num_episodes=1",
        "--dataset.episode_time_s=1.5",
        "--dataset.reset_time_s=0",
        "--dataset.fps=20",
        "--dataset.video=false",
        "--dataset.push_to_hub=false",
        "--play_sounds=false",
    ]


@pytest.mark.slow
def test_torl_record_dry_run_on_the_shipped_fake_rig(tmp_path):
    from dataset_tools.validate import validate
    from lerobot_torl.data.io import load_columns, read_info

    root = tmp_path / "dry_run"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(HF_HUB_OFFLINE="1", HF_LEROBOT_HOME=str(tmp_path / "home"))
    result = subprocess.run(
        [str(Path(sys.executable).parent / "torl-record"), *dry_run_flags(root)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-6000:]
    report = validate(root)
    assert report.ok and report.episodes == 1, [p.line() for p in report.problems]
    info = read_info(root)
    assert info["robot_type"] == "piper_pika_fake_rig"  # never mistaken for robot data
    assert {schema.image_key(c) for c in ("global", "wrist", "fisheye")} <= set(info["features"])
    cols = load_columns(root, [schema.STATE, schema.WRENCH])
    joints = cols[schema.STATE][:, :6]
    assert np.ptp(joints[:, 0]) > 0.01  # the follower followed the swaying leader
    assert np.allclose(cols[schema.WRENCH][:, 2], 1.0, atol=1e-3)  # the left pad's constant 1 N squeeze


def test_fake_rig_refuses_a_channel_it_does_not_run_on():
    pytest.importorskip("can")
    from lerobot_torl.robots.fake_rig.rig import FakeRig

    rig = FakeRig.get()
    with pytest.raises(
        ValueError,
        match=r"--robot.can_name=can0: the fake rig of this process runs on torl_fake_rig_follower",
    ):
        FakeRig.get(follower_channel="can0")
    assert FakeRig.get(follower_channel=rig.follower_channel) is rig

"""The robot as the online loop's ChunkEnv, with a human taking over mid-chunk (fakes at the transport)."""

from __future__ import annotations

import numpy as np
import pytest
from robot_fakes import fake_pads

from lerobot_torl.data.schema import STATE_NAMES


def test_chunk_runs_policy_steps_then_human_takeover_then_success(fake_piper, fake_leader, fake_pika):
    from lerobot.robots import make_robot_from_config
    from lerobot.teleoperators import make_teleoperator_from_config

    from lerobot_torl.robots.chunk_env import PiperPikaChunkEnv
    from lerobot_torl.robots.piper_pika.config_piper_pika import PiperPikaConfig
    from lerobot_torl.robots.teleop.config_piper_pika_teleop import PiperPikaTeleopConfig

    robot = make_robot_from_config(PiperPikaConfig(
        can_name=fake_piper.channel, can_interface="virtual", gripper_port=fake_pika.port, tactile=fake_pads(),
        feedback_timeout_s=0.5, rest_timeout_s=2.0))
    teleop = make_teleoperator_from_config(PiperPikaTeleopConfig(
        leader_can_name=fake_leader.channel, leader_can_interface="virtual", takeover_input="none"))
    env = PiperPikaChunkEnv(robot, teleop, stage="latch_lock", fps=50)
    try:
        obs = env.reset()
        start = np.array([obs[k] for k in STATE_NAMES])
        chunk = np.repeat(start[None], 10, axis=0)
        chunk[:, 0] += 0.01 * np.arange(1, 11)  # the policy nudges joint 1
        keys, real, calls = teleop.core.injected, teleop.core.get_events, {"n": 0}

        def scripted():
            calls["n"] += 1
            if calls["n"] == 4:
                keys.tap("space")  # human takes over before step 4
            if calls["n"] == 7:
                keys.tap("s")  # and declares success at step 7
            return real()

        teleop.core.get_events = scripted
        _, outcome = env.execute(chunk)
        assert outcome.is_human.tolist() == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
        assert outcome.terminated and outcome.success and outcome.rewards[-1] == 1.0
        np.testing.assert_allclose(outcome.executed[:3, 0], chunk[:3, 0], atol=1e-5)  # policy steps as proposed
        # human steps follow the leader, limited by max_relative_target from the measured pose
        assert np.all(np.abs(outcome.executed[3:, 1] - fake_leader.joints_rad()[1]) <= 0.05 + 1e-6)
        with pytest.raises(ValueError, match="chunk must be"):
            env.execute(np.zeros((3, 6)))
    finally:
        env.close()
